"""`adcs helmholtz`: Helmholtz-coil design for the HITL testbed (thesis section 4.2.1):
Eqs. 4.1-4.2 checked by Biot-Savart, the Table 4.1 figures, current for a target field, the
1 % uniform region of circular and square pairs, three-axis cages for a 1U and a 3U box, coil
heating for an AWG wire, and a PNG of the field uniformity.  Library: ground/helmholtz.py."""
import json
import math
import os

NAME = "helmholtz"
HELP = ("Helmholtz-coil design: Eq. 4.2 vs Biot-Savart, the thesis Table 4.1 check, current for a "
        "target field, 1-percent uniform region (circle, square), 3-axis cage for 1U/3U, I^2R heating, PNG")


def add_arguments(parser):
    parser.add_argument("--shape", choices=("circle", "square"), default="circle",
                        help="coil shape of the single-pair design (default circle)")
    parser.add_argument("--size", type=float, default=0.20,
                        help="radius (circle) or side (square) in m (default 0.20, the thesis's R)")
    parser.add_argument("--turns", type=int, default=300, help="turns per coil (default 300, the thesis's n)")
    parser.add_argument("--spacing", type=float, default=None,
                        help="coil spacing in m (default: Helmholtz, R or 0.5445 x side)")
    parser.add_argument("--current", type=float, default=1e-3, help="coil current in A (default 1e-3, Table 4.1)")
    parser.add_argument("--target-uT", type=float, default=125.0,
                        help="field the coils must make, uT (default 125, Table 4.1: twice the Earth's)")
    parser.add_argument("--awg", type=int, default=24, help="copper wire gauge (default AWG 24)")
    parser.add_argument("--tol", type=float, default=0.01, help="uniformity tolerance (default 0.01 = 1 %%)")
    parser.add_argument("--box", action="append", default=None, metavar="1U|3U|X,Y,Z",
                        help="box (m) the cage's uniform field must cover; repeatable (default 1U and 3U)")
    parser.add_argument("--plot", default="out/helmholtz/uniformity.png", help="PNG of the field uniformity")
    parser.add_argument("--json", default=None, metavar="PATH", help="write the figures as JSON")


def _box(text):
    from ground import helmholtz as H

    t = text.strip()
    if t.upper() in H.BOXES:
        return t.upper(), H.BOXES[t.upper()]
    parts = t.split(",")
    try:
        v = tuple(float(x) for x in parts)
    except ValueError:
        v = ()
    if len(v) != 3 or not all(0 < x < 5 and math.isfinite(x) for x in v):
        raise ValueError("--box %r: expected 1U, 3U or three sizes in m, e.g. 0.1,0.1,0.34" % text)
    return t, v


