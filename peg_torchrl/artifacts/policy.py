"""The trained policy as a file that loads without Hydra: the builder's name and keyword
arguments, the input shapes, the env settings it was trained with, the environment it was
trained in (:func:`peg_torchrl.provenance.environment`) and the state dict (``torch.save``;
loads with ``weights_only=True``)."""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from typing import Optional

import torch
from torchrl.data import Composite, OneHot, Unbounded
from torchrl.modules import ProbabilisticActor

from peg_torchrl.provenance import environment

FORMAT = "peg-torchrl-policy"
BUILDERS = ("peg_torchrl.modules.make_conv_actor", "peg_torchrl.modules.make_mlp_actor")


def export_policy(path, actor: ProbabilisticActor, builder: str, kwargs: dict, observation_spec,
                  n_actions: int, env: Optional[dict] = None, metrics: Optional[dict] = None) -> Path:
    """Save ``actor`` (built by ``builder(observation_spec, OneHot(n_actions), **kwargs)``)
    to ``path`` atomically. ``env``: the env settings to deploy it with (clearance, window,
    eps, history, obs_keys, control timestep); ``metrics``: e.g. the final evaluation. The
    file records the environment it was written in (``environment``)."""
    if builder not in BUILDERS:
        raise ValueError(f"builder={builder!r} is invalid: expected one of {BUILDERS}")
    shapes = {key: list(observation_spec[key].shape) for key in actor.in_keys
              if key in observation_spec.keys()}
    payload = {"format": FORMAT, "builder": builder, "kwargs": kwargs, "input_shapes": shapes,
               "n_actions": int(n_actions), "env": env or {}, "metrics": metrics or {},
               "environment": environment(),
               "state_dict": {k: v.detach().cpu() for k, v in actor.state_dict().items()}}
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def read_policy_file(path) -> dict:
    """The contents of an exported policy file (no code is unpickled)."""
    payload = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path}: is not an exported peg-torchrl policy (expected format {FORMAT!r})")
    return payload


def load_policy(path, deterministic: bool = False) -> ProbabilisticActor:
    """Rebuild an exported policy: a ``ProbabilisticActor`` reading ``observation`` and
    ``action_history`` and writing ``action`` (sampled; the mode with ``deterministic``).
    The env settings it expects are in ``read_policy_file(path)["env"]``."""
    payload = read_policy_file(path)
    module, name = payload["builder"].rsplit(".", 1)
    builder = getattr(importlib.import_module(module), name)
    spec = Composite({k: Unbounded(tuple(s)) for k, s in payload["input_shapes"].items()})
    actor = builder(spec, OneHot(payload["n_actions"], dtype=torch.int64), **payload["kwargs"],
                    default_interaction_type="deterministic" if deterministic else "random")
    actor.load_state_dict(payload["state_dict"])
    return actor.eval()
