# Telecommands: authenticated commands from the ground over the radio link or the USB data port,
# following CCSDS SDLS (355.0-B-2) authentication-only practice: a security header (SPI, sequence
# number) after the frame header, a truncated MAC trailer, an anti-replay counter (one for all the
# security associations: the ground sends with one key at a time, and a new key continues above it).
#
#     tc = Telecommand(log, port, modes, cal, env, beacon, cfg)   # keys from /adcs_tc.key
#     tc.poll(t_ns)               # each cycle: non-blocking read, verify, execute (never raises)
#     tc.feed(data, t_ns, final)  # the same for bytes from elsewhere (a radio driver, tests)
#     tc.accepted, tc.rejected, tc.errors[kind], tc.last_seq
#
# Frame (version 1, little-endian; layout tabulated in firmware/README.md, Telecommands):
#     sync EB 90 | version u8 | opcode u8 | length u16 (application data bytes)      primary header
#     SPI u16 | sequence number u32                                                  security header
#     data (length bytes, <= MAX_DATA)
#     MAC: HMAC-SHA256(key[SPI], bytes 2 .. end of data) truncated to 16 bytes     security trailer
#     CRC-16/CCITT-FALSE over bytes 2 .. end of the MAC (the frame error control field)
# EB 90 is the CCSDS CLTU start sequence; the CRC is the one of the PIL link and the telemetry
# beacon (adcs.telemetry.crc16).  The CRC tells line noise ("crc") from forgery ("mac").
#
# Checks, in order, each rejection counted in ``errors`` by class (and an event, at most one per
# poll): "version", "oversize" (length > MAX_DATA), "truncated" (a frame that did not complete
# within TIMEOUT_POLLS polls, or one cut short and followed by another), "crc", "spi" (no key with
# that index), "mac" (constant-time compare), "replay" (sequence number not above the last one
# accepted: a replayed or reordered frame), "opcode", "length" (not the opcode's size), "arg"
# (an authenticated command with an invalid argument; its number is used up).  A frame that passes
# the MAC and counter checks moves the counter and saves it (save_counter) BEFORE it executes, so
# a reset can never make an executed command acceptable again.  Nothing here evaluates code: each
# opcode is a fixed handler on fixed-layout data, and a config key must be a key of config KEYS.
#
# Commands (opcode: data):
#     SET_MODE 0x01: mode u8 (1..7, adcs.modes numbers)       -> ModeManager.set_mode / enter_safe
#     SET_CONFIG 0x02: save u8, key length u8, key, type u8 (0 i32, 1 f32, 2 bool u8, 3 str: u8 n +
#         bytes, 4 three f32), value                          -> config.validate, cfg; save=1: drive
#     UPLOAD_ORBIT 0x03: r_N km 3 f32, v_N km/s 3 f32, t_ns i64 -> Environment.set_orbit (+ file)
#     UPLOAD_CAL 0x04: which u8 (bit 0 mag: 9 f32 [a b c rho lam phi x0 y0 z0]; bit 1 diodes: C 6 f32,
#         alpha 6 f32, eps 6 f32)                             -> Calibration.apply_*, store
#     CLEAR_CAL 0x05: which u8 (bit 0 mag, bit 1 diodes)      -> Calibration.clear, store
#     REQUEST_TLM 0x06: (empty)                               -> Beacon.request (a beacon next cycle)
#
# Keys are provisioned on the drive, never in the repository: /adcs_tc.key holds one line per
# security association, "SPI HEX" (SPI 1..65535, a 16..64-byte key as hex), written by
# ``adcs command keygen`` and copied with ``adcs command provision``.  Without a key file every
# frame is rejected ("spi").  The counter is record /adcs_tc_seq of the persistent store
# (adcs/persist.py: the drive files /adcs_tc_seq.a and .b, NVM as the fallback; load_counter,
# save_counter).
#
# CircuitPython + struct only (no ulab): the ground imports this file for the layout and encoder.
import struct

from adcs.events import EV_INIT
from adcs.telemetry import crc16, event_id

try:
    import usb_cdc
    DATA_PORT = usb_cdc.data       # the USB data port (boot.py enables it), shared with the beacon
except (ImportError, AttributeError):
    DATA_PORT = None

EV_TC_OK = event_id("TC_ACCEPTED")
EV_TC_BAD = event_id("TC_REJECTED")

