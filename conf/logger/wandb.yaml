# torchrl WandbLogger (pip install wandb); offline by default: logger.offline=false to sync.
defaults:
  - /_schemas/logger/wandb@_here_

project: peg-torchrl
offline: true
