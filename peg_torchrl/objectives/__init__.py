"""Losses (discriminator, GAIL, BC) and the discriminator reward. Built on torch,
tensordict and torchrl only: this package imports neither MuJoCo nor dm_control.

- :class:`DiscriminatorLoss`: BCE on logits over balanced random expert/policy batches,
  optional per-sample gradient penalty and label smoothing; writes ``loss_discriminator``.
- :class:`DiscriminatorReward` / :func:`reward_from_logit`: the ``gail``, ``log_d`` and
  ``airl`` reward forms into ``("next", "reward")``, task reward kept as
  ``("next", "task_reward")``; optional DAC absorbing state.
- :class:`PPO`: ``ClipPPOLoss`` + GAE, with :func:`total_ppo_loss` (the summed terms a
  PPO step minimises); :class:`GAIL`: PPO as the generator + the two above, as two loss
  groups.
- :class:`DiscreteBCLoss`: cross-entropy on a discrete actor's logits (``loss_bc``).

Each has a Hydra config generated from its signature (``GAILLossConfig``, ...), registered
as ``<name>_schema`` by :func:`peg_torchrl.conf_schema.register`.
"""

from peg_torchrl.objectives.bc import BCLossConfig, DiscreteBCLoss, action_indices
from peg_torchrl.objectives.discriminator import DiscriminatorLoss, DiscriminatorLossConfig
from peg_torchrl.objectives.gail import GAIL, GAILLossConfig
from peg_torchrl.objectives.ppo import PPO, PPO_LOSSES, PPOLossConfig, total_ppo_loss
from peg_torchrl.objectives.reward import (
    REWARD_FORMS,
    DiscriminatorReward,
    DiscriminatorRewardConfig,
    reward_from_logit,
)

__all__ = [
    "GAIL",
    "PPO",
    "PPO_LOSSES",
    "BCLossConfig",
    "DiscriminatorLossConfig",
    "DiscriminatorRewardConfig",
    "GAILLossConfig",
    "PPOLossConfig",
    "REWARD_FORMS",
    "DiscreteBCLoss",
    "DiscriminatorLoss",
    "DiscriminatorReward",
    "action_indices",
    "reward_from_logit",
    "total_ppo_loss",
]
