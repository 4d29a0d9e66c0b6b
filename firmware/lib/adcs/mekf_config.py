# Square-root MEKF (adcs/mekf.py): configuration data.  The state sets (MODES, n_states), the
# configuration keys with their defaults (DEFAULTS; units in the names, ``_rts`` = per
# sqrt(second)), the noise profiles (PROFILES, profile()) and the rejection counters (REASONS).
# Plain data, no ulab; adcs.mekf re-exports every name.  Split from mekf.py so that no file's
# compile peak is large on the device.
import math

MODES = ("mekf", "diode-cal", "simultaneous")

_DEG = math.pi / 180.0
_RTS02 = math.sqrt(0.2)      # the thesis W (Eq. 5.29) is per step at dt = 0.2 s

# Configuration keys and defaults (units in the names; ``_rts`` = per sqrt(second)).
DEFAULTS = {
    "mode": "mekf",
    "n_diodes": 6,
    # initial 1-sigma (thesis section 5, reference code P0, Tables 5.1-5.2); these
    # are also the normalisation scales D of the internal error state
    "sigma0_att_rad": 8.0 * _DEG,
    "sigma0_bias_rad_s": 5.5 * _DEG,
    "sigma0_C": 0.2,
    "sigma0_alpha_rad": 4.0 * _DEG,
    "sigma0_eps_rad": 4.0 * _DEG,
    "sigma0_s": 0.2,
    "sigma0_zeta_rad": 4.0 * _DEG,
    "sigma0_bmag_uT": 1.0,
    # process-noise densities: thesis Eq. 5.29 (per step at 0.2 s) / sqrt(0.2 s);
    # magnetometer terms from the section 5.2 branch (1e-5, 0.01 deg, 1e-5 uT per step)
    "q_att_rad_rts": 5e-4 / _RTS02,
    "q_bias_rad_s_rts": 5e-5 / _RTS02,
    "q_C_rts": 1e-5 / _RTS02,
    "q_alpha_rad_rts": 0.01 * _DEG / _RTS02,
    "q_eps_rad_rts": 0.01 * _DEG / _RTS02,
    "q_s_rts": 1e-5 / _RTS02,
    "q_zeta_rad_rts": 0.01 * _DEG / _RTS02,
    "q_bmag_uT_rts": 1e-5 / _RTS02,
    # gyro white noise per SAMPLE (rad/s, 1-sigma) when one sample is held over the
    # whole step (the flight reads one gyro sample per cycle): attitude noise
    # sqrt(W) = sigma * dt per step, added to q_att_rad_rts^2 dt (0 = off)
    "gyro_noise_rad_s": 0.0,
    # measurement noise (thesis Table 5.3: 0.3 uT, 0.01)
    "sigma_mag_uT": 0.3,
    "sigma_diode": 0.01,
    # the on-board albedo's error as a fraction of it (1 sigma), added to the diode row's
    # variance: (albedo_rel_err C_j a_j)^2 (the zonal model is ~30 % rms off the TOMS map)
    "albedo_rel_err": 0.0,
    # reference-field error per component as a fraction of |B_N| (IGRF at a noisy
    # position: ~2.3 sigma_r / r for a dipole; calibration residual), added to
    # sigma_mag_uT in quadrature: sigma^2 = sigma_mag_uT^2 + (sigma_mag_frac |B_N|)^2
    "sigma_mag_frac": 0.0,
    # on a switch that drops the diode calibration states (diode-cal -> mekf), add
    # their remaining variance to the diode rows (see set_mode)
    "consider_diode_cal": False,
    # eclipse / dark-diode handling
    "lit_min": 0.9,          # skip all diode rows when lit_fraction is below this
    "dark_margin": 0.02,     # drop a diode row when predicted n^T s_B <= this
    "sun_threshold": 0.05,   # lit threshold of the TRIAD sun vector (sunsensor)
    # TRIAD geometry: the Sun vector of uncalibrated diodes (with Earth albedo) is
    # ~5 deg wrong, and TRIAD turns that into ~5 deg / sin(angle(s, B)) about the
    # Sun line (a first TRIAD 50 deg off at 172 deg separation sank a Monte Carlo
    # run). TRIAD waits for: separation in [triad_min_sep_deg, 180 - triad_min_sep_deg]
    # and |angle(s_B, B_B) - angle(s_N, B_N)| <= triad_max_mismatch_deg (an
    # attitude-free check of the two measured vectors against their references)
    "triad_min_sep_deg": 30.0,
    "triad_max_mismatch_deg": 20.0,
    # robustness
    "gate": True,            # chi-square gate on the normalised innovation
    "gate_scale": 1.0,       # multiplies the 99.99 % chi-square quantile (the gate L)
    "gate_hard": 1.0,        # L < chi2 <= gate_hard L: use the block with its noise inflated
                             # by sqrt(chi2/L) (bounded influence); above: reject it. 1.0 =
                             # plain gate (default: on the twin, with unmodelled albedo, 9.0
                             # helped one seed and let biased diode rows in on another)
    "max_dt_s": 60.0,        # predict rejects dt outside (0, max_dt_s]
    "max_rate_rad_s": 10.0,  # predict rejects |gyro| above this
    "reinit_after": 30,      # consecutive gated updates before a TRIAD re-init (0 = never); also
                             # consecutive updates whose magnetometer block alone was gated while
                             # |B| agreed with the model (a lockout: the attitude is wrong, not
                             # the sensor; the diodes alone cannot see the rotation about the Sun)
    "lockout_norm_frac": 0.1,   # |B| agrees: | |y| - |h| | <= this x |h| + 1 uT
    # gyro outage (estimation.py): the filter propagates with the last good rate, whose error
    # (1 sigma, rad/s) grows the attitude uncertainty linearly, sigma_att = hold_sigma t; past
    # hold_reinit_rad it re-initialises by TRIAD at the next sunlit update (a spin-stabilised
    # craft keeps its Sun axis but loses its spin phase, which the diodes cannot see)
    "hold_sigma_rad_s": 0.0035,
    "hold_reinit_rad": 0.349,     # 20 deg: at 0.2 deg/s after 99.7 s (not on a whole second: the
                                  # float32 device and the float64 twin must not split on the edge)
}

