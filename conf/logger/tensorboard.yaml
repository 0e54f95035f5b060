# torchrl TensorboardLogger under <run>/logs (pip install tensorboard).
defaults:
  - tensorboard_schema
