# peg-eval: run a policy on the task and print success rate and insertion time.
#   peg-eval n_episodes=100 policy=scripted|push|random env.clearance_um=10
defaults:
  - eval_schema
  - env: sim
  - _self_

seed: 0
n_episodes: 20
policy: scripted

hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/eval/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
