# A YRC1000 + GP8 cell as far as public sources tell: peg_torchrl.envs.cell.ROBOT_PRESETS
# ["yrc1000"] (a test keeps the two equal). The source of each value, or why it is an
# assumption: docs/robustness.md.
defaults:
  - /_schemas/env/robot/model@_here_

latency_periods: 1              # control periods between a command and its application
late_probability: 0.01          # a command one period late (link jitter)
wrench_lag_s: 0.08              # first-order lag of the applied wrench, s
force_noise_n: 0.1              # F/T white noise per reading (std)
torque_noise_nm: 0.005
force_bias_n: 0.2               # bias per episode (std), left after the tare
torque_bias_nm: 0.01
force_drift_n_per_sqrt_s: 0.02  # random walk
torque_drift_nm_per_sqrt_s: 0.001
force_resolution_n: 0.02        # reading step
torque_resolution_nm: 0.001
compensation_error_n: 0.1       # gravity/payload compensation error per episode (std)
pose_resolution_um: 1.0         # the controller's pose integers: 1 µm, 0.0001°
angle_resolution_deg: 0.0001
hole_position_error_um: 50.0    # the hole pose's estimate, per axis (std)
hole_angle_error_deg: 0.05
clearance_range_um: [4.0, 8.0]  # 6 µm nominal, a few µm either way
friction_range: [0.04, 0.1]     # lubricated steel
