"""Mission progress that tells the truth about the time left (desktop only; tqdm).

The twin flies a cycle several times faster before the estimator starts than after (issue 16:
about 800 cycles per CPU-second in DETUMBLE / MAG_CAL against about 190 with the filter running), so
a bar that divides the cycles left by the mean rate so far promises a mission several times
shorter than it is.  ``MissionProgress`` measures the wall time of each cycle in two classes —
*before the filter* and *filter running* (``adcs.est.ready``) — and predicts the time left as

    cycles left before the filter starts x recent s/cycle before the filter
  + cycles left after that             x recent s/cycle with the filter running

The cycles left before the filter follow from the flight config the mission flies: the rest of
the magnetometer calibration (``magcal_samples`` x ``magcal_sample_s``, less the samples taken)
and the gyro-bias window before TRIAD (``bias_init_s``); DETUMBLE's length depends on the
dynamics and is taken as ending now.  Until a filter cycle has been timed, its cost is the
DETUMBLE / MAG_CAL cycle cost times ``POST_FILTER_COST_RATIO`` (measured, below); after that, the mean of the
last ``WINDOW`` filter cycles, which follows the filter's size as the phases change (the
calibrating filter of DIODE_CAL is larger than the attitude-only one of MEKF/POINTING).

``fraction_done()`` is the expected fraction of the run's *time* done, so a campaign bar built
from it (``adcs montecarlo``) moves evenly in time.
"""
import sys
import time
from collections import deque

# Wall time of a cycle with the estimator running over one before it.  Measured after issue 16's
# speed work: `ADCS_BENCH_REPEATS=4 adcs bench --only mission_speed` on 2026-12-17 at f750378, 1,329
# cycles per CPU-second before the filter against 316 with it (4.2; 999 against 212, 4.7, at
# acab00b; 390 against 50, 7.8, before the speed work).  Only the prior until the first filter
# cycles are timed.
POST_FILTER_COST_RATIO = 4.2
WINDOW = 200               # cycles in the moving mean of each class
MODE_DETUMBLE, MODE_MAG_CAL, MODE_DIODE_CAL = 1, 2, 3