# Noise profiles: config overrides for MEKF(profile(name, mode=...)). W and V are the
# filter's models; "thesis-*" follow thesis-reference-code.md section 3.4.
PROFILES = {
    # thesis Table 5.3 (specification sheets) with W of Eq. 5.29 as densities: the defaults
    "thesis-stated": {"sigma_mag_uT": 0.3, "sigma_diode": 0.01},
    # the same sensors with W and V derived from them as the flight does it (adcs.app
    # ADCS.mekf_config with the flight-config defaults): one held gyro sample of
    # 2.73e-4 rad/s per cycle, bias walk 1.45e-5, 20 km position fix (0.68 % of |B|)
    # (+) 0.3 % calibration residual, diodes 0.01 (+) 0.02 albedo/calibration residual
    "thesis-stated-derived": {"sigma_mag_uT": 0.3, "sigma_mag_frac": 0.0074, "gyro_noise_rad_s": 2.73e-4,
                              "q_att_rad_rts": 2e-5, "q_bias_rad_s_rts": 1.45e-5,
                              "sigma_diode": 0.0224, "consider_diode_cal": True},
    # what the thesis simulator produced: magnetometer noise ~0, gyro 5.46e-5 rad/s per
    # sample, bias walk 3.4e-6 rad/s/sqrt(s); the 20 km position error puts 0.68 % of |B|
    # per axis into the on-board IGRF reference; diodes 0.01 (+) 0.02 residual
    "thesis-effective": {"sigma_mag_uT": 0.01, "sigma_mag_frac": 0.0074, "gyro_noise_rad_s": 5.46e-5,
                         "q_att_rad_rts": 2e-5, "q_bias_rad_s_rts": 3.4e-6,
                         "sigma_diode": 0.0224, "consider_diode_cal": True},
    # the V the thesis code ran with: "8 deg" = 0.1396 applied to uT residuals; diodes 0.05
    "thesis-code": {"sigma_mag_uT": 0.1396, "sigma_diode": 0.05},
}


def profile(name, **overrides):
    # Config dict of the noise profile ``name`` (see PROFILES) updated with ``overrides``.
    if name not in PROFILES:
        raise ValueError("unknown MEKF noise profile %r (expected one of %s)"
                         % (name, ", ".join(sorted(PROFILES))))
    cfg = dict(PROFILES[name])
    for k in overrides:
        cfg[k] = overrides[k]
    return cfg


REASONS = ("nonfinite_input", "bad_dt", "linalg", "memory", "gate_mag", "gate_sun",
           "nonfinite_result", "absurd_step", "diode_row_dropped", "triad_geometry")
# counted in MEKF.inflated (not rejections): blocks used with inflated noise
INFLATED = ("mag", "sun")


def n_states(mode, n_diodes=6):
    # Error-state dimension of ``mode``.
    if mode == "mekf":
        return 6
    if mode == "diode-cal":
        return 6 + 3 * n_diodes
    if mode == "simultaneous":
        return 15 + 3 * n_diodes
    raise ValueError("unknown MEKF mode %r (expected one of %s)" % (mode, ", ".join(MODES)))
