"""TorchRL specs of the task contract (:mod:`peg_torchrl.envs.contract`), shared by the
simulated and the robot env, and the unbatched specs of an env."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Optional

import torch
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from peg_torchrl.envs.actions import N_ACTIONS
from peg_torchrl.envs.config import ActionConfig
from peg_torchrl.envs.contract import RAW_OBS_SHAPES, wrench_bounds


def make_specs(actions: ActionConfig, batch_size: Sequence[int] = (),
               device: Optional[torch.device | str] = "cpu") -> dict:
    """The env's specs for ``batch_size``: ``observation_spec`` (float32 raw
    observations), ``action_spec`` (a one-hot of the 4 actions, or a bounded wrench),
    ``reward_spec`` and ``done_spec`` (``done``, ``terminated``, ``truncated``)."""
    b = tuple(batch_size)
    observation = Composite(
        {key: Unbounded((*b, *shape), dtype=torch.float32, device=device)
         for key, shape in RAW_OBS_SHAPES.items()},
        shape=b, device=device)
    if actions.mode == "discrete":
        action = OneHot(N_ACTIONS, shape=(*b, N_ACTIONS), dtype=torch.int64, device=device)
    else:
        high = torch.tensor(wrench_bounds(actions), dtype=torch.float32)
        action = Bounded((-high).expand(*b, 6), high.expand(*b, 6), shape=(*b, 6), dtype=torch.float32,
                         device=device)
    done = Categorical(2, shape=(*b, 1), dtype=torch.bool, device=device)
    return {
        "observation_spec": observation,
        "action_spec": action,
        "reward_spec": Unbounded((*b, 1), dtype=torch.float32, device=device),
        "done_spec": Composite(done=done, terminated=done.clone(), truncated=done.clone(), shape=b,
                               device=device),
    }


def unbatched_specs(env: EnvBase):
    """``(observation_spec, action_spec)`` of one simulation of ``env``."""
    obs_spec, action_spec = env.observation_spec, env.action_spec
    for _ in env.batch_size:
        obs_spec, action_spec = obs_spec[0], action_spec[0]
    return obs_spec, action_spec
