"""On-board environment models (firmware/lib/adcs/{igrf,frames,sun,orbit,albedo}.py).

Printed, on the strict twin (boards/twin/shim: float32 arrays, scalars read from arrays truncated
to the device's 30 bits):
* device heap from the twin's accountant (live bytes after construction; peak and leftover of one
  call).  Live arrays only, i.e. as if the GC ran at once: a lower bound on what the device needs;
* desktop time per call (CPython + shim; not a device timing);
* accuracy against outside references:
  - IGRF vs ppigrf 2.1.0 (float64, IGRF-14) at random LEO points (300-900 km) and dates 2020-2030:
    per degree against ppigrf truncated at the same degree (= float32 cost) and against the full
    degree-13 field (= truncation cost).  This is the "agreement per degree" figure;
  - ECI->ECEF vs ERFA c2t06a (IAU 2006/2000A, no polar motion, UT1 = UTC) for the three modes;
  - Sun vs ERFA epv00 2000-2035;
  - orbit error growth at 1, 6, 24 h vs float64 DOP853 references: the same J2 model (numerical
    error only) and J2+J3+J4 + drag (exponential atmosphere, Vallado Table 8-4 450-500 km band,
    rho0 = 1.585e-12 kg/m^3, H = 60.828 km, rotating atmosphere, Cd A/m = 2.2 x 0.01 m^2/kg);
  - albedo vs an independent fine surface integration of the same uniform sphere, and vs the
    truth simulator's TOMS cell model (sim.albedo) when present.
"""
import datetime
import math
import time
import warnings

import numpy as onp

TITLE = "on-board environment models (IGRF, frames, Sun, orbit, albedo)"

DEGREES = (13, 10, 8, 5)


def _time_us(fn, repeat):
    fn()
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat * 1e6


def _igrf(np, heap, F, repeat, rng):
    import ppigrf
    from adcs.igrf import IGRF

    print("\nIGRF-14 (field_eci at 500 km; error in nT vs ppigrf, %s)" % "random LEO 2020-2030")
    print("  deg | build live B | call peak B | call left B | us/call | ulab calls | max|d| same deg | rms | max|d| vs deg 13")
    pts = []
    for _ in range(8):
        when = datetime.datetime(2020, 1, 1) + datetime.timedelta(seconds=float(rng.uniform(0, 10 * 365.25 * 86400)))
        when = when.replace(microsecond=0)
        t = F.t_ns_from_utc(when.year, when.month, when.day, when.hour, when.minute, when.second)
        r = 6371.2 + rng.uniform(300.0, 900.0, 10)
        th = onp.degrees(onp.arccos(rng.uniform(-1, 1, 10)))
        ph = rng.uniform(-180.0, 180.0, 10)
        pts.append((when, t, r, th, ph))
    full = {}
    for k, (when, t, r, th, ph) in enumerate(pts):
        b = ppigrf.igrf_gc(r, th, ph, when)
        full[k] = onp.array([onp.ravel(x) for x in b]).T
    for deg in DEGREES:
        with heap.measure() as mb:
            m = IGRF(deg)
        out = np.zeros(3)
        r_eci = np.array([5000.0, 3000.0, 3700.0])
        t0 = F.t_ns_from_utc(2026, 6, 1)
        m.field_eci(r_eci, t0, out)
        with heap.measure() as mc:
            m.field_eci(r_eci, t0 + 10 ** 9, out)
        us = _time_us(lambda: m.field_eci(r_eci, t0, out), repeat)
        nc = heap.count_ulab_calls(lambda: m.field_eci(r_eci, t0 + 2 * 10 ** 9, out))[0]
        e_same = []
        e_full = []
        for k, (when, t, r, th, ph) in enumerate(pts):
            ref = full[k] if deg == 13 else onp.array([onp.ravel(x) for x in ppigrf.igrf_gc(r, th, ph, when, max_degree=deg)]).T
            for i in range(len(r)):
                m.field_spherical(float(r[i]), math.radians(th[i]), math.radians(ph[i]), t, out)
                got = onp.array(out.tolist()) * 1000.0
                e_same.append(got - ref[i])
                e_full.append(got - full[k][i])
        e_same = onp.abs(onp.array(e_same))
        e_full = onp.abs(onp.array(e_full))
        print("  %3d | %12d | %11d | %11d | %7.0f | %10d | %15.4f | %.4f | %.1f"
              % (deg, mb.live_bytes, mc.peak_bytes, mc.live_bytes, us, nc, e_same.max(),
                 math.sqrt((e_same ** 2).mean()), e_full.max()))


