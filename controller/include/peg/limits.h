/* Compile-time maxima of the controller's own limits: a configuration above them is
 * refused (peg_config_check), whatever the PC asks. */
#ifndef PEG_LIMITS_H
#define PEG_LIMITS_H

/* The GP8's rated wrist load as a force: its 8 kg payload (YASKAWA MOTOMAN-GP8
 * specifications) times 9.80665 m/s^2. */
#define PEG_GP8_RATED_FORCE_N 78.45
/* The GP8's smallest allowable wrist moment (T axis 10 N m; R and B 17 N m). */
#define PEG_GP8_RATED_TORQUE_NM 10.0
/* Fastest change of a commanded component: 50 N and 1 N m per 10 ms period. */
#define PEG_MAX_FORCE_RATE_N_PER_S 5000.0
#define PEG_MAX_TORQUE_RATE_NM_PER_S 100.0
/* The largest guarded box around the hole (tip, hole frame), mm. */
#define PEG_MAX_WORKSPACE_XY_MM 50.0
#define PEG_MIN_WORKSPACE_Z_MM (-30.0)
#define PEG_MAX_WORKSPACE_Z_MM 50.0
/* The largest tilt of the tip from its start pose while running, deg. */
#define PEG_MAX_TILT_DEG 10.0
/* Watchdog and control period bounds (a test build may raise the watchdog's, -D). */
#ifndef PEG_MAX_WATCHDOG_PERIODS
#define PEG_MAX_WATCHDOG_PERIODS 10u
#endif
#define PEG_MIN_PERIOD_US 1000u
#define PEG_MAX_PERIOD_US 100000u
/* The largest yaw of a RESET target from the taught nominal orientation, deg (its roll and
 * pitch are bounded by max_tilt_deg). */
#define PEG_MAX_START_YAW_DEG 90.0
/* READY only when the move ended this close to the RESET target: mm, and deg per angle. */
#define PEG_AT_START_MM 0.1
#define PEG_AT_START_DEG 0.1
/* The force-control API's scale (counts per N and per N m) must lie in this range when set. */
#define PEG_MIN_COUNTS 1e-3
#define PEG_MAX_COUNTS 1e6
/* Commissioning (a provisional scale): the applied force and torque norms are capped here,
 * in the provisional scale's newtons (docs/controller.md, "Force units"). */
#define PEG_COMMISSIONING_MAX_FORCE_N 5.0
#define PEG_COMMISSIONING_MAX_TORQUE_NM 0.5
/* The run-time scale check: while running with |reference Fz| >= PEG_AGREE_MIN_N and the tip
 * settled (|dz/dt| <= PEG_SETTLED_MM_PER_S) for PEG_AGREE_PERIODS periods in a row, the
 * measured Fz must balance the reference within a factor PEG_AGREE_RATIO; else FAULT. */
#define PEG_AGREE_MIN_N 5.0
#define PEG_AGREE_RATIO 2.0
#define PEG_SETTLED_MM_PER_S 0.5
#define PEG_AGREE_PERIODS 10u

#endif
