"""Device-heap accountant for the strict twin.

Every ndarray the ``ulab`` shim creates is charged what it would cost on the
PyCubed (CircuitPython, REPR_C, 16-byte GC blocks):

* dense array: header 48 B + data ``itemsize * size`` rounded up to 16 B;
* view / slice / ``.T``: header 48 B only;
* transients -- allocations that are garbage at once on the device: the scalar
  operand of ``a * 0.5`` wrapped as a 1-element array (64 B), the 16-B strides
  vector of every new dense array, the 48-B view ulab builds to read ``a[i]``,
  ``inv``'s work matrix.  They raise ``peak_bytes`` momentarily and are summed in
  ``transient_bytes`` (GC pressure), but are not in ``array_peak_bytes``.

Frees are tracked when the Python object dies (CPython reference counting),
i.e. as if the device's garbage collector ran immediately.  Garbage that
lingers on the device until the next ``gc.collect()`` is therefore *not*
counted: these figures are the live arrays.  The rest of the device's live heap
(everything that is not an ndarray) is RESIDENT_BYTES, measured on the device
interpreter; ``mem_free()`` includes it.  Neither sees fragmentation: the
smallest heap a mission runs in is measured on the device (``adcs bench --only
device_heap``).

Usage::

    from boards.twin import heap
    with heap.measure() as m:
        ...                      # flight code
    m.peak_bytes, m.live_bytes   # bytes of arrays created inside the block

``peak_bytes``: the largest total, at any instant, of bytes of arrays created
inside the block and still alive, plus the transient being made at that instant.
``array_peak_bytes``: the same without transients (ndarray objects only).
``live_bytes``: bytes of arrays created inside the block still alive (at exit, or
now if read inside the block).  ``transient_bytes``: total of transients.
``largest_bytes``: the largest single allocation.  Arrays that existed before the
block are not counted.  Blocks nest.  ``heap.set_limit(n)`` makes allocations
raise ``MemoryError`` beyond ``n`` live bytes.
"""

HEAP_BYTES = 157376      # gc.mem_free() of a fresh 192 KB SAMD51 (ulab-on-circuitpython.md §6.2)
# The heap the flight application holds on the device besides its ulab arrays (module dicts,
# class and function objects, instances, lists, strings; the frozen form): calibrated on the
# device interpreter (boards/micropython, 32-bit MicroPython 1.25 + ulab 6.5.3, code frozen),
# replaying the two short missions of boards/twin/recorder.SHORT_MISSIONS at a 256 KiB heap:
# (device heap in use after the cycle's gc.collect()) - (the twin's live arrays at the same
# cycle), largest over the mission: 45,280 B (33-state) and 46,048 B (24-state) at the lower-factor
# MEKF; 57,120 B (24-state; 56,240 B 33-state) after the persistent store, checkpoint, watchdog and telecommands
# joined the application (2026-12-17: replays read twin 71,392 / 72,896 B against device 82,464 /
# 83,088 B with the old figure, i.e. +11,072 / +10,192 B missing); 61,968 B (24-state; 61,104 B
# 33-state) after the allocation-light flight cycle (h-budget: float32 array.array buffers in the
# IGRF, the update's n x n and row buffers; with 57,120 B the replays read twin 84,224 / 88,128 B
# against device 89,072 / 92,112 B, 5 % optimistic).  It includes the
# replay harness (~3 KiB) where a board has its drivers.  mem_free() subtracts it, so the twin's
# gc.mem_free() reads what the device's does (tests/twin/test_device_replay.py checks it).
RESIDENT_BYTES = 61968
HEADER_BYTES = 48        # ndarray_obj_t (36 B) rounded to 16-byte blocks
BLOCK_BYTES = 16

_live = 0                # bytes charged and not yet freed, whole process
_peak = 0                # high-water mark of _live since reset_peak()
_seq = 0                 # allocation sequence number
_active = []             # open Measurement objects, outermost first
_largest = 0             # largest single allocation since reset_peak()
_transient = 0           # total bytes of transient (immediately garbage) allocations
_limit = None            # optional device-heap limit (bytes of live arrays), see set_limit()


def block_round(nbytes):
    """Bytes actually taken by an allocation of ``nbytes`` (16-B blocks)."""
    nbytes = int(nbytes)
    if nbytes <= 0:
        return 0
    return (nbytes + BLOCK_BYTES - 1) // BLOCK_BYTES * BLOCK_BYTES


def array_cost(itemsize, size, view=False):
    """Device bytes of one ndarray: header, plus its data unless it is a view."""
    if view:
        return HEADER_BYTES
    return HEADER_BYTES + block_round(itemsize * size)


def charge(nbytes, transient=False):
    """Charge ``nbytes`` (already rounded); returns a token for :func:`free`.
    ``transient=True``: short-lived garbage (counted in ``transient_bytes`` too)."""
    global _live, _peak, _seq, _largest, _transient
    if _limit is not None and _live + nbytes > _limit:
        raise MemoryError("memory allocation failed, allocating %d bytes (twin heap limit %d B, %d B live)"
                          % (nbytes, _limit, _live))
    _seq += 1
    _live += nbytes
    if transient:
        _transient += nbytes
    if _live > _peak:
        _peak = _live
    if nbytes > _largest:
        _largest = nbytes
    for m in _active:
        m._live += nbytes
        if transient:
            m._transient += nbytes
            m._tlive += nbytes
        if m._live > m._peak:
            m._peak = m._live
        if m._live - m._tlive > m._apeak:
            m._apeak = m._live - m._tlive
        if nbytes > m._largest:
            m._largest = nbytes
    return _seq


