"""Training loops: GAIL as the paper runs it, BC and PPO, with checkpoints, resume,
torchrl logging, evaluation on held-out starts and an exported policy.

- :func:`train`: one ``peg-train`` run from a composed Hydra config.
- :class:`GAILTrainer`, :class:`BCTrainer`, :class:`PPOTrainer`: one iteration at a time.
- :func:`evaluate`: success rate (Wilson interval) and insertion times on fixed starts.
- :func:`export_policy`, :func:`load_policy`: the trained actor without Hydra.
- :func:`save_checkpoint`, :func:`load_checkpoint`: atomic, rotated, config-checked.

The file formats (checkpoints, ``policy.pt``) live in :mod:`peg_torchrl.artifacts`.
"""

from peg_torchrl.artifacts.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from peg_torchrl.artifacts.policy import export_policy, load_policy, read_policy_file
from peg_torchrl.trainers.bc import BCTrainer
from peg_torchrl.trainers.common import (
    ConfigError,
    build_env,
    evaluate,
    rollout_episodes,
    validate_config,
)
from peg_torchrl.trainers.gail import GAILTrainer
from peg_torchrl.trainers.ppo import PPOTrainer
from peg_torchrl.trainers.run import prepare_demos, train

__all__ = [
    "BCTrainer",
    "CheckpointError",
    "ConfigError",
    "GAILTrainer",
    "PPOTrainer",
    "build_env",
    "evaluate",
    "export_policy",
    "load_checkpoint",
    "load_policy",
    "prepare_demos",
    "read_policy_file",
    "rollout_episodes",
    "save_checkpoint",
    "train",
    "validate_config",
]
