# peg-train: GAIL (default), BC or PPO on the simulated 6 µm task; see docs/training.md.
#   peg-train                                   # GAIL, 20 episodes, 8 scripted demos
#   peg-train experiment=smoke                  # a complete GAIL run at toy size
#   peg-train algo=bc | algo=ppo algo.episodes=200
#   peg-train algo.discriminator_iters=300 algo.loss.reward_form=gail logger=tensorboard
#   peg-train resume=outputs/train/<run>        # continue a run from its latest checkpoint
#   peg-train -m experiment=paper seed=0,1,2,3,4
defaults:
  - train_schema
  - env: sim
  - algo: gail
  - model: conv
  - discriminator: mlp
  - demos: scripted
  - logger: csv
  - _self_
  - optional experiment: null
  # an experiment's sizes for the chosen algorithm: conf/experiment_algo/<experiment>_<algo>.yaml
  - optional experiment_algo@algo: ${experiment}_${algo}
  - override hydra/job_logging: peg
  - override hydra/help: peg_train

seed: 0
n_demos: 8          # demonstrations recorded into demos.path when it holds fewer
threads: 1          # torch.set_num_threads
eval:
  episodes: 20      # final evaluation on held-out starts
  every: 0          # also evaluate every this many training episodes (0: only at the end)
  deterministic: false
  batch: 20         # simulations stepped together in an evaluation (1: one episode at a time)
checkpoint:
  every: 1          # iterations between checkpoints (0: only the last)
  keep: 3

hydra:
  job:
    name: peg-train        # <run dir>/peg-train.log
  run:
    dir: outputs/train/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
