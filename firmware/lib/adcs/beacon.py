# The telemetry beacon and the REPL status line: every ``beacon_every`` cycles the beacon's
# channels (the versioned dictionary in adcs/telemetry.py) are filled from the components'
# records and packed; every ``status_every`` cycles one status line is printed.
#
#     bc = Beacon(cfg, log)
#     bc.update(cycle, clock, modes, meas, env, est, cal, health, counters, dipole, coils_on)
#     bc.last                                  # the last packed beacon (bytes) or None
#
# The data port: when boot.py has enabled CircuitPython's second USB CDC channel
# (usb_cdc.enable(console=True, data=True)) and a host has it open, every packed beacon is also
# written there as one binary frame: exactly the BEACON_SIZE bytes of the dictionary's layout
# (sync b"AB", version, hash, sequence, channels, CRC-16), no other framing; the ground finds frames
# by that 7-byte header (ground/monitor.py).  The write is the preallocated buffer with a zero
# write timeout (never blocks, allocates nothing); with no data channel (stock boot.py, the
# twin) nothing changes.  The REPL keeps its text lines only.
#
# CircuitPython only.
from adcs import telemetry as tlm
from adcs.events import NS
from adcs.linalg import norm3

try:
    import usb_cdc
    _DATA = usb_cdc.data           # None unless boot.py enabled the data channel
except (ImportError, AttributeError):
    _DATA = None

_NAMES = ("t_s", "cycle", "mode", "mode_time_s", "flags", "dipole_Am2", "rate_deg_s", "q_est",
          "bias_est_rad_s", "sigma_att_deg", "sigma_bias_deg_s", "mag_body_uT", "sun_body",
          "magcal_tries", "magcal_samples", "magcal_bias_uT", "diode_C_mean", "faults",
          "mem_errors", "read_errors", "mem_free", "cycle_ms", "slips", "last_event", "tc_accepted",
          "tc_rejected", "tc_seq")


def flags(meas, env, cal, coils_on):
    # Channel 'flags' (telemetry.CHANNELS 0x0104): bit 0 sun (diodes), 1 lit (model),
    # 2 magcal ok, 3 diodecal ok, 4 position ok, 5 gyro ok, 6 mag ok, 7 sun read ok, 8 coils on,
    # 9 IGRF extrapolated beyond its table.
    f = 0
    if meas.in_sun:
        f |= 1
    if env.lit_model:
        f |= 2
    if cal.magcal_done:
        f |= 4
    if cal.diodecal_done:
        f |= 8
    if env.pos_valid:
        f |= 16
    if meas.ok_gyro:
        f |= 32
    if meas.ok_mag:
        f |= 64
    if meas.ok_sun:
        f |= 128
    if coils_on:
        f |= 256
    if env.igrf_extrapolated:
        f |= 512
    return f


class Beacon:
    def __init__(self, cfg, log):
        self.cfg = cfg
        self.log = log
        self.packer = tlm.BeaconPacker()
        self.last = None
        self.port = _DATA
        self.port_errors = 0           # data-port writes that raised (the port is then dropped)
        self._requested = False        # a telecommand asked for a beacon (REQUEST_TLM)
        if self.port is not None:
            try:
                self.port.write_timeout = 0
            except Exception:  # noqa: BLE001 - a port without the attribute still works
                pass
        bi = self.packer.index
        self._ti = {}
        for name in _NAMES:
            self._ti[name] = bi(name)

    def request(self):
        # Pack and send a beacon at the next update, whatever beacon_every says (REQUEST_TLM).
        self._requested = True

    def update(self, n, clock, modes, meas, env, est, cal, health, counters, dipole, coils_on):
        # Cycle ``n``: fill and pack the beacon when due, print the status line when due.
        # ``counters``: read_errors, mem_free, cycle_ms, slips and the telecommand counters
        # tc_accepted, tc_rejected, tc_seq as attributes (the application).
        cfg = self.cfg
        be = int(cfg.beacon_every)
        if (be > 0 and n % be == 0) or self._requested:
            self._requested = False
            v = self.packer.values
            ti = self._ti
            mc = cal.magcal
            v[ti["t_s"]] = clock.t_ns // NS
            v[ti["cycle"]] = n
            v[ti["mode"]] = modes.mode
            v[ti["mode_time_s"]] = modes.mode_s()
            v[ti["flags"]] = flags(meas, env, cal, coils_on)
            i = ti["dipole_Am2"]
            for k in range(3):
                v[i + k] = float(dipole[k])
            v[ti["rate_deg_s"]] = meas.rate_deg_s
            i = ti["q_est"]
            for k in range(4):
                v[i + k] = float(est.q_est[k])
            i = ti["bias_est_rad_s"]
            for k in range(3):
                v[i + k] = float(est.bias_est[k])
            v[ti["sigma_att_deg"]] = est.sigma_att_deg
            v[ti["sigma_bias_deg_s"]] = est.sigma_bias_deg_s
            i = ti["mag_body_uT"]
            for k in range(3):
                v[i + k] = float(meas.mag_body[k])
            i = ti["sun_body"]
            for k in range(3):
                v[i + k] = float(meas.sun_body[k])
            v[ti["magcal_tries"]] = cal.magcal_tries
            v[ti["magcal_samples"]] = mc.n if mc is not None else 0
            i = ti["magcal_bias_uT"]
            for k in range(3):
                v[i + k] = float(mc.bias[k]) if mc is not None else 0.0
            v[ti["diode_C_mean"]] = cal.C_mean()
            v[ti["faults"]] = health.faults
            v[ti["mem_errors"]] = health.mem_errors
            v[ti["read_errors"]] = counters.read_errors
            v[ti["mem_free"]] = counters.mem_free
            v[ti["cycle_ms"]] = counters.cycle_ms
            v[ti["slips"]] = counters.slips
            v[ti["last_event"]] = self.log.last_event
            v[ti["tc_accepted"]] = counters.tc_accepted
            v[ti["tc_rejected"]] = counters.tc_rejected
            v[ti["tc_seq"]] = counters.tc_seq
            self.last = self.packer.pack()
            port = self.port
            if port is not None and port.connected:
                try:
                    port.write(self.last)
                except Exception:  # noqa: BLE001 - telemetry never stops the ADCS
                    self.port_errors += 1
                    self.port = None
        se = int(cfg.status_every)
        if se > 0 and n % se == 0 and self.log.printing():
            self.log.say(status_line(clock, modes, meas, env, est, cal, health, counters.mem_free))


def status_line(clock, modes, meas, env, est, cal, health, mem_free):
    # One line for the USB REPL.
    mc = cal.magcal
    return ("[%d] %s t=%ds rate=%.2fdeg/s |B|=%.1fuT sun=%d lit=%d sig_att=%.2fdeg "
            "mag=%d/%d faults=%d mem=%d free=%d" % (
                clock.since_boot_s(), modes.mode_name, modes.mode_s(), meas.rate_deg_s,
                norm3(meas.mag_body), 1 if meas.in_sun else 0, 1 if env.lit_model else 0,
                est.sigma_att_deg, mc.n if mc is not None else 0, cal.magcal_target,
                health.faults, health.mem_errors, mem_free))
