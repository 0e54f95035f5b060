# @package hydra.sweeper
# Hyperparameter search for GAIL with hydra-optuna-sweeper (an optional extra with its own
# pin optuna<3: pip install -e '.[optuna]', best in a separate environment). The objective
# is what peg-train returns when `objective` is set: here the held-out success rate.
#   peg-train -m hydra/sweeper=optuna_gail objective=eval.success_rate
# See docs/evaluation.md.
defaults:
  - optuna
  - _self_

direction: maximize
study_name: peg_gail
n_trials: 20
n_jobs: 1
sampler:
  seed: 0
params:
  algo.discriminator_iters: choice(50, 100, 200, 400)
  algo.lr: tag(log, interval(1e-4, 1e-3))
  algo.discriminator_lr: tag(log, interval(1e-4, 3e-3))
  algo.loss.reward_form: choice(airl, gail)
