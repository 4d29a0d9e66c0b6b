# The pure-Python SHA-256 engine (FIPS 180-4 Sec. 6.2) of adcs/sha256.py, for a CircuitPython
# without hashlib (the stock PyCubed image): adcs/sha256.py imports it only there, and the
# pycubed_adcs image, which has hashlib (boards/pycubed/firmware/adcs_frozen.mk), does not freeze
# it (ground/firmware_stage.py): ~3 KB of flash.
#
#     s = Sha256()                 # ~1.1 KB: schedule, state, constants as 16-bit halves
#     s.reset(); s.block[0:64] = ...; s.compress()
#     s.run(buf, start, end, prefix_len); s.out(out)
#     s.save(hh, hl); s.load(hh, hl)
#
# Written for a 32-bit MicroPython: there a small int has 31 bits (REPR_C), so a 32-bit word held
# as one int would be a heap long and every add/rotate would allocate.  Here each word is two
# 16-bit halves (hi, lo), every intermediate stays below 2^30 (a rotate masks the bits it moves
# before shifting them up) and one compression allocates nothing: the schedule, state and
# constants live in preallocated lists.
#
# Verified against FIPS 180-4 / NIST CSRC examples on CPython and on the device interpreter
# (tests/firmware/test_sha256.py).  CircuitPython / MicroPython only (no ulab).

# FIPS 180-4 Sec. 4.2.2 K and Sec. 5.3.3 H(0), as bytes: a frozen bytes object stays in flash
# (a frozen tuple of ints above 8191 becomes long-int objects, boards/micropython/qemu/README.md)
_K = (b"\x42\x8a\x2f\x98\x71\x37\x44\x91\xb5\xc0\xfb\xcf\xe9\xb5\xdb\xa5\x39\x56\xc2\x5b\x59\xf1\x11\xf1"
      b"\x92\x3f\x82\xa4\xab\x1c\x5e\xd5\xd8\x07\xaa\x98\x12\x83\x5b\x01\x24\x31\x85\xbe\x55\x0c\x7d\xc3"
      b"\x72\xbe\x5d\x74\x80\xde\xb1\xfe\x9b\xdc\x06\xa7\xc1\x9b\xf1\x74\xe4\x9b\x69\xc1\xef\xbe\x47\x86"
      b"\x0f\xc1\x9d\xc6\x24\x0c\xa1\xcc\x2d\xe9\x2c\x6f\x4a\x74\x84\xaa\x5c\xb0\xa9\xdc\x76\xf9\x88\xda"
      b"\x98\x3e\x51\x52\xa8\x31\xc6\x6d\xb0\x03\x27\xc8\xbf\x59\x7f\xc7\xc6\xe0\x0b\xf3\xd5\xa7\x91\x47"
      b"\x06\xca\x63\x51\x14\x29\x29\x67\x27\xb7\x0a\x85\x2e\x1b\x21\x38\x4d\x2c\x6d\xfc\x53\x38\x0d\x13"
      b"\x65\x0a\x73\x54\x76\x6a\x0a\xbb\x81\xc2\xc9\x2e\x92\x72\x2c\x85\xa2\xbf\xe8\xa1\xa8\x1a\x66\x4b"
      b"\xc2\x4b\x8b\x70\xc7\x6c\x51\xa3\xd1\x92\xe8\x19\xd6\x99\x06\x24\xf4\x0e\x35\x85\x10\x6a\xa0\x70"
      b"\x19\xa4\xc1\x16\x1e\x37\x6c\x08\x27\x48\x77\x4c\x34\xb0\xbc\xb5\x39\x1c\x0c\xb3\x4e\xd8\xaa\x4a"
      b"\x5b\x9c\xca\x4f\x68\x2e\x6f\xf3\x74\x8f\x82\xee\x78\xa5\x63\x6f\x84\xc8\x78\x14\x8c\xc7\x02\x08"
      b"\x90\xbe\xff\xfa\xa4\x50\x6c\xeb\xbe\xf9\xa3\xf7\xc6\x71\x78\xf2")
_H0 = (b"\x6a\x09\xe6\x67\xbb\x67\xae\x85\x3c\x6e\xf3\x72\xa5\x4f\xf5\x3a\x51\x0e\x52\x7f\x9b\x05\x68\x8c"
       b"\x1f\x83\xd9\xab\x5b\xe0\xcd\x19")


