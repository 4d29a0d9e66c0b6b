# Telemetry dictionary (F Prime style) shared by flight and ground, and the
# beacon packer (flight) / decoder (ground).
#
# The dictionary is *plain data* so that ground tools can import this file by
# path (no ulab, no CircuitPython modules needed):
#
# * ``CHANNELS``: (id, name, struct code, count, unit, description).  Ids are
#   stable and never reused; 0x01xx ADCS core, 0x02xx estimator, 0x03xx
#   calibration, 0x04xx health.
# * ``EVENTS``: (id, name, severity, format).
# * ``MODES``: mode number -> name (the state machine in app.py uses these).
# * ``BEACON``: the channel ids of one beacon, in order.  A beacon is
#   ``<2sBIH`` header (sync b"AB", dictionary version, dictionary hash, sequence)
#   followed by the channels, little-endian, no padding, then (version 2) a CRC-16/CCITT-FALSE
#   of everything after the sync (``crc16``: the one CRC of the flight's frames, also used by the
#   telecommand frames, adcs/telecommand.py).
#
# The dictionary hash (FNV-1a over version + every beacon channel's name, code
# and count) is carried in every beacon; the ground decoder refuses a beacon whose
# version or hash differs from its own dictionary.
import struct

DICT_VERSION = 3                # 2: CRC trailer, telecommand channels and events; 3: SENSOR event

SYNC = b"AB"
HEADER_FMT = "<2sBIH"

# Mode numbers (telemetry channel 'mode').
MODES = (
    (0, "BOOT"),
    (1, "DETUMBLE"),
    (2, "MAG_CAL"),
    (3, "DIODE_CAL"),
    (4, "FINE_DETUMBLE"),
    (5, "MEKF"),
    (6, "POINTING"),
    (7, "SAFE"),
)

# (id, name, struct code, count, unit, description)
CHANNELS = (
    (0x0100, "t_s", "I", 1, "s", "board time, whole seconds since J2000 (UTC)"),
    (0x0101, "cycle", "I", 1, "", "control cycles since boot"),
    (0x0102, "mode", "B", 1, "", "ADCS mode number (MODES)"),
    (0x0103, "mode_time_s", "I", 1, "s", "time in the current mode"),
    (0x0104, "flags", "H", 1, "", "bit 0 sun (diodes), 1 lit (model), 2 magcal ok, 3 diodecal ok, "
                                     "4 position ok, 5 gyro ok, 6 mag ok, 7 sun read ok, 8 coils on, "
                                     "9 IGRF extrapolated beyond its table"),
    (0x0105, "dipole_Am2", "f", 3, "A m^2", "commanded dipole, body frame"),
    (0x0106, "rate_deg_s", "f", 1, "deg/s", "|gyro - bias estimate|"),
    (0x0200, "q_est", "f", 4, "", "estimated attitude quaternion, body->inertial, scalar first"),
    (0x0201, "bias_est_rad_s", "f", 3, "rad/s", "estimated gyro bias"),
    (0x0202, "sigma_att_deg", "f", 1, "deg", "attitude 1-sigma (largest axis) from the MEKF factor"),
    (0x0203, "sigma_bias_deg_s", "f", 1, "deg/s", "gyro-bias 1-sigma (largest axis)"),
    (0x0204, "mag_body_uT", "f", 3, "uT", "calibrated magnetometer reading, body frame"),
    (0x0205, "sun_body", "f", 3, "", "unit Sun vector from the diodes, body frame (0 in eclipse)"),
    (0x0300, "magcal_tries", "B", 1, "", "magnetometer calibration attempts"),
    (0x0301, "magcal_samples", "H", 1, "", "samples collected in the current attempt"),
    (0x0302, "magcal_bias_uT", "f", 3, "uT", "estimated magnetometer bias"),
    (0x0303, "diode_C_mean", "f", 1, "", "mean estimated diode scale factor"),
    (0x0400, "faults", "H", 1, "", "module exceptions caught"),
    (0x0401, "mem_errors", "H", 1, "", "MemoryError caught"),
    (0x0402, "read_errors", "H", 1, "", "sensor reads that returned False"),
    (0x0403, "mem_free", "I", 1, "B", "gc.mem_free() after the cycle's collection"),
    (0x0404, "cycle_ms", "H", 1, "ms", "compute time of the last cycle"),
    (0x0405, "slips", "H", 1, "", "cycles that overran their period"),
    (0x0406, "last_event", "H", 1, "", "id of the most recent event"),
    (0x0500, "tc_accepted", "H", 1, "", "telecommands accepted and executed"),
    (0x0501, "tc_rejected", "H", 1, "", "telecommand frames rejected (forged, replayed, truncated, ...)"),
    (0x0502, "tc_seq", "I", 1, "", "last accepted telecommand sequence number (anti-replay counter)"),
)

