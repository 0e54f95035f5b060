# The simulated 6 µm task (peg_torchrl.envs.make_env). Every field of SimTaskConfig can be
# overridden, e.g. env.clearance_um=25 env.task.contact.friction=0.1
# env.task.start.tilt_range_deg=1.0 env.num_envs=8
defaults:
  - /_schemas/env/sim@_here_
