# The persistent store: small named records that survive a reset, a brownout or a torn write.
#
#     from adcs import persist
#     persist.save("/adcs_state", data, 1)         # bytes; -> "drive" or "nvm"; OSError: nowhere
#     data, note = persist.load("/adcs_state", 1)  # bytes or None; note: None, or why a copy was
#                                                  # refused (or why there is no record at all)
#
# A record ``name`` has two slots, A and B: on the drive the files ``name.a`` and ``name.b``
# (``name`` a device path such as "/adcs_cal"), and, where the drive cannot be written (a
# development boot, boot.py, or a full drive), NVM slots (``microcontroller.nvm``).  Each slot
# holds one framed copy (little-endian):
#
#     0  2  magic b"AR"          4  4  seq (uint32: +1 per save of this name)
#     2  1  FORMAT (1)           8  2  payload length L (<= MAX_PAYLOAD)
#     3  1  record version      10  1  name length n, then the name's last path component
#                                      (n bytes; NVM slots match on it), the payload (L), then
#                                      CRC-32 (IEEE 802.3, binascii.crc32) of all bytes before it
#
# A save writes the slot that does NOT hold the newest good copy (the older one, or a bad one),
# so a reset or brownout in the middle of a write can destroy only the copy being replaced: the
# newest good copy is still there.  A load decodes every slot of the name, refuses any that is
# short, long, of another name, format or version, or fails its CRC, and returns the newest
# (highest seq) good one; the note names what was refused, so the caller can log the detection.
# ``decode`` never raises: any bytes give a record or None with a reason (fuzzed:
# tests/firmware/test_persist.py, and on the device interpreter, tests/twin/test_device_persist.py).
#
# Media (boards/twin/README.md, ../shared/reference/pycubed-hardware.md section 6): the drive is
# the W25Q80DV QSPI flash under FAT (4 KB sectors), where the two slot files are separate
# sectors; the SAMD51 NVM is ONE 8 KB flash page, erased and rewritten on every write and
# briefly all-ones meanwhile, so its two slots protect against a bad CRC, not against a
# brownout during that write.  It is therefore the fallback only, written when the drive
# refuses; byte 0 is the firmware's boot counter (CIRCUITPY_BOOT_COUNTER) and is never used.
# NVM slots are NVM_SLOT bytes from offset NVM_SLOT (15 of them in 8 KB).
#
# CircuitPython only (no ulab); allocates only while saving or loading (rare: boot, mode
# changes, checkpoints).
import os
import struct

try:
    from binascii import crc32
except ImportError:  # a port without binascii.crc32: the same CRC, bit by bit
    crc32 = None

MAGIC = b"AR"
FORMAT = 1
MAX_PAYLOAD = 1024
MAX_NAME = 40
NVM_SLOT = 512
_HDR = "<2sBBIHB"       # magic, format, version, seq, length, name length (11 bytes)
_HDR_N = 11
_MAX_COPY = _HDR_N + MAX_NAME + MAX_PAYLOAD + 4

_nvm = False            # False: not looked up yet; None: no NVM on this port


def _crc(b):
    if crc32 is not None:
        return crc32(b) & 0xFFFFFFFF
    c = 0xFFFFFFFF
    for x in b:
        c ^= x
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
    return c ^ 0xFFFFFFFF


def nvm():
    # microcontroller.nvm, or None (not CircuitPython, or no NVM on this build).
    global _nvm
    if _nvm is False:
        try:
            import microcontroller
            _nvm = microcontroller.nvm
        except (ImportError, AttributeError):
            _nvm = None
    return _nvm


def use_nvm(buf):
    # Use ``buf`` (a bytearray-like, or None for none) as the NVM: tests and the device interpreter.
    global _nvm
    _nvm = buf


def _key(name):
    # What a copy carries of its name: the last path component ("/adcs_cal" -> b"adcs_cal").
    return name[name.rfind("/") + 1:].encode()


def encode(name, version, seq, data):
    # One framed copy (a bytearray).  name: str; version 0..255; seq 0..2**32-1; data: bytes.
    nb = _key(name)
    if len(nb) > MAX_NAME:
        raise ValueError("persist: record name longer than %d bytes" % MAX_NAME)
    if len(data) > MAX_PAYLOAD:
        raise ValueError("persist: record %s of %d bytes, more than %d" % (name, len(data), MAX_PAYLOAD))
    # one buffer of the copy's size (concatenating head + name + data + CRC made four)
    end = _HDR_N + len(nb) + len(data)
    rec = bytearray(end + 4)
    struct.pack_into(_HDR, rec, 0, MAGIC, FORMAT, version & 0xFF, seq & 0xFFFFFFFF, len(data), len(nb))
    rec[_HDR_N:_HDR_N + len(nb)] = nb
    rec[_HDR_N + len(nb):end] = data
    struct.pack_into("<I", rec, end, _crc(memoryview(rec)[0:end]))
    return rec