def _frames(np, heap, F, repeat, rng):
    import erfa

    print("\nECI(GCRF)->ECEF rotation vs ERFA c2t06a (arcsec; UT1 = UTC, no polar motion)")
    m = np.zeros((3, 3))
    t0 = F.t_ns_from_utc(2000, 1, 1)
    t1 = F.t_ns_from_utc(2035, 12, 31)
    worst = {F.MODE_FULL: [], F.MODE_ERA: [], F.MODE_GMST: []}
    w2025 = {F.MODE_FULL: 0.0, F.MODE_ERA: 0.0, F.MODE_GMST: 0.0}
    for x in rng.uniform(0, t1 - t0, 60):
        t = t0 + int(x)
        u = (2451545.0, t / F.NS_PER_DAY)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tt = erfa.taitt(*erfa.utctai(*u))
        ref = erfa.c2t06a(tt[0], tt[1], u[0], u[1], 0.0, 0.0)
        for mode in worst:
            F.eci_to_ecef_matrix(t, m, mode)
            rr = onp.array(m.tolist()) @ ref.T
            w = onp.array([rr[2, 1] - rr[1, 2], rr[0, 2] - rr[2, 0], rr[1, 0] - rr[0, 1]]) / 2
            a = math.degrees(math.asin(min(1.0, onp.linalg.norm(w)))) * 3600
            worst[mode].append(a)
    for y in (2025,):
        t = F.t_ns_from_utc(y, 7, 1)
        u = (2451545.0, t / F.NS_PER_DAY)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tt = erfa.taitt(*erfa.utctai(*u))
        ref = erfa.c2t06a(tt[0], tt[1], u[0], u[1], 0.0, 0.0)
        for mode in w2025:
            F.eci_to_ecef_matrix(t, m, mode)
            rr = onp.array(m.tolist()) @ ref.T
            w = onp.array([rr[2, 1] - rr[1, 2], rr[0, 2] - rr[2, 0], rr[1, 0] - rr[0, 1]]) / 2
            w2025[mode] = math.degrees(math.asin(min(1.0, onp.linalg.norm(w)))) * 3600
    names = {F.MODE_FULL: "ERA + CIP X,Y (default)", F.MODE_ERA: "ERA z-rotation only", F.MODE_GMST: "GMST z-rotation only"}
    for mode in worst:
        print("  %-24s  2000-2035 mean %8.2f\"  max %8.2f\"   2025-07-01 %8.2f\""
              % (names[mode], onp.mean(worst[mode]), onp.max(worst[mode]), w2025[mode]))
    fr = F.Frames()
    v = np.array([6000.0, 1000.0, 3000.0])
    o = np.zeros(3)
    with heap.measure() as mc:
        F.eci_to_ecef_matrix(F.t_ns_from_utc(2026, 1, 1), m)
    print("  matrix: %.0f us/call, heap peak %d B; eci_to_ecef (cached matrix) %.0f us"
          % (_time_us(lambda: F.eci_to_ecef_matrix(F.t_ns_from_utc(2026, 1, 1), m), repeat),
             mc.peak_bytes, _time_us(lambda: fr.eci_to_ecef(v, 0, o), repeat)))


def _sun(np, heap, F, repeat, rng):
    import erfa

    from adcs import sun

    out = np.zeros(3)
    t0 = F.t_ns_from_utc(2000, 1, 1)
    t1 = F.t_ns_from_utc(2035, 12, 31)
    errs = []
    for x in rng.uniform(0, t1 - t0, 500):
        t = t0 + int(x)
        sun.sun_eci(t, out)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tt = erfa.taitt(*erfa.utctai(2451545.0, t / F.NS_PER_DAY))
        ref = -erfa.epv00(*tt)[0][0]
        a = onp.array(out.tolist())
        errs.append(math.degrees(math.atan2(onp.linalg.norm(onp.cross(a, ref)), a @ ref)) * 3600)
    with heap.measure() as mc:
        sun.sun_eci(t0, out)
    r = np.array([7000.0, 0.0, 0.0])
    print("\nSun (M&G + perihelion drift) vs ERFA epv00 2000-2035: mean %.1f\", max %.1f\" (500 dates)"
          % (onp.mean(errs), onp.max(errs)))
    print("  sun_eci %.0f us/call, sun_from_sat %.0f us, in_sunlight %.0f us; heap peak %d B"
          % (_time_us(lambda: sun.sun_eci(t0, out), repeat), _time_us(lambda: sun.sun_from_sat(r, t0, out), repeat),
             _time_us(lambda: sun.in_sunlight(r, out), repeat), mc.peak_bytes))


