# peg-collect: record demonstrations into a dataset directory (see docs/demos.md).
#   peg-collect demos=scripted n_episodes=8 demos.path=data/demos/scripted
#   peg-collect demos=scripted demos.expert.epsilon=0.1 env.clearance_um=10 seed=3
#   peg-collect demos=teleop device=keyboard demos.path=data/demos/mine
#   peg-collect demos=teleop device=spacemouse
#   peg-collect plot=true n_episodes=0 demos.path=data/demos/mine plot_episode=0
defaults:
  - collect_schema
  - env: sim
  - demos: scripted
  - device: keyboard
  - override hydra/job_logging: peg
  - override hydra/help: peg_collect
  - _self_

seed: 0
n_episodes: 8
plot: false
plot_episode: -1

hydra:
  job:
    name: peg-collect        # <run dir>/peg-collect.log
  run:
    dir: outputs/collect/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/collect/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