# (id, name, severity, format)
EVENTS = (
    (0x0001, "BOOT", "ACTIVITY_HI", "ADCS start, board %s, config %s"),
    (0x0002, "CONFIG_ERROR", "WARNING_LO", "%s"),
    (0x0003, "MODE_CHANGE", "ACTIVITY_HI", "mode %s -> %s (%s)"),
    (0x0004, "MAGCAL_SOLVED", "ACTIVITY_HI", "magnetometer calibrated: %s"),
    (0x0005, "MAGCAL_FAILED", "WARNING_LO", "magnetometer calibration failed: %s"),
    (0x0006, "FAULT", "WARNING_HI", "%s"),
    (0x0007, "MEMORY_ERROR", "WARNING_HI", "MemoryError in %s"),
    (0x0008, "SAFE", "WARNING_HI", "entering SAFE: %s"),
    (0x0009, "DIODECAL_DONE", "ACTIVITY_HI", "diodes calibrated: %s"),
    (0x000A, "TIMEOUT", "WARNING_LO", "%s"),
    (0x000B, "MODULE_MISSING", "WARNING_LO", "%s"),
    (0x000C, "INIT", "ACTIVITY_LO", "%s"),
    (0x000D, "TC_ACCEPTED", "ACTIVITY_HI", "telecommand %s #%d accepted"),
    (0x000E, "TC_REJECTED", "WARNING_HI", "telecommand rejected (%s): %s"),
    (0x000F, "SENSOR", "WARNING_LO", "%s"),
)

# channel ids in one beacon
BEACON = (
    0x0100, 0x0101, 0x0102, 0x0103, 0x0104, 0x0105, 0x0106,
    0x0200, 0x0201, 0x0202, 0x0203, 0x0204, 0x0205,
    0x0300, 0x0301, 0x0302, 0x0303,
    0x0400, 0x0401, 0x0402, 0x0403, 0x0404, 0x0405, 0x0406,
    0x0500, 0x0501, 0x0502,
)

# CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor; check value of
# b"123456789" is 0x29B1), four bits per step: the CCSDS frame error control field
_CRC_T = (0x0000, 0x1021, 0x2042, 0x3063, 0x4084, 0x50A5, 0x60C6, 0x70E7,
          0x8108, 0x9129, 0xA14A, 0xB16B, 0xC18C, 0xD1AD, 0xE1CE, 0xF1EF)


def crc16(buf, start=0, end=None, crc=0xFFFF):
    # CRC-16/CCITT-FALSE of buf[start:end], no allocation
    if end is None:
        end = len(buf)
    t = _CRC_T
    for i in range(start, end):
        b = buf[i]
        crc = ((crc << 4) & 0xFFFF) ^ t[(crc >> 12) ^ (b >> 4)]
        crc = ((crc << 4) & 0xFFFF) ^ t[(crc >> 12) ^ (b & 0x0F)]
    return crc


_INT_RANGE = {"B": (0, 255), "H": (0, 65535), "I": (0, 4294967295), "b": (-128, 127), "h": (-32768, 32767)}


def channel(cid):
    # The CHANNELS row with id ``cid`` (ValueError naming the id if absent).
    for row in CHANNELS:
        if row[0] == cid:
            return row
    raise ValueError("telemetry: no channel with id 0x%04x" % cid)


def event_id(name):
    for row in EVENTS:
        if row[1] == name:
            return row[0]
    raise ValueError("telemetry: no event named %r" % name)


def mode_name(num):
    for n, s in MODES:
        if n == num:
            return s
    return "?%d" % num



def _fnv1a(text, h=0x811C9DC5):
    for ch in text:
        h ^= ord(ch)
        h = (h * 0x01000193) & 0xFFFFFFFF
    return h


def dictionary_hash():
    # FNV-1a 32-bit hash of the version and the beacon layout.
    h = _fnv1a("v%d;" % DICT_VERSION)
    for cid in BEACON:
        row = channel(cid)
        h = _fnv1a("%d:%s:%s:%d;" % (row[0], row[1], row[2], row[3]), h)
    return h


def beacon_format():
    fmt = HEADER_FMT
    for cid in BEACON:
        row = channel(cid)
        fmt += ("%d%s" % (row[3], row[2])) if row[3] > 1 else row[2]
    return fmt