def _orbit(np, heap, F, repeat, rng):
    from scipy.integrate import solve_ivp

    from adcs.orbit import J2, MU_KM3_S2 as MU, R_EARTH_KM as RE, Orbit

    J3 = -2.53265649e-6
    J4 = -1.61962159e-6

    def rhs(t, y, full):
        r = y[:3]
        v = y[3:]
        x, yy, z = r
        rn = onp.linalg.norm(r)
        k = 1.5 * J2 * (RE / rn) ** 2
        q = 5.0 * (z / rn) ** 2
        a = -MU / rn ** 3 * r * onp.array([1 + k * (1 - q), 1 + k * (1 - q), 1 + k * (3 - q)])
        if full:
            f = -5 * J3 * MU * RE ** 3 / (2 * rn ** 7)
            a = a + f * onp.array([x * (3 * z - 7 * z ** 3 / rn ** 2), yy * (3 * z - 7 * z ** 3 / rn ** 2),
                                   6 * z ** 2 - 7 * z ** 4 / rn ** 2 - 0.6 * rn ** 2])
            f = 15 * J4 * MU * RE ** 4 / (8 * rn ** 7)
            g = 1 - 14 * z ** 2 / rn ** 2 + 21 * z ** 4 / rn ** 4
            a = a + f * onp.array([x * g, yy * g, z * (5 - 70 * z ** 2 / (3 * rn ** 2) + 21 * z ** 4 / rn ** 4)])
            vr = v - onp.cross([0.0, 0.0, 7.292115e-5], r)
            rho = 1.585e-12 * math.exp(-(rn - RE - 450.0) / 60.828)
            a = a - 0.5 * 2.2 * 0.01 * rho * onp.linalg.norm(vr) * vr * 1e3
        return onp.concatenate([v, a])

    print("\nOrbit: RK4-J2, dt 10 s, float32 + compensated state; position error (km) vs float64 DOP853")
    print("  orbit              | reference           |    1 h |    6 h |   24 h")
    for name, alt, inc in (("500 km, 51.6 deg", 500.0, 51.6), ("400 km, 97 deg SSO", 400.0, 97.0)):
        rr = RE + alt
        vv = math.sqrt(MU / rr)
        r0 = onp.array(onp.array([rr, 0.0, 0.0], onp.float32), float)
        v0 = onp.array(onp.array([0.0, vv * math.cos(math.radians(inc)), vv * math.sin(math.radians(inc))], onp.float32), float)
        o = Orbit(dt_s=10)
        o.set_state(np.array(r0.tolist()), np.array(v0.tolist()), 0)
        out = np.zeros(3)
        got = []
        for h in (1, 6, 24):
            o.position(h * 3600 * 10 ** 9, out)
            got.append(onp.array(out.tolist()))
        for full, lab in ((False, "same J2 (numerical)"), (True, "J2-J4 + drag (model)")):
            sol = solve_ivp(rhs, (0, 86400), onp.concatenate([r0, v0]), method="DOP853", rtol=1e-12, atol=1e-10,
                            t_eval=[3600, 6 * 3600, 86400], args=(full,))
            e = [onp.linalg.norm(got[i] - sol.y[:3, i]) for i in range(3)]
            print("  %-18s | %-19s | %6.3f | %6.3f | %6.2f" % (name, lab, e[0], e[1], e[2]))
    with heap.measure() as mb:
        o = Orbit(dt_s=10)
    o.set_state(np.array(r0.tolist()), np.array(v0.tolist()), 0)
    with heap.measure() as mc:
        o.step(10.0)
    print("  state+work live %d B; one step: peak %d B, left %d B; %.0f us/step (desktop); %d ulab calls/step"
          % (mb.live_bytes, mc.peak_bytes, mc.live_bytes, _time_us(lambda: o.step(10.0), repeat),
             heap.count_ulab_calls(lambda: o.step(10.0))[0]))


