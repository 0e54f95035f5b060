# Baseline: dense layers over the flattened window and the action history
# (peg_torchrl.modules.MLPWindowPolicy), and a PPO critic; used as conf/model/conv.yaml.
#   e.g. model=mlp model.policy.hidden=[128,128]
defaults:
  - /_schemas/model/mlp@_here_
