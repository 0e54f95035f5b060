# The simulated 6 µm task (peg_torchrl.envs.make_env). Every field of SimTaskConfig can be
# overridden, e.g. env.clearance_um=25 env.task.contact.friction=0.1
# env.task.start.tilt_range_deg=1.0 env.num_envs=8
# The cell around it: env/robot=ideal (default) | yrc1000 (docs/robustness.md), any field
# on top (env.robot.latency_periods=2), and domain randomisation per episode:
# env.randomize.friction=[0.04,0.3] env.randomize.latency_periods=[0,2]
defaults:
  - /_schemas/env/sim@_here_
  - robot: ideal