SYNC0 = 0xEB
SYNC1 = 0x90
VERSION = 1
HEADER = 12            # primary header 6 + security header 6
MAC_LEN = 16           # HMAC-SHA256 truncated to 128 bits (the leftmost bytes, RFC 2104 Sec. 5)
CRC_LEN = 2
MAX_DATA = 200         # whole frame <= 230 bytes: fits one RFM9x packet (252)
MAX_FRAME = HEADER + MAX_DATA + MAC_LEN + CRC_LEN
TIMEOUT_POLLS = 3      # a partial frame older than this many polls is dropped ("truncated")
MACS_PER_POLL = 4      # frames MAC-checked per poll (~1.8 M instructions each without hashlib): a flood
                       # of forged frames costs a cycle at most ~60 ms; the rest waits in the buffer
MAX_KEYS = 4
KEY_PATH = "/adcs_tc.key"
SEQ_PATH = "/adcs_tc_seq"
COUNTER_VERSION = 1
SEQ_MAX = 0xFFFFFFFF   # the counter never wraps: a new key (SPI) is needed before it runs out

SET_MODE = 0x01
SET_CONFIG = 0x02
UPLOAD_ORBIT = 0x03
UPLOAD_CAL = 0x04
CLEAR_CAL = 0x05
REQUEST_TLM = 0x06
# opcode -> (name, smallest data length, largest data length)
OPCODES = {
    SET_MODE: ("SET_MODE", 1, 1),
    SET_CONFIG: ("SET_CONFIG", 5, 64),
    UPLOAD_ORBIT: ("UPLOAD_ORBIT", 32, 32),
    UPLOAD_CAL: ("UPLOAD_CAL", 1, 1 + 27 * 4),
    CLEAR_CAL: ("CLEAR_CAL", 1, 1),
    REQUEST_TLM: ("REQUEST_TLM", 0, 0),
}
CAL_MAG = 1
CAL_DIODES = 2
ERRORS = ("version", "oversize", "truncated", "crc", "spi", "mac", "replay", "opcode", "length", "arg")


# -- the counter store (to be re-pointed to the shared record store) -------------------------------
def load_counter(path):
    # -> (last accepted sequence number, reason or None) from record ``path`` of the persistent
    # store (adcs/persist.py: A/B slots, CRC-32, so a reset during a save leaves the older copy,
    # whose command was not executed: the counter is saved before the command runs).  No record
    # is 0 (no command yet); no good copy is 0 with the reason (logged by the caller).  Never
    # raises.
    from adcs import persist
    data, note = persist.load(path, COUNTER_VERSION)
    if data is None:
        if note is None or note.endswith(": no record"):
            return 0, None
        return 0, "telecommand counter %s: %s; counting from 0" % (path, note)
    if len(data) != 4:
        return 0, "telecommand counter %s: %d-byte record; counting from 0" % (path, len(data))
    return struct.unpack("<I", data)[0], note


def save_counter(path, n):
    # The counter as a 4-byte record of the persistent store.  Raises OSError when no medium
    # takes it (a drive read-only to the code and no NVM) for the caller to log.
    from adcs import persist
    persist.save(path, struct.pack("<I", n), COUNTER_VERSION)


