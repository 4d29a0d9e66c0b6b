"""UF2 firmware images (Microsoft's USB Flashing Format, as the PyCubed's bootloader takes them).

A .uf2 file is a sequence of 512-byte blocks::

    0   magic start 0   0x0A324655 ("UF2\\n")
    4   magic start 1   0x9E5D5157
    8   flags           0x2000: word 28 is a family id
    12  target address
    16  payload size    <= 476
    20  block number    0 .. n-1
    24  number of blocks
    28  family id (or file size)
    32  payload (476 bytes)
    508 magic end       0x0AB16F30

``check(path)`` validates an image for the PyCubed (SAMD51 family 0x55114460, addresses in the
firmware region after the 16 KiB bootloader and before the 8 KiB NVM of the 512 KiB J19) and
returns a summary; ``banner(path)`` finds the CircuitPython version string the image carries.
"""
import re
import struct

MAGIC0 = 0x0A324655
MAGIC1 = 0x9E5D5157
MAGIC_END = 0x0AB16F30
FLAG_NOT_MAIN_FLASH = 0x0001
FLAG_FAMILY = 0x2000
FAMILY_SAMD51 = 0x55114460
BLOCK = 512
# SAMD51J19A: 512 KiB flash = 16 KiB UF2 bootloader + firmware + 8 KiB internal NVM
FLASH_START = 0x4000
FLASH_END = 0x80000 - 0x2000

_HDR = struct.Struct("<8I")


class UF2Error(ValueError):
    pass


def parse(data, family=FAMILY_SAMD51, lo=FLASH_START, hi=FLASH_END, name="image"):
    """bytes -> dict(blocks, payload_bytes, start, end, family); UF2Error naming the first problem."""
    if not data:
        raise UF2Error("%s is empty" % name)
    if len(data) % BLOCK:
        raise UF2Error("%s is %d bytes, not a whole number of 512-byte UF2 blocks" % (name, len(data)))
    n = len(data) // BLOCK
    total = None
    start, end, payload = None, None, 0
    fam = None
    for i in range(n):
        blk = data[i * BLOCK:(i + 1) * BLOCK]
        m0, m1, flags, addr, size, no, count, fid = _HDR.unpack_from(blk, 0)
        (mend,) = struct.unpack_from("<I", blk, 508)
        if m0 != MAGIC0 or m1 != MAGIC1 or mend != MAGIC_END:
            raise UF2Error("%s block %d: bad UF2 magic (0x%08X 0x%08X ... 0x%08X; expected 0x%08X 0x%08X ... 0x%08X)"
                           % (name, i, m0, m1, mend, MAGIC0, MAGIC1, MAGIC_END))
        if flags & FLAG_NOT_MAIN_FLASH:
            continue
        if size == 0 or size > 476:
            raise UF2Error("%s block %d: payload size %d (allowed 1..476)" % (name, i, size))
        if total is None:
            total = count
        if count != total or no != i:
            raise UF2Error("%s block %d: numbered %d of %d, expected %d of %d (truncated or spliced file?)"
                           % (name, i, no, count, i, total))
        if flags & FLAG_FAMILY:
            if fid != family:
                raise UF2Error("%s block %d: family id 0x%08X, the PyCubed (SAMD51) needs 0x%08X"
                               % (name, i, fid, family))
            fam = fid
        elif family is not None:
            raise UF2Error("%s block %d: no family id (flag 0x2000); a SAMD51 image carries 0x%08X" % (name, i, family))
        if addr < lo or addr + size > hi:
            raise UF2Error("%s block %d: address 0x%X..0x%X outside the SAMD51J19 firmware region 0x%X..0x%X"
                           % (name, i, addr, addr + size, lo, hi))
        start = addr if start is None else min(start, addr)
        end = addr + size if end is None else max(end, addr + size)
        payload += size
    if total is None:
        raise UF2Error("%s has no main-flash blocks" % name)
    if total != n:
        raise UF2Error("%s has %d blocks but says it has %d (truncated?)" % (name, n, total))
    return {"blocks": n, "payload_bytes": payload, "start": start, "end": end, "family": fam}


def payload(data):
    """The image's bytes in address order (for looking inside it)."""
    blocks = []
    for i in range(len(data) // BLOCK):
        blk = data[i * BLOCK:(i + 1) * BLOCK]
        _, _, flags, addr, size, _, _, _ = _HDR.unpack_from(blk, 0)
        if not flags & FLAG_NOT_MAIN_FLASH:
            blocks.append((addr, blk[32:32 + size]))
    return b"".join(b for _, b in sorted(blocks))


_BANNER = re.compile(rb"CircuitPython ([0-9][0-9A-Za-z.\-+]*) on ([0-9]{4}-[0-9]{2}-[0-9]{2}); ([^\x00]{1,60}?) with ([A-Za-z0-9_]+)")


def banner(data):
    """(version, date, board name) that CircuitPython prints at boot, read out of the image, or None."""
    m = _BANNER.search(payload(data))
    if not m:
        return None
    return tuple(x.decode("ascii", "replace") for x in m.groups()[:3])


def check(path):
    with open(path, "rb") as f:
        data = f.read()
    info = parse(data, name=path)
    info["banner"] = banner(data)
    return info


def build(payload_bytes, base=FLASH_START, family=FAMILY_SAMD51, chunk=256):
    """A .uf2 for ``payload_bytes`` at ``base``, laid out as uf2conv does it (256-byte payloads, the
    last one zero-padded)."""
    n = (len(payload_bytes) + chunk - 1) // chunk
    out = bytearray()
    for i in range(n):
        part = payload_bytes[i * chunk:(i + 1) * chunk]
        part = part + b"\x00" * (chunk - len(part))
        blk = bytearray(BLOCK)
        _HDR.pack_into(blk, 0, MAGIC0, MAGIC1, FLAG_FAMILY if family is not None else 0, base + i * chunk,
                       len(part), i, n, family or 0)
        blk[32:32 + len(part)] = part
        struct.pack_into("<I", blk, 508, MAGIC_END)
        out += blk
    return bytes(out)
