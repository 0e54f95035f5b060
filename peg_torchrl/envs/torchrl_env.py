"""The peg-in-hole task as a TorchRL environment: :class:`PegInHoleEnv` and ``make_env``.

``PegInHoleEnv`` is an ``EnvBase`` over one or several dm_control environments of the task
(``num_envs``), stepped in one call so that TorchRL's per-call overhead is shared by the
batch. It drives each dm_control ``Environment`` through its own ``step``/``reset``, so
the raw env and the TorchRL env are the same simulation. torchrl's ``DMControlWrapper``
would work too but costs ~0.8 ms of Python per step for one env (measured in
``benchmarks/env_speed.py``), more than the physics.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Optional

import numpy as np
import torch
from dm_control.rl import control
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from peg_torchrl.envs.actions import N_ACTIONS
from peg_torchrl.envs.config import SimTaskConfig, TaskConfig
from peg_torchrl.envs.contract import RAW_OBS_SHAPES, seeded_rng, simulation_rngs
from peg_torchrl.envs.factory import build_task_env
from peg_torchrl.envs.specs import make_specs
from peg_torchrl.envs.task import load
from peg_torchrl.envs.transforms import DEFAULT_EPS, DEFAULT_HISTORY, DEFAULT_WINDOW
from peg_torchrl.schema import signature_config


class PegInHoleEnv(EnvBase):
    """Batched TorchRL env over dm_control peg-in-hole environments.

    Args:
        config: the simulated task (:class:`SimTaskConfig`).
        num_envs: ``None`` for an unbatched env (batch size ``[]``), else the number of
            independent simulations (batch size ``[num_envs]``).
        seed: seeds simulation ``i`` with an independent stream of ``SeedSequence(seed)``.
        device: device of the output tensors.

    Observations are float32 copies of the task's observations (``pose`` mm/deg,
    ``wrench`` N/N·m, ...); the action is a one-hot of the paper's 4 actions, or the
    6-vector wrench in ``mode="wrench"``. ``terminated`` on success, ``truncated`` at the
    time limit or on a physics error.
    """

    def __init__(self, config: SimTaskConfig, num_envs: Optional[int] = None,
                 seed: Optional[int] = None, device: str = "cpu"):
        if num_envs is not None and (not isinstance(num_envs, int) or num_envs < 1):
            raise ValueError(f"num_envs={num_envs!r} is invalid: expected None or an int >= 1")
        batch = torch.Size([] if num_envs is None else [num_envs])
        super().__init__(device=device, batch_size=batch)
        self.config = config
        self._n = 1 if num_envs is None else num_envs
        self.dm_envs: list[control.Environment] = [load(config=config) for _ in range(self._n)]
        self._discrete = config.actions.mode == "discrete"
        self._slices, start = {}, 0
        for key, shape in RAW_OBS_SHAPES.items():
            size = int(np.prod(shape))
            self._slices[key] = (slice(start, start + size), shape)
            start += size
        self._obs = np.zeros((self._n, start), dtype=np.float32)
        for name, spec in make_specs(config.actions, self.batch_size, self.device).items():
            setattr(self, name, spec)
        self._set_seed(seed)

    # --- access to the simulations --------------------------------------------------
    @property
    def physics(self):
        """Physics of the first simulation (``.data`` is its live ``MjData``)."""
        return self.dm_envs[0].physics

    # --- EnvBase --------------------------------------------------------------------
    def _set_seed(self, seed: Optional[int]) -> None:
        for env, rng in zip(self.dm_envs, simulation_rngs(seed, self._n)):
            env.task._random = rng

    def seed_simulations(self, seeds: Sequence[int]) -> None:
        """Seed simulation ``i`` as an unbatched env seeded ``seeds[i]`` is seeded: after
        the next reset it runs that env's episode (start pose and wiggle torques), so one
        batch runs the episodes of several seeds at once."""
        seeds = list(seeds)
        if len(seeds) != self._n:
            raise ValueError(f"seeds has {len(seeds)} entries: expected one per simulation ({self._n})")
        for env, seed in zip(self.dm_envs, seeds):
            env.task._random = seeded_rng(seed)

    def _write_obs(self, i: int, observation: dict) -> None:
        row = self._obs[i]
        for key, (sl, _) in self._slices.items():
            row[sl] = np.ravel(observation[key])

    def _obs_td(self) -> dict:
        obs = torch.from_numpy(self._obs.copy())
        if not self.batch_size:
            obs = obs[0]
        out = {}
        for key, (sl, shape) in self._slices.items():
            out[key] = obs[..., sl].reshape(*self.batch_size, *shape)
        return out

    def _reset(self, tensordict: Optional[TensorDictBase] = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(-1).tolist()
        for i, env in enumerate(self.dm_envs):
            if mask is None or mask[i]:
                self._write_obs(i, env.reset().observation)
        false = torch.zeros((*self.batch_size, 1), dtype=torch.bool)
        out = self._obs_td()
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return self._to_td(out)

    def _to_td(self, entries: dict) -> TensorDictBase:
        td = TensorDict._new_unsafe(entries, batch_size=self.batch_size)
        return td.to(self.device) if self.device.type != "cpu" else td

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if self._discrete:
            actions = action.reshape(self._n, N_ACTIONS).argmax(-1).tolist()
        else:
            actions = action.reshape(self._n, 6).detach().cpu().double().numpy()
        reward = np.zeros((self._n, 1), dtype=np.float32)
        status = np.zeros((self._n, 2), dtype=bool)  # terminated, truncated
        # TorchRL's partial steps: simulations whose "_step" is False are not stepped (their
        # observation stays, reward 0, not done).
        partial = tensordict.get("_step", None)
        active = None if partial is None else partial.reshape(-1).tolist()
        for i, env in enumerate(self.dm_envs):
            if active is not None and not active[i]:
                continue
            ts = env.step(actions[i])
            self._write_obs(i, ts.observation)
            reward[i] = ts.reward
            task = env.task
            status[i] = task.terminated, task.truncated
        shape = (*self.batch_size, 1)
        terminated = torch.from_numpy(status[:, :1].copy()).reshape(shape)
        truncated = torch.from_numpy(status[:, 1:].copy()).reshape(shape)
        out = self._obs_td()
        out.update(
            reward=torch.from_numpy(reward).reshape(shape),
            done=terminated | truncated,
            terminated=terminated,
            truncated=truncated,
        )
        return self._to_td(out)


def make_env(
    seed: Optional[int] = None,
    *,
    clearance_um: Optional[float] = None,
    task: Optional[TaskConfig | dict] = None,
    num_envs: Optional[int] = None,
    window: int = DEFAULT_WINDOW,
    eps: float = DEFAULT_EPS,
    history: int = DEFAULT_HISTORY,
    obs_keys: Sequence[str] = ("pose", "wrench"),
    transforms: bool = True,
    device: str = "cpu",
    **overrides: Any,
) -> EnvBase:
    """Build the simulated task as a TorchRL env (a ``TransformedEnv`` by default).

    Args:
        seed: seeds the task RNGs (start poses, wiggle torques).
        clearance_um: hole width minus peg width (µm); ``None`` keeps ``task``'s.
        task: a :class:`SimTaskConfig` (a plain :class:`TaskConfig` gets the default
            simulator) or a mapping of its groups (what Hydra passes).
        num_envs: ``None`` (unbatched) or the number of simulations stepped together.
        window, eps: windowed LayerNorm length (steps) and epsilon.
        history: number of previous actions in ``action_history``.
        obs_keys: raw observation keys that go through the windowed LayerNorm.
        transforms: ``False`` returns the bare :class:`PegInHoleEnv`.
        **overrides: task fields or groups on top of ``task`` (``friction=0.2``).

    Example:
        >>> env = make_env(seed=0, clearance_um=50.0)
        >>> td = env.reset()
        >>> td["observation"].shape, td["action_history"].shape
        (torch.Size([16, 12]), torch.Size([4, 4]))
    """
    def make_raw(config: SimTaskConfig, device: str) -> PegInHoleEnv:
        return PegInHoleEnv(config, num_envs=num_envs, seed=seed, device=device)

    return build_task_env(make_raw, SimTaskConfig, clearance_um=clearance_um, task=task, window=window,
                          eps=eps, history=history, obs_keys=obs_keys, transforms=transforms, device=device,
                          **overrides)


#: ``env=sim``: the arguments of :func:`make_env`, with its defaults.
SimEnvConfig = signature_config(
    make_env, name="SimEnvConfig", path="peg_torchrl.envs.make_env",
    fields=("clearance_um", "task", "num_envs", "window", "eps", "history", "obs_keys"),
    types={"task": SimTaskConfig})
