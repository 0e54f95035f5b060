"""The on-disk layout of a demonstration dataset: schema version, fields, units.

A dataset holds one flat TensorDict of steps ``[N]`` in TorchRL's layout: the raw task
observations at step t at the root, those after the step under ``"next"``, the action
label, the raw command, done flags and an episode index. Windows and normalisation are
not stored: they are applied at load time with the env's own transforms.
"""

from __future__ import annotations

import torch

from peg_torchrl.envs.contract import RAW_OBS_SHAPES

#: Version of the dataset layout this package writes and reads (``meta.json``).
SCHEMA_VERSION = 1
#: ``meta.json["format"]``: tells a dataset directory from any other directory.
FORMAT_NAME = "peg-torchrl-demos"
SOURCES = ("scripted", "teleop", "hardware")

#: Raw observations of the task (the contract's, as the env gives them: float32), stored at
#: the root (step t) and under ``"next"`` (t + 1).
OBSERVATION_FIELDS: dict[str, tuple[tuple[int, ...], torch.dtype]] = {
    key: (shape, torch.float32) for key, shape in RAW_OBS_SHAPES.items()}
_FLAGS = {name: ((1,), torch.bool) for name in ("done", "terminated", "truncated")}

#: Every stored field: key -> (shape per step, dtype).
FIELDS: dict = {
    **OBSERVATION_FIELDS,
    "action": ((4,), torch.int64),
    "command": ((6,), torch.float32),
    "is_init": ((1,), torch.bool),
    **_FLAGS,
    "episode": ((), torch.int64),
    **{("next", k): v for k, v in OBSERVATION_FIELDS.items()},
    ("next", "reward"): ((1,), torch.float32),
    **{("next", k): v for k, v in _FLAGS.items()},
}

_WRENCH = "Fx, Fy, Fz (N), Mx, My, Mz (N·m)"
#: Units and meaning of each field, written into ``meta.json``.
UNITS = {
    "pose": "x, y, z (mm), roll, pitch, yaw (deg) of the peg tip in the hole frame",
    "wrench": f"{_WRENCH} measured at the wrist",
    "depth": "insertion depth (mm)",
    "commanded_wrench": f"{_WRENCH} applied to the controller during the previous step",
    "penetration_um": "deepest contact penetration (µm)",
    "physics_error": "1.0 when the simulation failed",
    "action": "one-hot of the 4 actions: 0 push + wiggle, 1 push, 2 wiggle, 3 neither",
    "command": f"{_WRENCH} commanded by the demonstrator at this step (raw, before labelling)",
    "reward": "task reward of the step",
    "episode": "index of the episode in the dataset",
}


def key_name(key) -> str:
    """``("next", "pose")`` -> ``"next.pose"``: how fields are named in messages."""
    return ".".join(key) if isinstance(key, tuple) else str(key)


def dtype_name(dtype: torch.dtype) -> str:
    return str(dtype).replace("torch.", "")