class MissionProgress:
    """Per-cycle progress of one mission: ``step(adcs)`` once per flight cycle.

    n_cycles: the cycles the mission will fly; cfg: the flight config (adcs.config.Config);
    bar: draw a tqdm bar on ``file``; on_update: ``f(progress)`` called at most every
    ``every_s`` seconds of wall time (a campaign worker reports through it)."""

    def __init__(self, n_cycles, cfg, bar=True, desc="mission", file=None, on_update=None, every_s=0.5,
                 clock=time.perf_counter):
        self.n_total = max(1, int(n_cycles))
        self.cycle_s = float(cfg.cycle_ms) / 1000.0
        self.magcal_s = float(cfg.magcal_samples) * float(cfg.magcal_sample_s)
        self.magcal_sample_s = float(cfg.magcal_sample_s)
        self.magcal_samples = int(cfg.magcal_samples)
        self.bias_init_s = float(getattr(cfg, "bias_init_s", 0.0))
        self.k = 0
        self.clock = clock
        self.t0 = clock()
        self._last = self.t0
        self._dt = {False: deque(maxlen=WINDOW), True: deque(maxlen=WINDOW)}
        self._sum = {False: 0.0, True: 0.0}
        self._n = {False: 0, True: 0}
        self._cheap = deque(maxlen=WINDOW)
        self.mode = None
        self.filter_on = False
        self._magcal_n = 0
        self._mode_since_k = 0
        self.on_update = on_update
        self.every_s = float(every_s)
        self._next_update = self.t0
        self.bar = None
        if bar:
            from tqdm import tqdm

            self.bar = tqdm(total=self.n_total, unit="cyc", desc=desc, mininterval=0.5, file=file or sys.stderr,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} cyc [{elapsed}{postfix}]")

    # -- measurements ------------------------------------------------------------------------
    def step(self, adcs):
        now = self.clock()
        dt = now - self._last
        self._last = now
        est = getattr(adcs, "est", None)
        on = bool(getattr(est, "ready", False))
        mode = getattr(adcs, "mode", None)
        if mode != self.mode:
            self.mode = mode
            self._mode_since_k = self.k
        self.filter_on = on
        mc = getattr(adcs, "magcal", None)
        self._magcal_n = int(getattr(mc, "n", 0) or 0) if mc is not None else 0
        if self.k > 0:                 # the first call times the set-up, not a cycle
            d = self._dt[on]
            if len(d) == d.maxlen:
                self._sum[on] -= d[0]
            d.append(dt)
            self._sum[on] += dt
            self._n[on] += 1
            if not on and mode in (MODE_DETUMBLE, MODE_MAG_CAL):
                self._cheap.append(dt)      # the prior's base: DIODE_CAL before TRIAD costs more
        self.k += 1
        if self.bar is not None:
            self.bar.update(1)
        if now >= self._next_update:
            self._next_update = now + self.every_s
            if self.bar is not None:
                self.bar.set_postfix_str(self.postfix(), refresh=False)
            if self.on_update is not None:
                self.on_update(self)

    def s_per_cycle(self, filter_on):
        d = self._dt[filter_on]
        if d:
            return self._sum[filter_on] / len(d)
        other = self._dt[not filter_on]
        if not other:
            return None
        if filter_on and self._cheap:
            return sum(self._cheap) / len(self._cheap) * POST_FILTER_COST_RATIO
        m = self._sum[not filter_on] / len(other)
        return m * POST_FILTER_COST_RATIO if filter_on else m / POST_FILTER_COST_RATIO

    # -- prediction --------------------------------------------------------------------------
    def cycles_before_filter(self):
        """Cycles still to fly before the estimator starts (0 once it runs)."""
        if self.filter_on:
            return 0
        c = self.cycle_s
        if self.mode == MODE_DETUMBLE:
            s = self.magcal_s + self.bias_init_s
        elif self.mode == MODE_MAG_CAL:
            s = max(0, self.magcal_samples - self._magcal_n) * self.magcal_sample_s + self.bias_init_s
        elif self.mode == MODE_DIODE_CAL:
            s = max(0.0, self.bias_init_s - (self.k - self._mode_since_k) * c)
        else:
            s = 0.0
        return int(round(s / c))

    def eta_s(self):
        """Predicted wall seconds left, or None before the first cycle is timed."""
        left = max(0, self.n_total - self.k)
        pre = min(left, self.cycles_before_filter())
        a, b = self.s_per_cycle(False), self.s_per_cycle(True)
        if (pre and a is None) or (left - pre and b is None):
            return None
        return pre * (a or 0.0) + (left - pre) * (b or 0.0)

    def elapsed_s(self):
        return self._last - self.t0

    def fraction_done(self):
        """Expected fraction of this mission's wall time done (cycles, when nothing is timed yet)."""
        eta = self.eta_s()
        if eta is None:
            return self.k / self.n_total
        el = self.elapsed_s()
        return el / (el + eta) if el + eta > 0 else 1.0

    def postfix(self):
        eta = self.eta_s()
        from boards.twin.mission import MODE_NAMES

        name = MODE_NAMES[self.mode] if isinstance(self.mode, int) and 0 <= self.mode < len(MODE_NAMES) else "-"
        spc = self.s_per_cycle(self.filter_on)
        rate = ("%.0f cyc/s" % (1.0 / spc)) if spc else "-"
        return "ETA %s, %s %s%s" % (_hms(eta) if eta is not None else "?", name, rate,
                                    "" if self.filter_on else " (filter not started)")

    def close(self):
        if self.bar is not None:
            self.bar.set_postfix_str(self.postfix(), refresh=False)
            self.bar.close()


def _hms(s):
    s = int(round(s))
    h, r = divmod(s, 3600)
    m, sec = divmod(r, 60)
    return "%d:%02d:%02d" % (h, m, sec) if h else "%02d:%02d" % (m, sec)