def run(args):
    from ground import helmholtz as H

    def fail(msg):
        print("adcs helmholtz: %s" % msg)
        return 2

    checks = [(args.size > 0 and args.size < 10, "--size %g m must be in (0, 10)" % args.size),
              (args.turns >= 1, "--turns %d must be >= 1" % args.turns),
              (args.current > 0 and args.current < 1000, "--current %g A must be in (0, 1000)" % args.current),
              (args.target_uT > 0 and args.target_uT < 1e6, "--target-uT %g must be positive" % args.target_uT),
              (0 <= args.awg <= 40, "--awg %d must be in 0..40" % args.awg),
              (0 < args.tol < 0.5, "--tol %g must be in (0, 0.5)" % args.tol),
              (args.spacing is None or 0 < args.spacing < 10, "--spacing %s m must be in (0, 10)" % args.spacing)]
    for ok, msg in checks:
        if not ok:
            return fail(msg)
    try:
        boxes = [_box(b) for b in (args.box or ["1U", "3U"])]
    except ValueError as e:
        return fail(str(e))
    target = args.target_uT * 1e-6
    out = {}

    # --- the thesis's coil, Table 4.1 -----------------------------------------------------------
    t = H.thesis_table_4_1()
    print("Thesis coil (R = 20 cm, n = 300 per coil), Table 4.1 asks 125 uT from 1 mA at 16 cm spacing:")
    print("  Eq. 4.2 at 1 mA: %.3f uT (Biot-Savart %.3f uT), so 125 uT needs %.1f mA, not 1 mA"
          % (t["B_1mA_eq42_T"] * 1e6, t["B_1mA_biot_savart_T"] * 1e6, t["I_for_target_A"] * 1e3))
    uR, u16 = t["uniform_R"], t["uniform_16cm"]
    print("  spacing R = 20 cm: centre %.3f uT/mA; 1 %% region %.2f L, %.1f cm along the axis, %.1f cm across, cube %.1f cm"
          % (t["B_1mA_biot_savart_T"] * 1e6, uR["volume_m3"] * 1e3, uR["axial_m"] * 100, uR["radial_m"] * 100,
             uR["cube_m"] * 100))
    print("  spacing 16 cm (the table's): centre %.3f uT/mA; 1 %% region %.2f L, %.1f cm along the axis, %.1f cm across, cube %.1f cm"
          % (t["B_1mA_16cm_T"] * 1e6, u16["volume_m3"] * 1e3, u16["axial_m"] * 100, u16["radial_m"] * 100,
             u16["cube_m"] * 100))
    out["thesis"] = {"B_1mA_eq42_uT": t["B_1mA_eq42_T"] * 1e6, "B_1mA_biot_savart_uT": t["B_1mA_biot_savart_T"] * 1e6,
                     "I_for_125uT_mA": t["I_for_target_A"] * 1e3, "B_1mA_16cm_uT": t["B_1mA_16cm_T"] * 1e6,
                     "uniform_R": {k: float(uR[k]) for k in ("volume_m3", "axial_m", "radial_m", "cube_m")},
                     "uniform_16cm": {k: float(u16[k]) for k in ("volume_m3", "axial_m", "radial_m", "cube_m")}}

    # --- the requested pair, circle and square of the same width --------------------------------
    print("Design: %s %s = %.3f m, %d turns per coil, AWG %d, target %.1f uT, tolerance %g %%"
          % (args.shape, "radius" if args.shape == "circle" else "side", args.size, args.turns, args.awg,
             args.target_uT, 100 * args.tol))
    pairs = []
    design = {}
    for shape in ("circle", "square"):
        size = args.size if shape == args.shape else (2 * args.size if shape == "square" else args.size / 2)
        sp = args.spacing if (args.spacing is not None and shape == args.shape) else None
        p = H.Pair(shape, size, args.turns, spacing=sp)
        b1 = p.center_field(1.0)
        I = target / b1
        u = H.uniform_region(p, args.tol)
        ht = H.heating(p, I, args.awg)
        h1 = H.heating(p, args.current, args.awg)
        label = "%s %s %.1f cm, spacing %.1f cm" % (shape, "R" if shape == "circle" else "side", size * 100, p.spacing * 100)
        pairs.append((label, p))
        print("  %s: %.3f uT/mA at the centre; %.1f mA for %.1f uT; at --current %.3g A: %.3f uT" % (
            label, b1 * 1e-3 * 1e6, I * 1e3, args.target_uT, args.current, b1 * args.current * 1e6))
        print("    %g %% region: %.2f L, %.1f cm along the axis, %.1f cm across, largest centred cube %.1f cm"
              % (100 * args.tol, u["volume_m3"] * 1e3, u["axial_m"] * 100, u["radial_m"] * 100, u["cube_m"] * 100))
        print("    per coil: %.1f m of AWG %d, %.2f ohm; at %.1f mA %.3f W (%.2f V); at --current %.3g A %.3g W"
              % (ht["length_m"], args.awg, ht["resistance_ohm"], I * 1e3, ht["power_W"], ht["voltage_V"],
                 args.current, h1["power_W"]))
        design[shape] = {"size_m": size, "spacing_m": p.spacing, "uT_per_mA": b1 * 1e3, "I_for_target_A": I,
                         "uniform": {k: float(u[k]) for k in ("volume_m3", "axial_m", "radial_m", "cube_m")},
                         "heating_at_target": ht}
    out["design"] = design

    # --- three-axis cages -----------------------------------------------------------------------
    out["cages"] = {}
    for name, box in boxes:
        print("Three-axis cage for a %s box (%s cm), field within %g %% over the whole box:"
              % (name, " x ".join("%.0f" % (b * 100) for b in box), 100 * args.tol))
        out["cages"][name] = {}
        for shape in ("circle", "square"):
            sizes = H.cage(shape, box, args.tol)
            rows = {}
            for ax in sizes:
                p = H.Pair(shape, sizes[ax], args.turns, axis=ax)
                I = target / p.center_field(1.0)
                ht = H.heating(p, I, args.awg)
                rows[ax] = {"size_m": sizes[ax], "spacing_m": p.spacing, "I_for_target_A": I,
                            "box_max_dev": H.box_deviation(p, box), "heating_at_target": ht}
                print("  %-6s %s-axis: %s %.1f cm, spacing %.1f cm; %.1f mA for %.0f uT; %.1f m wire, %.1f ohm, %.2f W per coil; "
                      "box deviation %.2f %%" % (shape, ax, "R" if shape == "circle" else "side", sizes[ax] * 100,
                                                 p.spacing * 100, I * 1e3, args.target_uT, ht["length_m"],
                                                 ht["resistance_ohm"], ht["power_W"], 100 * rows[ax]["box_max_dev"]))
            out["cages"][name][shape] = rows

    # --- plot and JSON --------------------------------------------------------------------------
    if args.plot:
        try:
            os.makedirs(os.path.dirname(os.path.abspath(args.plot)), exist_ok=True)
            plot_pairs = [("thesis R 20 cm, spacing 20 cm", t["pair_R"]), ("thesis R 20 cm, spacing 16 cm", t["pair_16cm"])]
            seen = {("circle", 0.2, 0.2), ("circle", 0.2, 0.16)}
            for label, p in pairs:
                key = (p.shape, round(p.size, 9), round(p.spacing, 9))
                if key not in seen:
                    seen.add(key)
                    plot_pairs.append((label, p))
            H.plot_uniformity(args.plot, plot_pairs, box=H.BOXES["1U"], tol=args.tol)
        except OSError as e:
            return fail("cannot write %s (%s)" % (args.plot, e.strerror or e))
        print("uniformity plot -> %s" % args.plot)
    if args.json:
        try:
            os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
            with open(args.json, "w") as f:
                json.dump(out, f, indent=1, default=float)
        except OSError as e:
            return fail("cannot write %s (%s)" % (args.json, e.strerror or e))
        print("figures -> %s" % args.json)
    return 0
