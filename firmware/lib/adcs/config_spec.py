# ADCS configuration keys (adcs/config.py validates, loads and saves them: ``config.spec(key)``,
# ``config.KEYS``).  Plain data.
#
# One row per key: (name, default, lo, hi).  The key's type is the default's: bool, int, float,
# str, or a tuple of 3 floats (a list key; lo/hi bound each element).  lo/hi None = unbounded; for
# bool and str they are unused.  Units are in the names.  Each key's description is the comment
# next to it (comments cost no device heap).
#
# Every item is a constant, so the whole table is one constant tuple: frozen into the firmware it
# stays in flash and costs no heap (a dict of (default, type, lo, hi) tuples cost 3.4 KiB of RAM
# at import).  Keep it so: no names (``int``), no lists, and no negative float literals (the
# compiler does not fold ``-1.0``; write ``-1``).
KEYS = (
    # --- loop timing -------------------------------------------------------
    ("cycle_ms", 1000, 50, 60000),  # control/estimation period (thesis used 200 ms = 5 Hz)
    ("settle_ms", 100, 0, 5000),  # coils-off settle time before the magnetometer is read
    ("status_every", 60, 0, 1000000),  # print a one-line status every N cycles (0 = never)
    ("beacon_every", 10, 0, 1000000),  # pack a telemetry beacon every N cycles (0 = never)
    # the loop's fixed-point gc.collect() every N cycles (1: every cycle).  A collection costs ~0.6 M
    # Cortex-M4F instructions at a 192 KiB heap; the cycle must then allocate < (free heap) / N
    ("gc_every", 1, 1, 60),
    # telemetry mem_free: gc.mem_free() after the collection every N cycles.  It walks the whole
    # allocation table (0.43 M instructions at 192 KiB, more than a third of a collection); a board
    # with its own mem_free() (the twin's accountant) is read every cycle
    ("mem_free_every", 10, 1, 3600),
    # --- detumble (thesis tau_1) --------------------------------------------
    # tau_1: leave DETUMBLE when the bias-corrected rate |g - beta^| (beta^ estimated in DETUMBLE from the field
    # direction rate, adcs.detumble.BiasTracker) and the field-direction rate are both below this
    ("detumble_exit_deg_s", 15.0, 0.01, 360.0),
    # relative error allowed for |g - beta^| before MAG_CAL (uncalibrated magnetometer, Table 5.2 scale sigma 0.2):
    # the exit needs |g - beta^| < tau_1 / (1 + this)
    ("detumble_rate_err_frac", 0.2, 0.0, 1.0),
    ("detumble_hold_s", 30, 0, 86400),  # the rate must stay below the threshold this long
    ("detumble_max_s", 21600, 10, 10000000),  # time cap of DETUMBLE (then MAG_CAL anyway, logged)
    # DETUMBLE law: 'bdot' (filtered field-direction rate, no gyro), 'bcross' (thesis Eq. 5.1), 'projection' or
    # 'dnm' (Willis et al. 2024's projection-based and discrete non-monotonic laws; dnm predicts the field from the
    # on-board models and a coarse TRIAD attitude, adcs.detumble.FieldPredictor, and is the projection law when it
    # cannot) on the bias-corrected gyro (filtered B-dot until the DETUMBLE bias estimate exists)
    ("detumble_law", "dnm", None, None),
    # DETUMBLE's B-cross/B-dot gain k (N m s); 0 = Avanzini-Giulietti k = 2 n (1 + sin xi_m) J_min
    ("detumble_gain", 0.0, 0.0, 1.0),
    # fading-memory time constant (s) of the DETUMBLE gyro-bias estimate (adcs.detumble.BiasTracker)
    ("detumble_bias_tau_s", 300.0, 10.0, 86400.0),
    # B-cross gain k in N m s for FINE_DETUMBLE with fine_law 'bcross' and the PD pointing law's damping; 0 = Avanzini-Giulietti from
    # inertia and orbit (too weak for the DRV8830 dead band below VSET 6)
    ("bcross_gain", 4.0e-5, 0.0, 1.0),
    # principal inertias (kg m^2) for the controllers
    ("inertia_kg_m2", (2.48e-3, 2.45e-3, 2.17e-3), 1e-6, 100.0),
    ("orbit_alt_km", 420.0, 150.0, 2000.0),  # nominal altitude for the detumble gain (mean motion)
    ("dipole_max_Am2", 0.07, 0.0, 10.0),  # per-axis dipole saturation used by the controllers
    # per-axis limits x, y, z (A m^2) when the coils differ (e.g. a 3U's short z coil); 0 = dipole_max_Am2
    ("dipole_max_xyz_Am2", (0.0, 0.0, 0.0), 0.0, 10.0),
    # --- magnetometer calibration -------------------------------------------
    ("magcal_sample_s", 60, 1, 3600),  # one magnetometer sample every this many seconds (coils off)
    ("magcal_samples", 186, 12, 2000),  # samples per attempt (186 at 60 s is 2 orbits)
    ("magcal_extend_samples", 60, 0, 2000),  # extra samples collected after a failed solve
    ("magcal_max_tries", 3, 1, 20),  # attempts before giving up (raw magnetometer kept, logged)
    # largest accepted 1-sigma of the fitted scale factors and axis angles (rad); 0 = no check
    ("magcal_max_sigma", 0.05, 0.0, 1.0),
    # --- diode calibration (calibrating MEKF) -------------------------------
    ("diodecal_sigma_C", 0.01, 0.0, 10.0),  # exit when every diode scale-factor sigma is below this
    ("diodecal_sigma_ang_deg", 1.0, 0.0, 90.0),  # ... and every azimuth/elevation sigma is below this
    ("diodecal_sigma_att_deg", 3.0, 0.0, 180.0),  # ... and the attitude sigma is below this
    ("diodecal_min_s", 600, 0, 10000000),  # minimum time in DIODE_CAL
    ("diodecal_max_s", 5400, 10, 10000000),  # time cap of DIODE_CAL
    # gyro bias from the calibrated magnetometer before the first TRIAD (db^/dt = b^ x (g - beta)):
    # this many seconds of samples (0 = off), and the bias sigma the MEKF then starts with
    ("bias_init_s", 60, 0, 3600),
    ("bias_init_sigma_deg_s", 0.5, 0.001, 100.0),
    ("sun_on", 0.8, 0.0, 10.0),  # sun-flag hysteresis: lit when the diode-based |s| exceeds this
    ("sun_off", 0.7, 0.0, 10.0),  # ... and dark again when it falls below this
    ("use_eclipse_model", True, None, None),  # also require the geometric eclipse model to say lit
    # --- fine detumble (thesis tau_2) ---------------------------------------
    ("fine_exit_deg_s", 1.0, 0.001, 360.0),  # tau_2: leave FINE_DETUMBLE when |gyro - bias| is below this
    ("fine_hold_s", 60, 0, 86400),  # the rate must stay below tau_2 this long
    ("fine_max_s", 10800, 10, 10000000),  # time cap of FINE_DETUMBLE
    # FINE_DETUMBLE law: 'detumble' (DETUMBLE's law, detumble_law, on the MEKF's bias-corrected rate) or 'bcross'
    # (thesis Eq. 5.1 at bcross_gain, which parks the rate along B at a few deg/s)
    ("fine_law", "detumble", None, None),
    # --- MEKF (attitude + bias) ---------------------------------------------
    # MEKF initial attitude sigma at a TRIAD (re)start (thesis 8 deg)
    ("mekf_sigma0_att_deg", 8.0, 0.1, 180.0),
    # sensor noise figures the filter's W and V are derived from (adcs.app ADCS.mekf_config): datasheet /
    # characterisation values.  Defaults: thesis Table 5.3 (gyro 2.73e-4 rad/s, bias walk 1.45e-5, 0.3 uT,
    # 20 km, diodes 0.01).  The thesis-as-run sensors ("thesis-effective") are mekf_gyro_noise_rad_s=5.46e-5,
    # mekf_gyro_walk_rad_s_rts=3.4e-6, mekf_mag_noise_uT=0.01.  The previous filter (thesis Eq. 5.29 W,
    # independent of the sensors) is mekf_att_noise_rad_rts=1.118034e-3, mekf_gyro_noise_rad_s=0,
    # mekf_gyro_walk_rad_s_rts=1.118034e-4, mekf_pos_sigma_km=0, mekf_mag_ref_frac=0, mekf_diode_resid=0,
    # mekf_diode_cal_consider=false.
    # attitude process-noise density (rad/sqrt(s)) on top of the gyro noise: model-error floor (thesis Eq. 5.29 was
    # 5e-4 per 0.2 s step = 1.118e-3)
    ("mekf_att_noise_rad_rts", 2.0e-5, 0.0, 1.0),
    # gyro white noise per sample (rad/s, 1 sigma); one sample held per cycle gives sigma*dt of attitude noise per
    # step
    ("mekf_gyro_noise_rad_s", 2.73e-4, 0.0, 1.0),
    # gyro-bias random-walk density (rad/s/sqrt(s); thesis Table 5.3; Eq. 5.29 W was 1.118e-4)
    ("mekf_gyro_walk_rad_s_rts", 1.45e-5, 0.0, 1.0),
    # magnetometer white noise per axis (uT, 1 sigma; thesis Table 5.3)
    ("mekf_mag_noise_uT", 0.3, 1e-6, 100.0),
    # position-fix error per axis (km, 1 sigma): IGRF reference error 2.3 sigma_r / r of |B| per axis
    ("mekf_pos_sigma_km", 20.0, 0.0, 1000.0),
    # further field-reference error per axis as a fraction of |B| (magnetometer calibration residual, IGRF
    # truncation; ~0.2-0.3 % measured on the twin)
    ("mekf_mag_ref_frac", 0.003, 0.0, 0.5),
    # diode signal white noise (AM0 units, 1 sigma; thesis Table 5.3)
    ("mekf_diode_noise", 0.01, 1e-6, 10.0),
    # after DIODE_CAL, add the diode calibration's remaining variance (sC^2 + salpha^2 + seps^2) to the MEKF diode
    # noise
    ("mekf_diode_cal_consider", True, None, None),
    # unmodelled diode signal (albedo-model and calibration error, AM0 units, 1 sigma; ~0.01-0.03 on the twin) added
    # to mekf_diode_noise in quadrature
    ("mekf_diode_resid", 0.02, 0.0, 10.0),
    # on-board albedo error as a fraction of the albedo (1 sigma; ~0.3 for the zonal model against the
    # simulator's TOMS map): a diode row whose signal is mostly albedo is trusted less
    ("mekf_albedo_rel_err", 0.3, 0.0, 10.0),
    ("mekf_sigma_att_deg", 2.0, 0.0, 180.0),  # leave MEKF for POINTING when the attitude sigma is below this
    ("mekf_sigma_bias_deg_s", 0.05, 0.0, 100.0),  # ... and the gyro-bias sigma is below this
    ("mekf_min_s", 300, 0, 10000000),  # minimum time in MEKF before POINTING
    ("pointing_enable", True, None, None),  # enter POINTING when pointing.py exists and MEKF converged
    ("pointing_target", "sun", None, None),  # pointing target: 'sun' (point pointing_axis at the Sun)
    ("pointing_axis", (0.0, 0.0, 1.0), -1, 1.0),  # body axis to point (unit vector, body frame)
    # above this attitude sigma POINTING only holds the spin (law 'spin') or damps the rate (law 'pd')
    ("pointing_max_sigma_deg", 5.0, 0.01, 180.0),
    # POINTING falls back to FINE_DETUMBLE above this |w - b^| (must exceed pointing_spin_deg_s)
    ("pointing_max_rate_deg_s", 15.0, 0.01, 360.0),
    ("pointing_max_aborts", 3, 1, 1000),  # after this many rate fall-backs POINTING is disabled (MEKF hold)
    # 'spin': spin-stabilised Sun pointing (adcs.pointing.SpinPointing, the pointing axis is the spin axis);
    # 'pd': three-axis PD through the field projection (MagPointing; degrees to tens of degrees, see pointing.py)
    ("pointing_law", "spin", None, None),
    # spin rate about pointing_axis (law 'spin'): 0.1 rad per control cycle at 1 Hz (the held dipole then lags
    # the turning body by <= 3 deg)
    ("pointing_spin_deg_s", 5.73, 0.5, 30.0),
    # 1/s: the momentum turns to the Sun at k_sun sin(error) rad/s; k_sun ~ k_nut / 2.5 (steering slower than the
    # nutation damping); a 2e-3 A m^2 residual along the axis at 50 uT then leaves ~1 deg typical, 2.6 deg worst
    ("pointing_k_sun", 0.02, 1e-4, 1.0),
    # 1/s: nutation damping (rate across the spin axis relative to the steering's turn rate); >= 4x the nutation
    # frequency w_s |J_a - J_t| / J_t (0.011 1/s for the 1U)
    ("pointing_k_nut", 0.05, 0.0, 1.0),
    ("pointing_k_spin", 0.05, 1e-4, 1.0),  # 1/s: stage-1 spin-up loop (stage 2 holds the spin at k_sun / 10)
    # products of inertia Jxy, Jxz, Jyz (kg m^2, body) for the spin law's gyroscopic feed-forward (CAD values)
    ("inertia_products_kg_m2", (2.0e-5, -1.5e-5, 3.0e-5), -1, 1.0),
    # per-axis dipole below which the coil driver drives nothing (DRV8830 VSET < 6: 6 x 80.3 mV x N A / R,
    # 0.0068 A m^2 for the PyCubed coils); the spin law sigma-delta modulates across it; 0 = none
    ("coil_deadband_Am2", 0.0068, 0.0, 1.0),
    # pointing PD natural frequency (rad/s, law 'pd'); 0.004 gives dipoles below the DRV8830 dead band
    ("pointing_wn_rad_s", 0.05, 1e-5, 1.0),
    # --- models -------------------------------------------------------------
    ("igrf_degree", 10, 1, 13),  # IGRF degree evaluated on board
    # give the MEKF the on-board albedo model (albedo.py) for the diode rows
    ("use_albedo", True, None, None),
    # its Earth reflectivity: zonal (10-deg latitude bands of the TOMS mean, albedo.py) or one
    # uniform value; zonal has a third of the uniform model's error against the simulator's TOMS map
    ("albedo_zonal", True, None, None),
    # --- persistence ----------------------------------------------------------
    # records of the persistent store (adcs/persist.py: drive files NAME.a/NAME.b, NVM fallback):
    # the calibrations (reloaded at boot, finished phases skipped); '' = no persistence at all
    ("cal_path", "/adcs_cal", None, None),
    # mode, counters and the gyro bias (adcs/checkpoint.py: a reset resumes there); a bare name
    # sits in cal_path's folder; '' = off
    ("state_path", "adcs_state", None, None),
    # the state record is written on every mode change and at least this often (flash wear:
    # one FAT sector rewrite per save, ~1e5 cycles)
    ("checkpoint_s", 600, 10, 86400),
    # SAMD51 watchdog (microcontroller.watchdog, RESET mode) fed once per cycle; the chip rounds
    # the period up to 2^k cycles of its 1.024 kHz clock (8 s is exact); 0 = off
    ("watchdog_s", 8, 0, 16),
    # --- faults and SAFE ----------------------------------------------------
    ("fault_limit", 5, 1, 1000),  # consecutive faulted cycles before SAFE
    ("safe_hold_s", 600, 1, 10000000),  # time in SAFE before retrying DETUMBLE
    ("start_mode", "DETUMBLE", None, None),  # mode at boot (DETUMBLE, MAG_CAL, DIODE_CAL, FINE_DETUMBLE, MEKF)
    # calibrating filter in DIODE_CAL: 'diode-cal' (24 states, after batch magcal) or 'simultaneous' (33 states,
    # thesis 5.2: also estimates the magnetometer s, zeta, beta_B)
    ("diodecal_filter", "diode-cal", None, None),
    # --- simultaneous calibration (diodecal_filter = 'simultaneous') ---------
    # initial attitude sigma of the simultaneous filter: its TRIAD uses the UNcalibrated magnetometer (errors of
    # 20-40 deg seen in the Monte Carlo)
    ("simcal_sigma0_att_deg", 30.0, 0.1, 180.0),
    ("simcal_min_s", 5400, 0, 10000000),  # minimum time in DIODE_CAL with the simultaneous filter
    ("simcal_sigma_s", 0.01, 0.0, 10.0),  # ... exit also needs every magnetometer scale sigma below this
    ("simcal_sigma_zeta_deg", 0.5, 0.0, 90.0),  # ... and every non-orthogonality sigma below this
    ("simcal_sigma_bmag_uT", 0.3, 0.0, 100.0),  # ... and every magnetometer bias sigma below this
    # accept the filter's magnetometer calibration only if its |B| residual on the DIODE_CAL samples is below this
    # (and near the batch fit's); else batch fallback
    ("simcal_check_rms_uT", 2.0, 0.0, 100.0),
)
