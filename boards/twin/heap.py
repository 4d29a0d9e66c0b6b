"""Device-heap accountant for the strict twin.

Every ndarray the ``ulab`` shim creates is charged what it would cost on the
PyCubed (CircuitPython, REPR_C, 16-byte GC blocks):

* dense array: header 48 B + data ``itemsize * size`` rounded up to 16 B;
* view / slice / ``.T``: header 48 B only;
* transients (the scalar operand of ``a * 0.5`` wrapped as a 1-element array,
  the 16-B strides vector of a new dense array, ``inv``'s work matrix, ...)
  are charged and freed at once, so they only move the peak.

Frees are tracked when the Python object dies (CPython reference counting),
i.e. as if the device's garbage collector ran immediately.  Garbage that
lingers on the device until the next ``gc.collect()`` is therefore *not*
counted: these figures are the live data, a lower bound on the heap the
device needs.

Usage::

    from boards.twin import heap
    with heap.measure() as m:
        ...                      # flight code
    m.peak_bytes, m.live_bytes   # bytes of arrays created inside the block

``peak_bytes`` is the largest total of bytes charged inside the block and
still alive at any instant; ``live_bytes`` is what is still alive (at exit, or
now if read inside the block).  Arrays that existed before the block are not
counted.  Blocks nest.
"""

HEAP_BYTES = 157376      # gc.mem_free() of a fresh 192 KB SAMD51 (ulab-on-circuitpython.md §6.2)
HEADER_BYTES = 48        # ndarray_obj_t (36 B) rounded to 16-byte blocks
BLOCK_BYTES = 16

_live = 0                # bytes charged and not yet freed, whole process
_peak = 0                # high-water mark of _live since reset_peak()
_seq = 0                 # allocation sequence number
_active = []             # open Measurement objects, outermost first
_largest = 0             # largest single allocation since reset_peak()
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


def charge(nbytes):
    """Charge ``nbytes`` (already rounded); returns a token for :func:`free`."""
    global _live, _peak, _seq, _largest
    if _limit is not None and _live + nbytes > _limit:
        raise MemoryError("memory allocation failed, allocating %d bytes (twin heap limit %d B, %d B live)"
                          % (nbytes, _limit, _live))
    _seq += 1
    _live += nbytes
    if _live > _peak:
        _peak = _live
    if nbytes > _largest:
        _largest = nbytes
    for m in _active:
        m._live += nbytes
        if m._live > m._peak:
            m._peak = m._live
        if nbytes > m._largest:
            m._largest = nbytes
    return _seq


def free(token, nbytes):
    """Release a charge made by :func:`charge` (token = its sequence number)."""
    global _live
    _live -= nbytes
    for m in _active:
        if token > m._start_seq:
            m._live -= nbytes


def transient(nbytes):
    """An allocation that becomes garbage at once (counts toward peaks only)."""
    free(charge(nbytes), nbytes)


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
    """What ``gc.mem_free()`` reports on the twin: the device heap minus live arrays."""
    return HEAP_BYTES - _live


def mem_alloc():
    """What ``gc.mem_alloc()`` reports on the twin: live array bytes."""
    return _live


class Measurement:
    """Result of :func:`measure` (see the module docstring)."""

    def __init__(self):
        self._start_seq = _seq
        self._live = 0
        self._peak = 0
        self._largest = 0
        self._open = True

    @property
    def live_bytes(self):
        return self._live

    @property
    def peak_bytes(self):
        return self._peak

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
        return "<heap.Measurement peak=%d B live=%d B largest=%d B>" % (
            self._peak, self._live, self._largest)


def measure():
    """Context manager: ``with heap.measure() as m: ...``; then ``m.peak_bytes``, ``m.live_bytes``."""
    return Measurement()
