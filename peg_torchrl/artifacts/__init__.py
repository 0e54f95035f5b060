"""What a training run leaves behind, and reading it back: checkpoints and the exported
policy file (their formats), and a trained policy loaded from either.

- :mod:`~peg_torchrl.artifacts.checkpoint`: :func:`save_checkpoint`, :func:`load_checkpoint`
  (atomic, rotated, config- and version-checked), :class:`CheckpointError`.
- :mod:`~peg_torchrl.artifacts.policy`: :func:`export_policy`, :func:`read_policy_file`,
  :func:`load_policy` (the trained actor without Hydra).
- :mod:`~peg_torchrl.artifacts.loading`: :func:`load_eval_policy` (an exported policy, a run
  dir or a checkpoint) as a :class:`LoadedPolicy`.
"""

from peg_torchrl.artifacts.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from peg_torchrl.artifacts.loading import LoadedPolicy, PolicyLoadError, build_actor, load_eval_policy
from peg_torchrl.artifacts.policy import export_policy, load_policy, read_policy_file

__all__ = [
    "CheckpointError",
    "LoadedPolicy",
    "PolicyLoadError",
    "build_actor",
    "export_policy",
    "load_checkpoint",
    "load_eval_policy",
    "load_policy",
    "read_policy_file",
    "save_checkpoint",
]
