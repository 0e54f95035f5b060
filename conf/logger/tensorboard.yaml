# torchrl TensorboardLogger under <run>/logs (pip install tensorboard).
defaults:
  - /_schemas/logger/tensorboard@_here_
