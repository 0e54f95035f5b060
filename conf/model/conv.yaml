# The paper's generator (peg_torchrl.modules.ConvWindowPolicy: a 1-D convolution along the
# normalised window, dense layers fed with it and the action history, 4 logits) and a PPO
# critic. Both are partial builders over the env's specs:
#   actor = hydra.utils.instantiate(cfg.model.policy)(env.observation_spec, env.action_spec)
#   critic = hydra.utils.instantiate(cfg.model.value)(env.observation_spec, env.action_spec)
# e.g. model.policy.channels=[64] model.policy.kernel_size=3 model.policy.activation=relu
defaults:
  - /_schemas/model/conv@_here_
