# torchrl WandbLogger (pip install wandb); offline by default: logger.offline=false to sync.
defaults:
  - wandb_schema

project: peg-torchrl
offline: true
