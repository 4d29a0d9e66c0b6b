"""The mission progress model (boards/twin/progress.py): its ETA knows that filter cycles cost
more than the cycles before the filter, on a scripted mission with a controlled clock, and the
campaign bar of `adcs montecarlo` moves while runs are in flight."""
import types

import pytest

from boards.twin.progress import POST_FILTER_COST_RATIO, MissionProgress

DETUMBLE, MAG_CAL, DIODE_CAL, MEKF = 1, 2, 3, 5


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _script(cfg, n_det=30, pre_s=0.002, diode_s=0.025, mekf_s=0.010, n_diode=500, n_total=1800):
    """Yield (mode, filter ready, magcal samples, seconds this cycle costs) cycle by cycle:
    DETUMBLE, MAG_CAL (a sample every magcal_sample_s), the gyro-bias window, DIODE_CAL with the
    filter, then MEKF (a smaller filter, cheaper)."""
    k = 0
    for _ in range(n_det):
        yield DETUMBLE, False, 0, pre_s
        k += 1
    n = 0
    while n < cfg.magcal_samples:
        for _ in range(cfg.magcal_sample_s):
            yield MAG_CAL, False, n, pre_s
            k += 1
        n += 1
    for _ in range(cfg.bias_init_s):
        yield DIODE_CAL, False, n, pre_s
        k += 1
    for _ in range(n_diode):
        yield DIODE_CAL, True, n, diode_s
        k += 1
    while k < n_total:
        yield MEKF, True, n, mekf_s
        k += 1


def _fly(cfg, **kw):
    clock = Clock()
    script = list(_script(cfg, **kw))
    p = MissionProgress(len(script), cfg, bar=False, clock=clock)
    adcs = types.SimpleNamespace(mode=None, est=types.SimpleNamespace(ready=False), magcal=types.SimpleNamespace(n=0))
    costs = [c for *_x, c in script]
    total = sum(costs[1:])          # the first step times the set-up, not a cycle
    out = []
    spent = 0.0
    for k, (mode, ready, n, cost) in enumerate(script):
        adcs.mode, adcs.est.ready, adcs.magcal.n = mode, ready, n
        if k:
            clock.t += cost
            spent += cost
        p.step(adcs)
        naive = spent / max(1, k) * (len(script) - 1 - k) if k else None
        out.append((k, mode, ready, p.eta_s(), total - spent, naive, p.fraction_done(), spent / total))
    return p, out


CFG = types.SimpleNamespace(cycle_ms=1000, magcal_samples=60, magcal_sample_s=10, bias_init_s=60)


def test_eta_before_the_filter_counts_the_filter_cycles_still_to_come():
    _p, out = _fly(CFG, diode_s=0.002 * POST_FILTER_COST_RATIO, mekf_s=0.002 * POST_FILTER_COST_RATIO)
    # in MAG_CAL, with only pre-filter cycles timed: the prior cost ratio is the true one here,
    # so the ETA is the time really left; the naive ETA (mean rate so far) is ~3 times short
    for k, mode, ready, eta, left, naive, _f, _tf in out[50:600:50]:
        assert mode in (MAG_CAL, DETUMBLE) and not ready
        assert eta == pytest.approx(left, rel=0.02), k
        assert naive < left / 2.5, k


def test_eta_follows_the_measured_filter_cost():
    # the filter really costs 12.5x a pre-filter cycle in DIODE_CAL, 5x in MEKF: the prior (8x)
    # is off, the measured rate corrects it within a window of filter cycles
    p, out = _fly(CFG)
    first_on = next(k for k, _m, ready, *_r in out if ready)
    for k, mode, ready, eta, left, naive, _f, _tf in out:
        if k == 0:
            assert eta is None                                # nothing timed yet
        elif k < first_on:
            assert eta == pytest.approx(left, rel=0.6)        # the prior's error, no worse
        elif k >= first_on + 20 and mode == DIODE_CAL:
            # the cycles left are costed at DIODE_CAL's rate; MEKF's cheaper ones come later
            rest_diode = sum(1 for r in out[k + 1:] if r[1] == DIODE_CAL)
            rest_mekf = len(out) - 1 - k - rest_diode
            assert eta == pytest.approx((rest_diode + rest_mekf) * 0.025, rel=1e-6)
        elif mode == MEKF and k >= first_on + 500 + 200:      # a full window of MEKF cycles
            assert eta == pytest.approx(left, rel=1e-6)
    assert p.k == len(out)


def test_fraction_done_tracks_time_not_cycles():
    _p, out = _fly(CFG, diode_s=0.002 * POST_FILTER_COST_RATIO, mekf_s=0.002 * POST_FILTER_COST_RATIO)
    fr = [(f, tf, k / len(out)) for k, _m, _r, _e, _l, _n, f, tf in out]
    k = 600        # the end of MAG_CAL: a third of the cycles, 1 / (1 + 2 x 4.2) = about a tenth of the time
    f, tf, cyc = fr[k]
    assert cyc > 0.3 and tf < 1.2 / (1.0 + 2.0 * POST_FILTER_COST_RATIO) and f == pytest.approx(tf, abs=0.01)
    assert fr[-1][0] == pytest.approx(1.0)


def test_real_mission_reports_through_a_callback():
    from boards.twin.mission import run_mission

    seen = []
    res = run_mission("pycubed_1u", seed=2, duration_s=40.0, config={"start_mode": "DIODE_CAL"},
                      progress=lambda p: seen.append((p.k, p.fraction_done(), p.filter_on)))
    assert seen and res["summary"]["cycles"] >= 40
    assert all(0.0 <= f <= 1.0 for _k, f, _on in seen)
    ks = [k for k, _f, _on in seen]
    assert ks == sorted(ks) and ks[0] >= 1


def test_campaign_bar_moves_while_a_run_flies(tmp_path, capsys):
    import re

    from ground import cli

    # A 30-min run (a few s of wall time): the worker reports every 0.5 s, so a 2-min run could
    # finish between two reports on a fast machine (CI's did: 0.01 then 1.00).
    rc = cli.main(["montecarlo", "--runs", "1", "--seed", "7", "--out", str(tmp_path), "--no-plots",
                   "--duration-s", "1800", "--workers", "1", "--set", "start_mode=DIODE_CAL"])
    assert rc == 0
    err = capsys.readouterr().err
    fr = [float(x) for x in re.findall(r"\| (\d\.\d\d)/1 runs", err)]
    # fractions of the one run shown while it flew (before it finished), never going back
    assert any(0.05 < f < 0.95 for f in fr), err[-2000:]
    assert fr == sorted(fr) and fr[-1] == 1.0
