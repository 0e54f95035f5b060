# @package hydra.launcher
# Local parallel processes through hydra-joblib-launcher (pip install -e '.[sweep]'):
#   peg-train -m hydra/launcher=local seed=0,1,2,3 algo=gail,bc
# n_jobs: processes at once, by default one per core this process may use. Each job steps
# its simulations on env.workers threads: env.workers=auto gives each job
# cores // n_jobs of them (1 with the default n_jobs), so jobs x workers never exceeds the
# cores; e.g. on 8 cores hydra.launcher.n_jobs=4 runs 4 jobs of 2 workers each.
defaults:
  - joblib
  - _self_

n_jobs: ${available_cores:}
backend: loky