def _albedo(np, heap, F, repeat, rng):
    from adcs import albedo as A

    az = onp.array([0, math.pi, math.pi / 2, -math.pi / 2, 0, math.pi])
    el = onp.array([-1, 1, 0, 0, 1, -1]) * math.pi / 4
    nb = onp.stack([onp.cos(el) * onp.cos(az), onp.cos(el) * onp.sin(az), onp.sin(el)], 1)
    try:
        from sim.albedo import AlbedoModel

        sim = AlbedoModel.load(quiet=True)
        if sim.is_fallback:
            sim = None
    except Exception:  # noqa: BLE001 - the simulator is optional here
        sim = None
    R = A.R_EARTH_ALBEDO_KM
    lat = (onp.arange(180) + 0.5) / 180 * math.pi - math.pi / 2
    lon = (onp.arange(360) + 0.5) / 360 * 2 * math.pi
    L, O = onp.meshgrid(lat, lon, indexing="ij")
    P = onp.stack([onp.cos(L) * onp.cos(O), onp.cos(L) * onp.sin(O), onp.sin(L)], -1).reshape(-1, 3)
    dA = (R * R * onp.cos(L) * (math.pi / 180) * (2 * math.pi / 360)).ravel()

    xp = onp.sin(onp.radians(-85.0 + 10.0 * onp.arange(18)))
    rho_z = onp.interp(P[:, 2], xp, onp.array(A.TOMS_ZONAL_REFLECTIVITY))

    def fine(nrm, sat, s, zonal=False):
        d = R * P - sat
        dist = onp.linalg.norm(d, axis=1)
        g = d / dist[:, None]
        co = -(P * g).sum(1)
        ci = P @ s
        ok = (co > 0) & (ci > 0)
        rho = rho_z[ok] if zonal else A.TOMS_MEAN_REFLECTIVITY
        w = rho / math.pi * ci[ok] * co[ok] * dA[ok] / dist[ok] ** 2
        return onp.array([onp.sum(w * onp.clip(g[ok] @ n, 0, None)) for n in nrm])

    from scipy.spatial.transform import Rotation

    cfgs = (("uniform 4x8", A.Albedo()), ("zonal 4x8", A.Albedo(zonal=True)),
            ("uniform 6x12", A.Albedo(n_rings=6, n_az=12)), ("zonal 6x12", A.Albedo(zonal=True, n_rings=6, n_az=12)))
    e_fine = {k: [] for k, _ in cfgs}
    e_sim = {k: [] for k, _ in cfgs}
    vals = []
    out = np.zeros(6)
    for k in range(60):
        r = R + rng.uniform(350, 650)
        u = rng.normal(size=3)
        u /= onp.linalg.norm(u)
        s = rng.normal(size=3)
        s /= onp.linalg.norm(s)
        if s @ u < -0.3:
            s = -s
        nrm = Rotation.random(random_state=k).apply(nb)
        ref_f = fine(nrm, u * r, s)
        ref_fz = fine(nrm, u * r, s, zonal=True)
        ref_s = sim.diode_irradiance(u * r * 1e3, s * 1.496e11, nrm) if sim is not None else None
        if ref_s is not None:
            vals.append(ref_s)
        for name, alb in cfgs:
            alb.diode_albedo(np.array(nrm.tolist()), np.array((-u).tolist()), np.array(s.tolist()), float(r), out,
                             np.array([0.0, 0.0, 1.0]))
            got = onp.array(out.tolist())
            e_fine[name].append(got - (ref_fz if alb.zonal else ref_f))
            if ref_s is not None:
                e_sim[name].append(got - ref_s)
    print("\nAlbedo per diode (AM0 units; 60 random day-side geometries x 6 diodes, 350-650 km)")
    if vals:
        v = onp.array(vals)
        print("  simulator TOMS values: mean %.4f, max %.4f" % (v.mean(), v.max()))
    else:
        print("  sim.albedo with the TOMS grid not available: simulator comparison skipped")
    print("  model        | vs fine same model: mean|d| max|d| | vs sim TOMS: mean|d|  rms    max|d| | us/call | peak B | ulab calls")
    N = np.array(nb.tolist())
    nad = np.array([0.0, 0.0, -1.0])
    sv = np.array([0.6, 0.0, 0.8])
    pole = np.array([0.0, 0.0, 1.0])
    for name, alb in cfgs:
        ef = onp.abs(onp.array(e_fine[name]))
        alb.diode_albedo(N, nad, sv, 6871.0, out, pole)
        with heap.measure() as mc:
            alb.diode_albedo(N, nad, sv, 6871.0, out, pole)
        us = _time_us(lambda: alb.diode_albedo(N, nad, sv, 6871.0, out, pole), repeat)
        if e_sim[name]:
            es = onp.array(e_sim[name])
            ss = "%8.4f %7.4f %7.4f" % (onp.abs(es).mean(), math.sqrt((es ** 2).mean()), onp.abs(es).max())
        else:
            ss = "     n/a"
        nc = heap.count_ulab_calls(lambda: alb.diode_albedo(N, nad, sv, 6871.0, out, pole))[0]
        print("  %-12s | %24.5f %8.5f | %28s | %7.0f | %6d | %d" % (name, ef.mean(), ef.max(), ss, us, mc.peak_bytes, nc))


def run(args):
    from boards.twin import shimpath

    shimpath.activate()
    from ulab import numpy as np

    from adcs import frames as F
    from boards.twin import heap

    repeat = max(5, int(getattr(args, "repeat", 20) or 20))
    rng = onp.random.default_rng(2025)
    _igrf(np, heap, F, repeat, rng)
    _frames(np, heap, F, repeat, rng)
    _sun(np, heap, F, repeat, rng)
    _orbit(np, heap, F, repeat, rng)
    _albedo(np, heap, F, repeat, rng)
