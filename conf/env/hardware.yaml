# The robot behind the YRC1000 UDP link (peg_torchrl.envs.hardware.make_hardware_env,
# docs/hardware.md). By default it talks to peg-robot-emulator on this machine:
#   peg-robot-emulator port=10040            # in another shell
#   peg-eval env=hardware env.port=10040
# On the robot: env.host=<controller IP> env.link.bind_host=<this PC's IP on that network>.
# Same keys as env=sim (clearance_um, task.*, window, eps, history, obs_keys) plus
# env.link.* (realtime, watchdog_periods, timeouts) and env.safety.* (force/torque limits,
# rate limits, workspace box, measured-force stop).
defaults:
  - /_schemas/env/hardware@_here_

host: 127.0.0.1       # peg-robot-emulator on this machine; on the robot: the controller's IP
