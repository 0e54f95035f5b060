# The GAIL discriminator (peg_torchrl.modules.Discriminator): (observation window, one-hot
# action) -> one logit. A partial builder over the env's specs:
#   disc = hydra.utils.instantiate(cfg.discriminator)(env.observation_spec, env.action_spec)
# e.g. discriminator.spectral_norm=true; the DAC absorbing input follows algo.loss.absorbing.
defaults:
  - /_schemas/discriminator/mlp@_here_
