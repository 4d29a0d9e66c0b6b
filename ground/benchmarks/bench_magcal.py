"""Batch magnetometer calibration (firmware/lib/adcs/magcal.py): device-heap peak per calibration
pass (twin accountant, samples excluded), desktop time, and accuracy on a seeded synthetic case.

The synthetic case (also used by tests/firmware/test_magcal.py) is built here in float64 numpy,
independently of the flight code: a circular 51.6 deg LEO orbit, IGRF-14 from ppigrf (geocentric) at
one-minute samples over two orbits, a random tumbling attitude, and the thesis measurement model
B~ = T B_B + beta + noise (Eq. 3.11) with parameters drawn as in thesis Table 5.2
(a, b, c ~ N(1, 0.2); rho, lam, phi ~ N(0, 4 deg); beta ~ N(0, 1 uT))."""
import datetime
import math
import time

import numpy as np

TITLE = "batch magnetometer calibration"

R_EARTH_KM = 6378.137
MU_KM3_S2 = 398600.4418
OMEGA_EARTH_RAD_S = 7.2921159e-5


def truth_T(p):
    """Eq. 3.11 in float64 (test-side truth, independent of the flight code)."""
    a, b, c, rho, lam, phi = p[:6]
    return np.array([
        [a, 0.0, 0.0],
        [b * np.sin(rho), b * np.cos(rho), 0.0],
        [c * np.sin(lam), c * np.sin(phi) * np.cos(lam), c * np.cos(phi) * np.cos(lam)],
    ])


def draw_params(rng, sigma_s=0.2, sigma_zeta_deg=4.0, sigma_bias_uT=1.0):
    """Thesis Table 5.2 draw: [a, b, c, rho, lam, phi (rad), x0, y0, z0 (uT)]."""
    s = 1.0 + sigma_s * rng.standard_normal(3)
    s = np.clip(s, 0.3, None)  # a physical scale factor is positive
    z = np.radians(sigma_zeta_deg) * rng.standard_normal(3)
    b = sigma_bias_uT * rng.standard_normal(3)
    return np.concatenate([s, z, b])


