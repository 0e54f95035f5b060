# Teleoperated demonstrations in MuJoCo's viewer at 100 Hz real time (pick device=...).
# A constant downward force (mapping.down_force_n) is applied; the device's x/y axes
# command lateral force, roll/pitch the tilt torque. Each step's raw command is stored
# beside its label; labeller thresholds decide push (downward force) and wiggle.
defaults:
  - /_schemas/demos/teleop@_here_

path: data/demos/teleop
save_failures: false
realtime: true
viewer: true
mapping:
  down_force_n: 10.0     # N, constant, downward (the paper's setting)
  lift_force_n: 13.0     # N, upward at full z (or the keyboard's lift toggle)
  lateral_force_n: 5.0   # N at full x / y deflection
  tilt_torque_nm: 0.05   # N·m at full roll / pitch deflection
  yaw_torque_nm: 0.0     # N·m at full yaw (the paper's experts never used it)
  deadzone: 0.05
labeller:
  push_threshold_n: 2.0            # downward force from which a step "pushes"
  wiggle_force_threshold_n: 0.5    # lateral force above which a step "wiggles"
  wiggle_torque_threshold_nm: 0.005
  hold_s: 0.1                      # a wiggle label is held this long after the last swing
