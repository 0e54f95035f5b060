# Replays the commands of a recorded episode (device.path=DATASET device.episode=K);
# drives the teleop loop without a person, e.g. with demos.viewer=false.
defaults:
  - /_schemas/device/replay@_here_

episode: 0
