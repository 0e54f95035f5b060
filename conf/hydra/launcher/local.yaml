# @package hydra.launcher
# Local parallel processes through hydra-joblib-launcher (pip install -e '.[sweep]'):
#   peg-train -m hydra/launcher=local seed=0,1,2,3 algo=gail,bc
# n_jobs: processes at once (-1: one per core). Each job uses `threads` torch threads.
defaults:
  - joblib
  - _self_

n_jobs: -1
backend: loky
