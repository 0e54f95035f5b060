"""Losses (discriminator, GAIL, BC) and the discriminator reward. Built on torch,
tensordict and torchrl only: this package imports neither MuJoCo nor dm_control.

- :class:`DiscriminatorLoss`: BCE on logits over balanced random expert/policy batches,
  optional per-sample gradient penalty and label smoothing; writes ``loss_discriminator``.
- :class:`DiscriminatorReward` / :func:`reward_from_logit`: the ``gail``, ``log_d`` and
  ``airl`` reward forms into ``("next", "reward")``, task reward kept as
  ``("next", "task_reward")``; optional DAC absorbing state.
- :class:`GAIL`: ``ClipPPOLoss`` + GAE + the two above, as two loss groups;
  :func:`total_ppo_loss`: the summed ``ClipPPOLoss`` terms a PPO/generator step minimises.
- :class:`DiscreteBCLoss`: cross-entropy on a discrete actor's logits (``loss_bc``).
"""

from peg_torchrl.objectives.bc import DiscreteBCLoss, action_indices
from peg_torchrl.objectives.discriminator import DiscriminatorLoss
from peg_torchrl.objectives.gail import GAIL, PPO_LOSSES, total_ppo_loss
from peg_torchrl.objectives.reward import REWARD_FORMS, DiscriminatorReward, reward_from_logit

__all__ = [
    "GAIL",
    "PPO_LOSSES",
    "REWARD_FORMS",
    "DiscreteBCLoss",
    "DiscriminatorLoss",
    "DiscriminatorReward",
    "action_indices",
    "reward_from_logit",
    "total_ppo_loss",
]
