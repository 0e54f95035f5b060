# PPO on the task reward (success bonus 10, time cost 1/s): the RL baseline. Inoue et al.
# needed >= 100 episodes at 10 µm.
#   algo=ppo algo.episodes=200 algo.loss.entropy_coeff=0.02
defaults:
  - /_schemas/algo/ppo@_here_

episodes: 100
ppo_epochs: 10
minibatch_size: 256
lr: 3.0e-4
anneal_lr: false              # true: lr decays linearly to 0 over the episodes