def free(token, nbytes, transient=False):
    """Release a charge made by :func:`charge` (token = its sequence number)."""
    global _live
    _live -= nbytes
    for m in _active:
        if token > m._start_seq:
            m._live -= nbytes
            if transient:
                m._tlive -= nbytes


def charge_dense(nbytes):
    """A new dense array: exactly :func:`charge` (``nbytes``) followed by :func:`transient` (16),
    the temporary strides vector ulab makes for it, in one call (the shim makes one per array)."""
    global _live, _peak, _seq, _largest, _transient
    if _limit is not None:
        tok = charge(nbytes)
        transient(16)
        return tok
    _seq += 1
    live = _live + nbytes
    _live = live
    if live > _peak:
        _peak = live
    if nbytes > _largest:
        _largest = nbytes
    _transient += 16
    if live + 16 > _peak:
        _peak = live + 16
    for m in _active:
        ml = m._live + nbytes
        m._live = ml
        if ml > m._peak:
            m._peak = ml
        if ml - m._tlive > m._apeak:
            m._apeak = ml - m._tlive
        if nbytes > m._largest:
            m._largest = nbytes
        m._transient += 16
        if ml + 16 > m._peak:
            m._peak = ml + 16
    return _seq


def transients(nbytes, count):
    """``count`` calls of :func:`transient` (``nbytes``) in one (the same totals and peaks)."""
    global _peak, _transient
    if count <= 0:
        return
    if _limit is not None:
        for _ in range(count):
            transient(nbytes)
        return
    _transient += nbytes * count
    if _live + nbytes > _peak:
        _peak = _live + nbytes
    for m in _active:
        m._transient += nbytes * count
        if m._live + nbytes > m._peak:
            m._peak = m._live + nbytes


def transient(nbytes):
    """An allocation that becomes garbage at once: it raises ``peak_bytes`` (momentarily
    live on top of everything else) and adds to ``transient_bytes``, but not to
    ``array_peak_bytes``/``live_bytes``."""
    global _peak, _transient
    if _limit is not None and _live + nbytes > _limit:
        raise MemoryError("memory allocation failed, allocating %d bytes (twin heap limit %d B, %d B live)"
                          % (nbytes, _limit, _live))
    _transient += nbytes
    if _live + nbytes > _peak:
        _peak = _live + nbytes
    for m in _active:
        m._transient += nbytes
        if m._live + nbytes > m._peak:
            m._peak = m._live + nbytes


def set_limit(nbytes):
    """Make array allocations raise MemoryError once live array bytes would exceed ``nbytes``
    (None: no limit).  Returns the previous limit.  Only shim arrays count, not Python objects."""
    global _limit
    old, _limit = _limit, (None if nbytes is None else int(nbytes))
    return old


def live_bytes():
    """Bytes of shim arrays alive now in this process."""
    return _live


def peak_bytes():
    """High-water mark of :func:`live_bytes` since :func:`reset_peak`."""
    return _peak


def reset_peak():
    global _peak, _largest
    _peak = _live
    _largest = 0


def mem_free():
    """What ``gc.mem_free()`` reports on the twin: the device heap minus the application's
    non-array heap (RESIDENT_BYTES, calibrated on the device) minus live arrays."""
    return HEAP_BYTES - RESIDENT_BYTES - _live


def mem_alloc():
    """What ``gc.mem_alloc()`` reports on the twin: live array bytes."""
    return _live


class Measurement:
    """Result of :func:`measure` (see the module docstring)."""

    def __init__(self):
        self._start_seq = _seq
        self._live = 0
        self._peak = 0
        self._apeak = 0
        self._tlive = 0
        self._transient = 0
        self._largest = 0
        self._open = True

    @property
    def live_bytes(self):
        return self._live

    @property
    def peak_bytes(self):
        return self._peak

    @property
    def array_peak_bytes(self):
        """Peak of live ndarray objects only (transients excluded)."""
        return self._apeak

    @property
    def transient_bytes(self):
        """Total bytes of transient allocations (garbage on the device until gc.collect())."""
        return self._transient

    @property
    def largest_bytes(self):
        """Largest single allocation inside the block."""
        return self._largest

    def __enter__(self):
        _active.append(self)
        return self

    def __exit__(self, *exc):
        self._open = False
        _active.remove(self)
        return False

    def __repr__(self):
        return "<heap.Measurement peak=%d B (arrays %d B) live=%d B largest=%d B transient=%d B>" % (
            self._peak, self._apeak, self._live, self._largest, self._transient)


def measure():
    """Context manager: ``with heap.measure() as m: ...``; then ``m.peak_bytes``, ``m.live_bytes``."""
    return Measurement()


def count_ulab_calls(fn):
    """Run ``fn()`` and count its entries into the ulab shim from outside it: one per
    device ulab call (function, operator, index or view), a proxy for the device cost
    (~40 us per small call on a SAMD51, ulab-on-circuitpython.md 6.4). The
    accountant's ``__del__`` hooks are not counted (the device has no such call).
    Returns ``(calls, fn())``."""
    import sys

    from boards.twin.shimpath import SHIM

    cnt = [0]

    def prof(frame, event, arg):
        if event == "call" and frame.f_code.co_filename.startswith(SHIM) and \
                frame.f_code.co_name != "__del__":
            back = frame.f_back
            if back is not None and not back.f_code.co_filename.startswith(SHIM):
                cnt[0] += 1

    sys.setprofile(prof)
    try:
        out = fn()
    finally:
        sys.setprofile(None)
    return cnt[0], out