def beacon_names():
    # Flattened value names of the beacon body, e.g. 'q_est[0]'.
    out = []
    for cid in BEACON:
        row = channel(cid)
        if row[3] == 1:
            out.append(row[1])
        else:
            for i in range(row[3]):
                out.append("%s[%d]" % (row[1], i))
    return out


BODY_FORMAT = beacon_format()            # header + channels
BODY_SIZE = struct.calcsize(BODY_FORMAT)
BEACON_FORMAT = BODY_FORMAT + "H"         # + the CRC
BEACON_SIZE = BODY_SIZE + 2
BEACON_VALUES = len(beacon_names())
DICT_HASH = dictionary_hash()


def _clamp_codes():
    codes = []
    for cid in BEACON:
        row = channel(cid)
        for _ in range(row[3]):
            codes.append(row[2])
    return codes


class BeaconPacker:
    # Flight side.  ``values`` is a preallocated list of BEACON_VALUES
    # scalars in beacon order (fill it in place, then call ``pack``); integers
    # are clamped to their field range so a counter overflow never raises.

    def __init__(self):
        self.buf = bytearray(BEACON_SIZE)
        self.values = [0] * BEACON_VALUES
        self._codes = _clamp_codes()
        self.seq = 0

    def index(self, name):
        # Index of the first value of channel ``name`` in ``values``.
        i = 0
        for cid in BEACON:
            row = channel(cid)
            if row[1] == name:
                return i
            i += row[3]
        raise ValueError("telemetry: channel %r not in the beacon" % name)

    def pack(self):
        v = self.values
        codes = self._codes
        for i in range(len(v)):
            c = codes[i]
            if c == "f":
                x = v[i]
                if not isinstance(x, float):
                    v[i] = float(x)
            else:
                lo, hi = _INT_RANGE[c]
                x = int(v[i])
                v[i] = lo if x < lo else (hi if x > hi else x)
        self.seq = (self.seq + 1) & 0xFFFF
        struct.pack_into(BODY_FORMAT, self.buf, 0, SYNC, DICT_VERSION, DICT_HASH, self.seq, *v)
        struct.pack_into("<H", self.buf, BODY_SIZE, crc16(self.buf, 2, BODY_SIZE))
        return self.buf


def decode_beacon(data):
    # Ground side: bytes -> dict {channel name: value or tuple, 'seq': n}.
    # Raises ValueError naming the problem (length, sync, version, hash, CRC).
    data = bytes(data)
    if len(data) != BEACON_SIZE:
        raise ValueError("telemetry: beacon is %d bytes, dictionary v%d expects %d"
                         % (len(data), DICT_VERSION, BEACON_SIZE))
    vals = struct.unpack(BEACON_FORMAT, data)
    sync, ver, h, seq = vals[0], vals[1], vals[2], vals[3]
    if sync != SYNC:
        raise ValueError("telemetry: bad sync %r (expected %r)" % (sync, SYNC))
    if ver != DICT_VERSION:
        raise ValueError("telemetry: beacon dictionary version %d, ground has %d" % (ver, DICT_VERSION))
    if h != DICT_HASH:
        raise ValueError("telemetry: beacon dictionary hash 0x%08x, ground has 0x%08x" % (h, DICT_HASH))
    c = crc16(data, 2, BODY_SIZE)
    if vals[-1] != c:
        raise ValueError("telemetry: beacon CRC 0x%04x, computed 0x%04x" % (vals[-1], c))
    out = {"seq": seq}
    i = 4
    for cid in BEACON:
        row = channel(cid)
        n = row[3]
        out[row[1]] = vals[i] if n == 1 else tuple(vals[i:i + n])
        i += n
    out["mode_name"] = mode_name(out["mode"])
    return out


def dictionary_json():
    # The dictionary as a JSON-able dict (F Prime 'dictionary' layout:
    # metadata, channels, events, packets).
    return {
        "metadata": {"dictionarySpecVersion": "adcs-1", "projectVersion": DICT_VERSION,
                     "hash": "0x%08x" % DICT_HASH, "beaconSize": BEACON_SIZE},
        "channels": [{"id": r[0], "name": r[1], "type": r[2], "count": r[3], "unit": r[4],
                      "description": r[5]} for r in CHANNELS],
        "events": [{"id": r[0], "name": r[1], "severity": r[2], "format": r[3]} for r in EVENTS],
        "packets": [{"name": "BEACON", "header": HEADER_FMT, "channels": list(BEACON),
                     "trailer": "<H CRC-16/CCITT-FALSE of bytes 2 .. end-2"}],
        "modes": [{"id": n, "name": s} for n, s in MODES],
    }