def decode(buf, name=None, version=None):
    # -> (seq, version, payload, None) for a good copy, else (-1, 0, None, reason).  Never raises.
    try:
        n = len(buf)
        if n == 0:
            return -1, 0, None, "empty"
        if n < _HDR_N + 4:
            return -1, 0, None, "truncated (%d bytes)" % n
        magic, fmt, ver, seq, ln, nl = struct.unpack_from(_HDR, buf, 0)
        if magic != MAGIC:
            return -1, 0, None, "no record (bad magic)"
        if fmt != FORMAT:
            return -1, 0, None, "format %d, not %d" % (fmt, FORMAT)
        if ln > MAX_PAYLOAD or nl > MAX_NAME:
            return -1, 0, None, "bad length"
        end = _HDR_N + nl + ln
        if n < end + 4:
            return -1, 0, None, "truncated (%d of %d bytes)" % (n, end + 4)
        (crc,) = struct.unpack_from("<I", buf, end)
        if crc != _crc(memoryview(buf)[0:end]):
            return -1, 0, None, "bad CRC"
        if name is not None and bytes(buf[_HDR_N:_HDR_N + nl]) != _key(name):
            return -1, 0, None, "another record's name"
        if version is not None and ver != version:
            return -1, 0, None, "version %d, not %d" % (ver, version)
        return seq, ver, bytes(buf[_HDR_N + nl:end]), None
    except Exception as e:  # noqa: BLE001 - a loader never raises (a buffer of another type, ...)
        return -1, 0, None, "unreadable (%s)" % type(e).__name__


def _read_file(path):
    # -> the file's bytes (at most one copy's length), or None when the file does not exist or
    # cannot be read.  Read at its own size: f.read(max) allocated the largest copy's size
    # (1,084 B in one block) for every slot read, and a save at the end of DIODE_CAL then failed
    # in a fragmented heap with 15 KB free (device replays).
    try:
        n = os.stat(path)[6]
        if n > _MAX_COPY:
            n = _MAX_COPY                 # longer than any copy: decode() refuses what it reads
        with open(path, "rb") as f:
            return f.read(n)
    except OSError:
        return None


def _nvm_slots():
    mem = nvm()
    if mem is None:
        return 0
    return len(mem) // NVM_SLOT - 1


def _slots(name, version):
    # Every copy of ``name``: a list of (seq, payload, where, slot), and the refusal notes.
    good = []
    notes = []
    for tag in ("a", "b"):
        buf = _read_file(name + "." + tag)
        if buf is None:
            continue
        seq, _, data, why = decode(buf, name, version)
        if why is None:
            good.append((seq, data, "drive", tag))
        else:
            notes.append("%s.%s %s" % (name, tag, why))
    mem = nvm()
    nb = _key(name)
    for k in range(_nvm_slots()):
        off = NVM_SLOT * (k + 1)
        head = bytes(mem[off:off + _HDR_N + len(nb)])
        if head[0:2] != MAGIC or head[_HDR_N:] != nb:
            continue                             # another record's slot, or blank
        seq, _, data, why = decode(mem[off:off + NVM_SLOT], name, version)
        if why is None:
            good.append((seq, data, "nvm", k))
        else:
            notes.append("%s nvm slot %d %s" % (name, k, why))
    return good, notes


def load(name, version=None):
    # -> (payload bytes, note) of the newest good copy, or (None, reason).  Never raises.
    try:
        good, notes = _slots(name, version)
    except Exception as e:  # noqa: BLE001
        return None, "%s unreadable (%s %s)" % (name, type(e).__name__, e)
    best = None
    for g in good:
        if best is None or g[0] > best[0]:
            best = g
    if best is None:
        return None, ("; ".join(notes) if notes else "%s: no record" % name)
    if notes:
        return best[1], "%s; used %s copy seq %d" % ("; ".join(notes), best[2], best[0])
    return best[1], None


def save(name, data, version=1):
    # Write ``data`` as the newest copy of ``name`` (see the top of this file); -> "drive" or
    # "nvm".  Raises OSError when neither medium takes it (the caller logs it), ValueError for
    # a record too long.
    good, _ = _slots(name, None)
    seq = 0
    for g in good:
        if g[0] > seq:
            seq = g[0]
    rec = encode(name, version, seq + 1, data)
    err = None
    # drive: the slot file without a good copy, else the one with the older copy
    drv = {}
    for g in good:
        if g[2] == "drive":
            drv[g[3]] = g[0]
    if "a" not in drv:
        tag = "a"
    elif "b" not in drv:
        tag = "b"
    else:
        tag = "a" if drv["a"] < drv["b"] else "b"
    path = name + "." + tag
    try:
        with open(path, "wb") as f:
            f.write(rec)
        sync = getattr(os, "sync", None)
        if sync is not None:
            sync()
        if _read_file(path) == rec:       # a full drive can take a short write silently
            return "drive"
        err = OSError("%s read back differs (drive full?)" % path)
    except OSError as e:
        err = e
    mem = nvm()
    if mem is not None and len(rec) <= NVM_SLOT:
        k = _nvm_pick(name, good)
        if k is not None:
            off = NVM_SLOT * (k + 1)
            mem[off:off + len(rec)] = rec
            return "nvm"
    raise OSError("persist: %s not saved (%s)" % (name, err))


def _nvm_pick(name, good):
    # The NVM slot for the next copy of ``name``: its older copy when it has two, else a slot
    # holding no good copy of any record.
    mine = [g for g in good if g[2] == "nvm"]
    if len(mine) >= 2:
        return mine[0][3] if mine[0][0] < mine[1][0] else mine[1][3]
    mem = nvm()
    for k in range(_nvm_slots()):
        if len(mine) == 1 and mine[0][3] == k:
            continue
        off = NVM_SLOT * (k + 1)
        if decode(mem[off:off + NVM_SLOT])[3] is not None:
            return k
    return None