def _rot3(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.array([[c, -s, z], [s, c, z], [z, z, o]]).transpose(2, 0, 1) if np.ndim(a) else \
        np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def igrf_inertial_uT(r_N_km, t_s, theta0, date):
    """IGRF-14 (ppigrf, geocentric) at inertial positions; ECEF = R3(-theta(t)) ECI with a simple
    uniform Earth rotation (adequate for a synthetic case).  Returns B_N in uT, shape (n, 3)."""
    import ppigrf

    th = theta0 + OMEGA_EARTH_RAD_S * t_s
    RT = _rot3(th)                                   # ECEF -> ECI
    r_E = np.einsum("nji,nj->ni", RT, r_N_km)        # ECI -> ECEF (transpose)
    r = np.linalg.norm(r_E, axis=1)
    colat = np.arccos(r_E[:, 2] / r)
    lon = np.arctan2(r_E[:, 1], r_E[:, 0])
    Br, Bt, Bp = ppigrf.igrf_gc(r, np.degrees(colat), np.degrees(lon), date)
    Br, Bt, Bp = (np.asarray(x).reshape(-1) for x in (Br, Bt, Bp))
    st, ct, sp, cp = np.sin(colat), np.cos(colat), np.sin(lon), np.cos(lon)
    rhat = np.stack([st * cp, st * sp, ct], 1)
    that = np.stack([ct * cp, ct * sp, -st], 1)
    phat = np.stack([-sp, cp, np.zeros_like(sp)], 1)
    B_E = Br[:, None] * rhat + Bt[:, None] * that + Bp[:, None] * phat
    return np.einsum("nij,nj->ni", RT, B_E) * 1e-3


def synth_orbit_case(seed, n=186, dt_s=60.0, alt_km=420.0, inc_deg=51.6, noise_uT=0.3,
                     pos_err_km=0.0, params=None, rate_deg_s=3.0, date=None):
    """One calibration data set.  Returns dict with meas (n,3) uT, pred_N (n,3) uT (on-board
    prediction, inertial, at a position with pos_err_km per-axis error), B_B (n,3) true body field,
    B_N (n,3) true inertial field, params (9, truth), T, bias."""
    rng = np.random.default_rng(seed)
    if date is None:
        date = datetime.datetime(2025, 6, 1)
    if params is None:
        params = draw_params(rng)
    a = R_EARTH_KM + alt_km
    nmot = math.sqrt(MU_KM3_S2 / a ** 3)
    t = np.arange(n) * dt_s
    raan, u0, theta0 = rng.uniform(0, 2 * np.pi, 3)
    inc = np.radians(inc_deg)
    u = u0 + nmot * t
    r_orb = a * np.stack([np.cos(u), np.sin(u), np.zeros_like(u)], 1)
    ci, si = np.cos(inc), np.sin(inc)
    R1 = np.array([[1, 0, 0], [0, ci, -si], [0, si, ci]])
    r_N = r_orb @ (_rot3(raan) @ R1).T
    B_N = igrf_inertial_uT(r_N, t, theta0, date)
    if pos_err_km > 0.0:
        r_hat = r_N + pos_err_km * rng.standard_normal(r_N.shape)
        pred_N = igrf_inertial_uT(r_hat, t, theta0, date)
    else:
        pred_N = B_N.copy()
    # random tumble: R_BN(t) = R0 exp([w] t), body -> inertial
    from scipy.spatial.transform import Rotation

    R0 = Rotation.random(random_state=rng.integers(2 ** 31))
    w = rng.standard_normal(3)
    w *= np.radians(rate_deg_s) / np.linalg.norm(w)
    R = R0 * Rotation.from_rotvec(np.outer(t, w))
    B_B = R.inv().apply(B_N)
    T = truth_T(params)
    bias = params[6:9]
    meas = B_B @ T.T + bias + noise_uT * rng.standard_normal(B_B.shape)
    return dict(meas=meas, pred_N=pred_N, B_B=B_B, B_N=B_N, params=params, T=T, bias=bias,
                t_s=t, r_N=r_N)


def angle_deg(u, v):
    c = np.sum(u * v, 1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def field_errors(case, T_hat, bias_hat):
    """Thesis metric: angle between T^-1 (B~ - beta) and the true B_B, per sample (deg); and the
    noise-free version (calibration error alone)."""
    Ti = np.linalg.inv(np.asarray(T_hat, dtype=float))
    corr = (case["meas"] - np.asarray(bias_hat, dtype=float)) @ Ti.T
    clean = case["B_B"] @ case["T"].T + case["bias"]
    corr_clean = (clean - np.asarray(bias_hat, dtype=float)) @ Ti.T
    return angle_deg(corr, case["B_B"]), angle_deg(corr_clean, case["B_B"])


def run_flight(case, **kw):
    from ulab import numpy as unp
    from adcs.magcal import MagCal

    cal = MagCal(n_max=max(200, len(case["meas"])), **kw)
    bm = unp.zeros(3)
    bp = unp.zeros(3)
    for m, p in zip(case["meas"], case["pred_N"]):
        bm[0], bm[1], bm[2] = float(m[0]), float(m[1]), float(m[2])
        bp[0], bp[1], bp[2] = float(p[0]), float(p[1]), float(p[2])
        cal.add_sample(bm, bp)
    return cal


def _paths():
    from boards.twin import shimpath

    shimpath.activate()


US_PER_ULAB_CALL = 40.0   # ~40 us per small ulab call incl. interpreter, SAMD51 (ulab-on-circuitpython.md 6.4)


def run(args):
    _paths()
    from boards.twin import heap

    repeat = max(1, int(getattr(args, "repeat", 5) or 5))
    case = synth_orbit_case(7, noise_uT=0.3)
    cal = run_flight(case)
    with heap.measure() as m:
        res = cal.solve()
    print("   heap peak per calibration pass (n=%d, samples excluded): %d B (%.1f KiB); goal <= 16 KiB"
          % (cal.n, m.peak_bytes, m.peak_bytes / 1024.0))
    t0 = time.perf_counter()
    for _ in range(repeat):
        res = cal.solve()
    dt = (time.perf_counter() - t0) / repeat
    print("   desktop time per solve: %.1f ms (%d Gauss-Newton iterations)" % (dt * 1e3, res.iterations))
    calls, res = heap.count_ulab_calls(cal.solve)
    print("   ulab calls per solve: %d -> roughly %.1f s on the SAMD51 at ~%d us per call (estimate, not a timing)"
          % (calls, calls * US_PER_ULAB_CALL * 1e-6, US_PER_ULAB_CALL))
    for label, kw in (("thesis-stated (0.3 uT noise, exact position)", dict(noise_uT=0.3)),
                      ("thesis-stated + 20 km position error", dict(noise_uT=0.3, pos_err_km=20.0)),
                      ("thesis-effective (no mag noise, 20 km position error)",
                       dict(noise_uT=0.0, pos_err_km=20.0)),
                      ("thesis-effective, 30-s sampling (n=372)",
                       dict(noise_uT=0.0, pos_err_km=20.0, n=372, dt_s=30.0))):
        before, after, clean = [], [], []
        for seed in range(10):
            case = synth_orbit_case(100 + seed, **kw)
            cal = run_flight(case)
            res = cal.solve()
            assert res.converged, res
            e0, _ = field_errors(case, np.eye(3), np.zeros(3))
            e1, e1c = field_errors(case, np.array(res.T.tolist()), np.array(res.bias.tolist()))
            before.append(e0.mean())
            after.append(e1.mean() if res.converged else np.nan)
            clean.append(e1c.mean() if res.converged else np.nan)
        print("   %s, 10 seeded runs: field-vector error %.2f deg (%.2f) -> %.3f deg (%.3f); "
              "calibration-only %.3f deg [thesis Table 5.4: 8.04 (3.24) -> 0.26 (0.09)]"
              % (label, np.mean(before), np.std(before), np.nanmean(after), np.nanstd(after),
                 np.nanmean(clean)))
    case = synth_orbit_case(7, noise_uT=0.3)
    for fg, label in (("ellipsoid", "ellipsoid (magnitudes, no attitude)"),
                      ("identity", "identity (thesis code's start)"),
                      ("body", "Eq. 5.4 with inertial predictions (thesis defect #12)")):
        res = run_flight(case, first_guess=fg).solve()
        print("   first guess %-52s used=%-9s initial rms %.3f uT -> %.3f uT in %d iterations"
              % (label, res.first_guess, res.initial_rms_uT, res.residual_rms_uT, res.iterations))