def load_keys(path, engine="auto"):
    # The key file -> ({spi: HMAC}, errors).  Never raises; a bad line is skipped with a reason.
    keys = {}
    errors = []
    try:
        with open(path, "rb") as f:
            raw = f.read(1024)
    except OSError:
        return keys, errors
    from adcs.sha256 import HMAC          # only with a key file: its import costs board RAM
    lines = raw.split(b"\n")
    for i in range(len(lines)):
        try:
            line = lines[i].decode().strip()
            if not line or line[0] == "#":
                continue
            parts = line.split()
            spi = int(parts[0])
            hx = parts[1]
            if len(parts) != 2 or not (1 <= spi <= 0xFFFF) or len(hx) % 2 or not (32 <= len(hx) <= 128):
                raise ValueError("want 'SPI HEX' with SPI 1..65535 and a 16..64-byte key")
            key = bytearray(len(hx) // 2)
            for j in range(len(key)):
                key[j] = int(hx[2 * j:2 * j + 2], 16)
            if len(keys) >= MAX_KEYS:
                raise ValueError("more than %d keys" % MAX_KEYS)
            keys[spi] = HMAC(key, engine)
        except Exception as e:  # noqa: BLE001
            errors.append("telecommand key file %s line %d skipped (%s)" % (path, i + 1, e))
    return keys, errors


# -- the encoder (ground side and tests; the flight only verifies) ------------------------------
def encode(opcode, data, spi, seq, mac_fn, version=VERSION):
    # -> the whole frame (bytes).  mac_fn(bytes) -> the 32-byte HMAC-SHA256 of its argument.
    n = len(data)
    head = struct.pack("<BBBBHHI", SYNC0, SYNC1, version, opcode, n, spi, seq)
    body = head + bytes(data)
    mac = bytes(mac_fn(body[2:]))[:MAC_LEN]
    frame = body + mac
    return frame + struct.pack("<H", crc16(frame, 2, len(frame)))


class Telecommand:
    # The flight's receiver.  ``port``: a stream with ``in_waiting`` and ``readinto`` (usb_cdc.data,
    # a radio driver's buffer) or None (then only feed()).  ``modes``, ``cal``, ``env``,
    # ``beacon``, ``cfg``: the components commands act on (methods only).
    def __init__(self, log, port, modes, cal, env, beacon, cfg, key_path=KEY_PATH, seq_path=SEQ_PATH,
                 engine="auto"):
        self.log = log
        self.port = port
        self.modes = modes
        self.cal = cal
        self.env = env
        self.beacon = beacon
        self.cfg = cfg
        self.seq_path = seq_path
        self.buf = bytearray(2 * MAX_FRAME)
        self._mv = memoryview(self.buf)
        self.n = 0
        self._age = 0
        self._mac = bytearray(32)
        self.errors = {}
        for k in ERRORS:
            self.errors[k] = 0
        self.accepted = 0
        self.rejected = 0
        self.garbage = 0            # bytes skipped looking for a sync pair
        self.port_errors = 0
        self.persist_errors = 0
        self._said = False          # one rejection event per poll
        self._budget = MACS_PER_POLL
        self.keys, errs = load_keys(key_path, engine)
        for e in errs:
            log.event(EV_TC_BAD, e)
        self.last_seq, why = load_counter(seq_path)
        if why:
            log.event(EV_TC_BAD, why)
        log.event(EV_INIT, "telecommand: %d key(s) from %s, last sequence number %d"
                  % (len(self.keys), key_path, self.last_seq))

    # -- input ----------------------------------------------------------------------------------
    def poll(self, t_ns=0):
        # Read what the port holds (never waits), then handle the complete frames (at most
        # MACS_PER_POLL of them reach the MAC check).  Never raises.
        self._said = False
        self._budget = MACS_PER_POLL
        port = self.port
        if port is not None:
            try:
                k = port.in_waiting
                space = len(self.buf) - self.n
                if k > space:
                    k = space
                if k > 0:
                    got = port.readinto(self._mv[self.n:self.n + k])
                    if got:
                        self.n += got
            except Exception:  # noqa: BLE001 - a failing port is dropped, the ADCS flies on
                self.port_errors += 1
                self.port = None
        try:
            self._process(t_ns, False, True)
        except Exception as e:  # noqa: BLE001 - never stop the ADCS: drop the buffer
            self.n = 0
            self._reject("arg", "internal %s %s" % (type(e).__name__, e))

    def feed(self, data, t_ns=0, final=True):
        # Handle bytes from elsewhere (in chunks that fit the buffer); ``final``: nothing more
        # follows, so a partial frame left at the end is truncated.  -> accepted count.
        self._said = False
        self._budget = 1 << 30
        i = 0
        while i < len(data):
            k = min(len(self.buf) - self.n, len(data) - i)
            self.buf[self.n:self.n + k] = data[i:i + k]
            self.n += k
            i += k
            self._process(t_ns, False, False)
        self._process(t_ns, final, False)
        return self.accepted

    # -- parsing --------------------------------------------------------------------------------
    def _drop(self, k):
        # forget the first k buffered bytes
        b = self.buf
        m = self.n - k
        for j in range(m):
            b[j] = b[j + k]
        self.n = m
        self._age = 0

    def _resync(self):
        # drop up to the next candidate sync pair after position 0
        b = self.buf
        n = self.n
        i = 1
        while i < n and not (b[i] == SYNC0 and (i + 1 == n or b[i + 1] == SYNC1)):
            i += 1
        self.garbage += i
        self._drop(i)

    def _process(self, t_ns, final, poll):
        # every complete frame at the front of the buffer; a partial one waits (``poll``: one
        # more poll of waiting for it, TIMEOUT_POLLS at most; ``final``: nothing more comes)
        b = self.buf
        aged = not poll
        while self.n > 0:
            if b[0] != SYNC0 or (self.n > 1 and b[1] != SYNC1):
                self._resync()
                continue
            if self.n >= 6:
                dlen = b[4] | (b[5] << 8)
                if b[2] != VERSION or dlen > MAX_DATA:
                    i = self._sync_inside(6, final)
                    if i > 0:                     # a header cut short by the next frame's
                        self._reject("truncated", "frame cut short (%d bytes)" % i)
                        self._drop(i)
                        continue
                    if i == 0:
                        if b[2] != VERSION:
                            self._reject("version", "version %d" % b[2])
                        else:
                            self._reject("oversize", "length %d > %d" % (dlen, MAX_DATA))
                        self._resync()
                        continue
                    # i < 0: the next frame's header may be arriving: wait as for a partial frame
                else:
                    total = HEADER + dlen + MAC_LEN + CRC_LEN
                    if self.n >= total:
                        used = self._frame(total, dlen, t_ns, final)
                        if used == 0:             # the MAC budget of this poll is spent
                            break
                        if used > 0:
                            self._drop(used)
                            continue
                        # used < 0: as above, wait for the bytes that decide
            # a partial frame: wait for the rest, unless it is stale, cannot fit or nothing follows
            if not aged:
                self._age += 1
                aged = True
            if final or self._age > TIMEOUT_POLLS or self.n == len(b):
                self._reject("truncated", "frame cut short (%d bytes)" % self.n)
                self._resync()
                continue
            break

    def _sync_inside(self, total, final):
        # another frame header (sync pair + version) starts at 2 .. total - 1: this one was cut
        # short there.  -> its position, 0 (none), or -1 when a candidate runs into the end of
        # the buffer and more bytes may still come (not ``final``)
        b = self.buf
        n = self.n
        end = total if total < n else n
        for i in range(2, end):
            if b[i] == SYNC0:
                if i + 2 >= n:
                    if not final and (i + 1 >= n or b[i + 1] == SYNC1):
                        return -1
                elif b[i + 1] == SYNC1 and b[i + 2] == VERSION:
                    return i
        return 0

    def _frame(self, total, dlen, t_ns, final):
        # verify and execute the complete frame at 0; -> the bytes it used (0: the MAC budget is
        # spent, -1: cannot tell a cut frame from noise before more bytes come)
        b = self.buf
        if crc16(b, 2, total - CRC_LEN) != (b[total - 2] | (b[total - 1] << 8)):
            i = self._sync_inside(total, final)
            if i < 0:
                return -1
            if i:
                self._reject("truncated", "frame cut short (%d bytes)" % i)
                return i              # the next frame starts at i: keep it
            self._reject("crc", "CRC")
            return total
        spi = b[6] | (b[7] << 8)
        key = self.keys.get(spi)
        if key is None:
            self._reject("spi", "no key for SPI %d" % spi)
            return total
        if self._budget <= 0:
            return 0
        self._budget -= 1
        end = HEADER + dlen
        mac = key.digest_into(b, 2, end, self._mac)
        diff = 0
        for j in range(MAC_LEN):
            diff |= mac[j] ^ b[end + j]
        if diff:
            self._reject("mac", "MAC mismatch (SPI %d)" % spi)
            return total
        seq = struct.unpack_from("<I", b, 8)[0]
        if seq <= self.last_seq:
            self._reject("replay", "sequence number %d not above %d" % (seq, self.last_seq))
            return total
        op = b[3]
        spec = OPCODES.get(op)
        if spec is None:
            self._count_used(seq)
            self._reject("opcode", "opcode 0x%02x" % op)
            return total
        if not (spec[1] <= dlen <= spec[2]):
            self._count_used(seq)
            self._reject("length", "%s with %d data bytes" % (spec[0], dlen))
            return total
        self._count_used(seq)
        try:
            why = self._execute(op, HEADER, dlen, t_ns)
        except Exception as e:  # noqa: BLE001 - a failing handler is a rejected command
            why = "%s %s" % (type(e).__name__, e)
        if why is not None:
            self._reject("arg", "%s #%d: %s" % (spec[0], seq, why))
            return total
        self.accepted += 1
        self.log.event(EV_TC_OK, "telecommand %s #%d accepted" % (spec[0], seq))
        return total

    def _count_used(self, seq):
        # an authenticated, fresh frame: its number is used up, persisted before anything executes
        self.last_seq = seq
        try:
            save_counter(self.seq_path, seq)
        except Exception as e:  # noqa: BLE001 - read-only drive (development boot): logged
            self.persist_errors += 1
            self.log.event(EV_TC_BAD, "telecommand counter not saved (%s %s)" % (type(e).__name__, e))

    def _reject(self, kind, why):
        self.errors[kind] += 1
        self.rejected += 1
        if not self._said:
            self._said = True
            self.log.event(EV_TC_BAD, "telecommand rejected (%s): %s" % (kind, why))

    # -- commands -------------------------------------------------------------------------------
    def _execute(self, op, i, n, t_ns):
        # -> None (done) or the reason the argument is refused
        b = self.buf
        if op == SET_MODE:
            m = b[i]
            if not (1 <= m <= 7):
                return "mode %d not in 1..7" % m
            if m == 7:
                self.modes.enter_safe("telecommand")
            else:
                self.modes.set_mode(m, "telecommand")
            return None
        if op == SET_CONFIG:
            return self._set_config(i, n)
        if op == UPLOAD_ORBIT:
            v = struct.unpack_from("<3f3fq", b, i)
            for x in v[:6]:
                if x != x or x > 1e5 or x < -1e5:
                    return "non-finite or absurd state"
            r = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
            if not (6378.0 ** 2 < r < 50000.0 ** 2):
                return "|r| outside 6378..50000 km"
            return self.env.set_orbit([v[0], v[1], v[2]], [v[3], v[4], v[5]], v[6])
        if op == UPLOAD_CAL:
            which = b[i]
            want = 1 + (36 if which & CAL_MAG else 0) + (72 if which & CAL_DIODES else 0)
            if which == 0 or which > 3 or n != want:
                return "which=%d with %d bytes" % (which, n)
            j = i + 1
            mag = diodes = None
            if which & CAL_MAG:
                mag = struct.unpack_from("<9f", b, j)
                j += 36
            if which & CAL_DIODES:
                diodes = struct.unpack_from("<18f", b, j)
            for vals in (mag, diodes):
                if vals is not None:
                    for x in vals:
                        if x != x or x > 1e4 or x < -1e4:
                            return "non-finite or absurd calibration value"
            return self.cal.upload(mag, diodes, t_ns)
        if op == CLEAR_CAL:
            which = b[i]
            if which == 0 or which > 3:
                return "which=%d" % which
            self.cal.clear(bool(which & CAL_MAG), bool(which & CAL_DIODES), t_ns)
            return None
        if op == REQUEST_TLM:
            self.beacon.request()
            return None
        return "opcode"

    def _set_config(self, i, n):
        from adcs import config
        b = self.buf
        end = i + n
        save = b[i]
        kl = b[i + 1]
        j = i + 2 + kl
        if save > 1 or j + 1 > end:
            return "malformed"
        key = bytes(b[i + 2:j]).decode()
        if config.spec(key) is None:
            return "unknown key %r" % key
        typ = b[j]
        j += 1
        sizes = (4, 4, 1, -1, 12)
        if typ > 4:
            return "value type %d" % typ
        if typ == 3:
            if j >= end:
                return "malformed"
            sl = b[j]
            j += 1
            if j + sl != end:
                return "malformed"
            value = bytes(b[j:end]).decode()
        else:
            if j + sizes[typ] != end:
                return "malformed"
            if typ == 0:
                value = struct.unpack_from("<i", b, j)[0]
            elif typ == 1:
                value = struct.unpack_from("<f", b, j)[0]
            elif typ == 2:
                value = bool(b[j])
            else:
                value = list(struct.unpack_from("<3f", b, j))
        try:
            v = config.validate(key, value)
        except ValueError as e:
            return str(e)
        trial = config.Config(self.cfg.as_dict())      # the relations between keys, on a copy
        setattr(trial, key, v)
        config.cross_check(trial)
        if trial.errors:
            return trial.errors[0]
        setattr(self.cfg, key, v)
        if save:
            try:
                config.save(self.cfg.as_dict(), self.cfg.source or "/adcs_config.json")
            except Exception as e:  # noqa: BLE001 - applied in RAM, not on the drive
                self.log.event(EV_TC_BAD, "config %s set, not saved (%s %s)" % (key, type(e).__name__, e))
        return None