def _halves(b, n):
    # n big-endian 32-bit words of b -> (hi list, lo list) of 16-bit halves
    hi = [0] * n
    lo = [0] * n
    for i in range(n):
        hi[i] = (b[4 * i] << 8) | b[4 * i + 1]
        lo[i] = (b[4 * i + 2] << 8) | b[4 * i + 3]
    return hi, lo


class Sha256:
    # The pure-Python engine: one compression function over preallocated state (allocation-free).
    # ``hh``/``hl``: the 8 chaining words as halves; ``block``: the 64-byte input block.
    def __init__(self):
        self.kh, self.kl = _halves(_K, 64)
        self.wh = [0] * 64
        self.wl = [0] * 64
        self.hh = [0] * 8
        self.hl = [0] * 8
        self.block = bytearray(64)
        self.reset()

    def reset(self):
        h, l = _halves(_H0, 8)
        for i in range(8):
            self.hh[i] = h[i]
            self.hl[i] = l[i]

    def compress(self):
        # FIPS 180-4 Sec. 6.2.2 on self.block.  ROTR^n of (h, l): for n < 16,
        # h' = h >> n | (l & (2^n - 1)) << (16 - n) and l' likewise; n >= 16 swaps the halves first.
        b = self.block
        wh = self.wh
        wl = self.wl
        for t in range(16):
            wh[t] = (b[4 * t] << 8) | b[4 * t + 1]
            wl[t] = (b[4 * t + 2] << 8) | b[4 * t + 3]
        for t in range(16, 64):
            # sigma0(W[t-15]) = ROTR7 ^ ROTR18 ^ SHR3
            h = wh[t - 15]
            l = wl[t - 15]
            s0h = (((h >> 7) | ((l & 0x7F) << 9)) ^ ((l >> 2) | ((h & 0x3) << 14)) ^ (h >> 3))
            s0l = (((l >> 7) | ((h & 0x7F) << 9)) ^ ((h >> 2) | ((l & 0x3) << 14))
                   ^ ((l >> 3) | ((h & 0x7) << 13)))
            # sigma1(W[t-2]) = ROTR17 ^ ROTR19 ^ SHR10
            h = wh[t - 2]
            l = wl[t - 2]
            s1h = (((l >> 1) | ((h & 0x1) << 15)) ^ ((l >> 3) | ((h & 0x7) << 13)) ^ (h >> 10))
            s1l = (((h >> 1) | ((l & 0x1) << 15)) ^ ((h >> 3) | ((l & 0x7) << 13))
                   ^ ((l >> 10) | ((h & 0x3FF) << 6)))
            lo = s1l + wl[t - 7] + s0l + wl[t - 16]
            wl[t] = lo & 0xFFFF
            wh[t] = (s1h + wh[t - 7] + s0h + wh[t - 16] + (lo >> 16)) & 0xFFFF
        hh = self.hh
        hl = self.hl
        # (one name per word: an 8-way tuple assignment would allocate a tuple)
        ah = hh[0]
        al = hl[0]
        bh = hh[1]
        bl = hl[1]
        ch = hh[2]
        cl = hl[2]
        dh = hh[3]
        dl = hl[3]
        eh = hh[4]
        el = hl[4]
        fh = hh[5]
        fl = hl[5]
        gh = hh[6]
        gl = hl[6]
        xh = hh[7]
        xl = hl[7]
        kh = self.kh
        kl = self.kl
        for t in range(64):
            # T1 = h + Sigma1(e) + Ch(e, f, g) + K[t] + W[t];  Sigma1 = ROTR6 ^ ROTR11 ^ ROTR25
            s1h = (((eh >> 6) | ((el & 0x3F) << 10)) ^ ((eh >> 11) | ((el & 0x7FF) << 5))
                   ^ ((el >> 9) | ((eh & 0x1FF) << 7)))
            s1l = (((el >> 6) | ((eh & 0x3F) << 10)) ^ ((el >> 11) | ((eh & 0x7FF) << 5))
                   ^ ((eh >> 9) | ((el & 0x1FF) << 7)))
            t1l = xl + s1l + ((el & fl) ^ (~el & gl & 0xFFFF)) + kl[t] + wl[t]
            t1h = xh + s1h + ((eh & fh) ^ (~eh & gh & 0xFFFF)) + kh[t] + wh[t]
            # T2 = Sigma0(a) + Maj(a, b, c);  Sigma0 = ROTR2 ^ ROTR13 ^ ROTR22
            s0h = (((ah >> 2) | ((al & 0x3) << 14)) ^ ((ah >> 13) | ((al & 0x1FFF) << 3))
                   ^ ((al >> 6) | ((ah & 0x3F) << 10)))
            s0l = (((al >> 2) | ((ah & 0x3) << 14)) ^ ((al >> 13) | ((ah & 0x1FFF) << 3))
                   ^ ((ah >> 6) | ((al & 0x3F) << 10)))
            t2l = s0l + ((al & bl) ^ (al & cl) ^ (bl & cl))
            t2h = s0h + ((ah & bh) ^ (ah & ch) ^ (bh & ch))
            xh, xl = gh, gl
            gh, gl = fh, fl
            fh, fl = eh, el
            lo = dl + t1l
            el = lo & 0xFFFF
            eh = (dh + t1h + (lo >> 16)) & 0xFFFF
            dh, dl = ch, cl
            ch, cl = bh, bl
            bh, bl = ah, al
            lo = t1l + t2l
            al = lo & 0xFFFF
            ah = (t1h + t2h + (lo >> 16)) & 0xFFFF
        lo = hl[0] + al
        hl[0] = lo & 0xFFFF
        hh[0] = (hh[0] + ah + (lo >> 16)) & 0xFFFF
        lo = hl[1] + bl
        hl[1] = lo & 0xFFFF
        hh[1] = (hh[1] + bh + (lo >> 16)) & 0xFFFF
        lo = hl[2] + cl
        hl[2] = lo & 0xFFFF
        hh[2] = (hh[2] + ch + (lo >> 16)) & 0xFFFF
        lo = hl[3] + dl
        hl[3] = lo & 0xFFFF
        hh[3] = (hh[3] + dh + (lo >> 16)) & 0xFFFF
        lo = hl[4] + el
        hl[4] = lo & 0xFFFF
        hh[4] = (hh[4] + eh + (lo >> 16)) & 0xFFFF
        lo = hl[5] + fl
        hl[5] = lo & 0xFFFF
        hh[5] = (hh[5] + fh + (lo >> 16)) & 0xFFFF
        lo = hl[6] + gl
        hl[6] = lo & 0xFFFF
        hh[6] = (hh[6] + gh + (lo >> 16)) & 0xFFFF
        lo = hl[7] + xl
        hl[7] = lo & 0xFFFF
        hh[7] = (hh[7] + xh + (lo >> 16)) & 0xFFFF

    def save(self, hh, hl):
        for i in range(8):
            hh[i] = self.hh[i]
            hl[i] = self.hl[i]

    def load(self, hh, hl):
        for i in range(8):
            self.hh[i] = hh[i]
            self.hl[i] = hl[i]

    def out(self, out, off=0):
        # the state as the 32-byte big-endian digest into out[off:off + 32]
        for i in range(8):
            out[off + 4 * i] = self.hh[i] >> 8
            out[off + 4 * i + 1] = self.hh[i] & 0xFF
            out[off + 4 * i + 2] = self.hl[i] >> 8
            out[off + 4 * i + 3] = self.hl[i] & 0xFF

    def run(self, buf, start, end, prefix_len):
        # Hash buf[start:end] after prefix_len bytes already compressed (a multiple of 64), with
        # the FIPS 180-4 Sec. 5.1.1 padding: 0x80, zeros, the bit length as a 64-bit big-endian.
        blk = self.block
        n = end - start
        i = start
        while end - i >= 64:
            for j in range(64):
                blk[j] = buf[i + j]
            self.compress()
            i += 64
        r = end - i
        for j in range(r):
            blk[j] = buf[i + j]
        blk[r] = 0x80
        for j in range(r + 1, 64):
            blk[j] = 0
        if r >= 56:
            self.compress()
            for j in range(64):
                blk[j] = 0
        bits = (prefix_len + n) * 8          # < 2^30 for any frame here
        for j in range(4):
            blk[63 - j] = (bits >> (8 * j)) & 0xFF
        self.compress()
