# @package _global_
# A complete GAIL run at toy size (50 µm, a 3 mm deep hole, 2.5 s episodes): demos,
# discriminator, PPO, checkpoints, final evaluation, export, plots in a minute or two.
#   peg-train experiment=smoke
env:
  clearance_um: 50.0
  task:
    geometry:
      hole_depth_mm: 3.0
    episode:
      time_limit_s: 2.5
demos:
  path: data/demos/smoke_50um_3mm
n_demos: 4
algo:
  episodes: 4
  discriminator_iters: 5
  ppo_epochs: 2
  minibatch_size: 128
eval:
  episodes: 4
