"""The peg-in-hole task as a TorchRL environment: :class:`PegInHoleEnv` and ``make_env``.

``PegInHoleEnv`` is an ``EnvBase`` over :class:`~peg_torchrl.envs.simulations.PegInHoleSimulations`:
``num_envs`` simulations stepped in one call on ``workers`` threads of MuJoCo's batch, so
TorchRL's per-call overhead is shared by the batch and the physics uses every core. Each
simulation runs the episode a dm_control env from :func:`~peg_torchrl.envs.task.load` seeded
alike would run, bit for bit, at any number of workers. torchrl's ``DMControlWrapper``
would work too but costs ~0.8 ms of Python per step for one env (measured in
``benchmarks/env_speed.py``), more than the physics.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Optional

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import EnvBase

from peg_torchrl.envs.actions import N_ACTIONS
from peg_torchrl.envs.cell import EPISODE_FIELDS, RandomizeConfig, RobotModelConfig
from peg_torchrl.envs.config import SimTaskConfig, TaskConfig
from peg_torchrl.envs.contract import RAW_OBS_SHAPES, seeded_rng, simulation_rngs
from peg_torchrl.envs.factory import ENV_BOUNDS, build_task_env
from peg_torchrl.envs.simulations import OBS_COLUMNS, PegInHoleSimulations, Workers
from peg_torchrl.envs.specs import make_specs
from peg_torchrl.envs.transforms import DEFAULT_EPS, DEFAULT_HISTORY, DEFAULT_WINDOW
from peg_torchrl.schema import signature_config


class PegInHoleEnv(EnvBase):
    """Batched TorchRL env over simulations of the peg-in-hole task.

    Args:
        config: the simulated task (:class:`SimTaskConfig`).
        num_envs: ``None`` for an unbatched env (batch size ``[]``), else the number of
            independent simulations (batch size ``[num_envs]``).
        seed: seeds simulation ``i`` with an independent stream of ``SeedSequence(seed)``.
        device: device of the output tensors.
        workers: threads stepping the simulations: ``"auto"`` (the cores available to the
            process, at most one per simulation) or an int in ``1..num_envs``. Results are
            the same for any value.

    Observations are float32 copies of the task's observations (``pose`` mm/deg,
    ``wrench`` N/N·m, ...), and with a non-ideal cell ``cell``, the episode's cell values
    (float64, :data:`~peg_torchrl.envs.cell.EPISODE_FIELDS`); the action is a one-hot of the
    paper's 4 actions, or the 6-vector wrench in ``mode="wrench"``. ``terminated`` on success,
    ``truncated`` at the time limit or on a physics error.
    """

    def __init__(self, config: SimTaskConfig, num_envs: Optional[int] = None,
                 seed: Optional[int] = None, device: str = "cpu", workers: Workers = "auto"):
        if num_envs is not None and (isinstance(num_envs, bool) or not isinstance(num_envs, int)
                                     or num_envs < 1):
            raise ValueError(f"num_envs={num_envs!r} is invalid: expected None or an int >= 1")
        batch = torch.Size([] if num_envs is None else [num_envs])
        super().__init__(device=device, batch_size=batch)
        self.config = config
        self._n = 1 if num_envs is None else num_envs
        self.simulations = PegInHoleSimulations(config, self._n, workers)
        self._discrete = config.actions.mode == "discrete"
        self._columns = [(key, OBS_COLUMNS[key], (*self.batch_size, *shape))
                         for key, shape in RAW_OBS_SHAPES.items()]
        self._flag_shape = (*self.batch_size, 1)
        for name, spec in make_specs(config.actions, self.batch_size, self.device).items():
            setattr(self, name, spec)
        self._cell_shape = (*self.batch_size, len(EPISODE_FIELDS))
        if self.simulations.cell.active:  # what the episode's cell is: its data can be sliced by it
            self.observation_spec["cell"] = Unbounded(shape=self._cell_shape, dtype=torch.float64,
                                                      device=self.device)
        self._set_seed(seed)

    # --- access to the simulations --------------------------------------------------
    @property
    def workers(self) -> int:
        """Threads stepping the simulations."""
        return self.simulations.workers

    @property
    def physics(self):
        """The first simulation as a ``PegInHolePhysics``: one object, whose ``.data`` is
        refreshed in place from the simulation's ``MjData`` on every access (a viewer
        holding it shows the state of the last access; writes to it do not reach the
        simulation). See :meth:`PegInHoleSimulations.physics`."""
        return self.simulations.physics(0)

    # --- EnvBase --------------------------------------------------------------------
    def _set_seed(self, seed: Optional[int]) -> None:
        self.simulations.rngs = simulation_rngs(seed, self._n)

    def seed_simulations(self, seeds: Sequence[int]) -> None:
        """Seed simulation ``i`` as an unbatched env seeded ``seeds[i]`` is seeded: after
        the next reset it runs that env's episode (start pose and wiggle torques), so one
        batch runs the episodes of several seeds at once."""
        seeds = list(seeds)
        if len(seeds) != self._n:
            raise ValueError(f"seeds has {len(seeds)} entries: expected one per simulation ({self._n})")
        self.simulations.rngs = [seeded_rng(seed) for seed in seeds]

    def _obs_td(self) -> dict:
        obs = torch.from_numpy(self.simulations.observation.astype(np.float32))
        out = {key: obs[:, cols].reshape(shape) for key, cols, shape in self._columns}
        if self.simulations.cell.active:
            out["cell"] = torch.from_numpy(self.simulations.cell_values.copy()).reshape(self._cell_shape)
        return out

    def _flags(self, values: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(values.copy()).reshape(self._flag_shape)

    def _reset(self, tensordict: Optional[TensorDictBase] = None, **kwargs) -> TensorDictBase:
        ids = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(-1).numpy()
            if not mask.all():
                ids = np.flatnonzero(mask)
        self.simulations.reset(ids)
        false = torch.zeros(self._flag_shape, dtype=torch.bool)
        out = self._obs_td()
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return self._to_td(out)

    def _to_td(self, entries: dict) -> TensorDictBase:
        td = TensorDict._new_unsafe(entries, batch_size=self.batch_size)
        return td.to(self.device) if self.device.type != "cpu" else td

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().cpu()
        if self._discrete:
            actions = action.reshape(self._n, N_ACTIONS).argmax(-1).numpy()
        else:
            actions = action.reshape(self._n, 6).double().numpy()
        # TorchRL's partial steps: simulations whose "_step" is False are not stepped (their
        # observation stays, reward 0, not done).
        partial = tensordict.get("_step", None)
        sims = self.simulations
        ids = None
        if partial is not None:
            active = partial.reshape(-1).cpu().numpy()
            if not active.all():
                ids = np.flatnonzero(active)
        if ids is None:
            sims.step(actions)
            reward, terminated, truncated = sims.reward, sims.terminated, sims.truncated
        else:
            sims.step(actions[ids], ids)
            reward, terminated, truncated = (np.zeros_like(a) for a in (sims.reward, sims.terminated,
                                                                         sims.truncated))
            reward[ids], terminated[ids] = sims.reward[ids], sims.terminated[ids]
            truncated[ids] = sims.truncated[ids]
        terminated, truncated = self._flags(terminated), self._flags(truncated)
        out = self._obs_td()
        out.update(
            reward=torch.from_numpy(reward.astype(np.float32)).reshape(self._flag_shape),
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
    workers: Workers = "auto",
    window: int = DEFAULT_WINDOW,
    eps: float = DEFAULT_EPS,
    history: int = DEFAULT_HISTORY,
    obs_keys: Sequence[str] = ("pose", "wrench"),
    robot: Optional[RobotModelConfig | dict | str] = None,
    randomize: Optional[RandomizeConfig | dict] = None,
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
        workers: threads stepping the simulations: ``"auto"`` (the cores available, at most
            one per simulation) or an int in ``1..num_envs``; results do not depend on it.
        window, eps: windowed LayerNorm length (steps) and epsilon.
        history: number of previous actions in ``action_history``.
        obs_keys: raw observation keys that go through the windowed LayerNorm.
        robot: the cell's robot model (``env/robot``: a preset name of
            :data:`~peg_torchrl.envs.cell.ROBOT_PRESETS`, a mapping or a
            :class:`~peg_torchrl.envs.cell.RobotModelConfig`); ``None`` keeps ``task``'s.
        randomize: domain randomisation ranges (``env.randomize``,
            :class:`~peg_torchrl.envs.cell.RandomizeConfig`); ``None`` keeps ``task``'s.
        transforms: ``False`` returns the bare :class:`PegInHoleEnv`.
        **overrides: task fields or groups on top of ``task`` (``friction=0.2``).

    Example:
        >>> env = make_env(seed=0, clearance_um=50.0)
        >>> td = env.reset()
        >>> td["observation"].shape, td["action_history"].shape
        (torch.Size([16, 12]), torch.Size([4, 4]))
    """
    def make_raw(config: SimTaskConfig, device: str) -> PegInHoleEnv:
        return PegInHoleEnv(config, num_envs=num_envs, seed=seed, device=device, workers=workers)

    if robot is not None:
        overrides["robot"] = robot
    if randomize is not None:
        overrides["randomize"] = randomize
    return build_task_env(make_raw, SimTaskConfig, clearance_um=clearance_um, task=task, window=window,
                          eps=eps, history=history, obs_keys=obs_keys, transforms=transforms, device=device,
                          **overrides)


#: ``env=sim``: the arguments of :func:`make_env`, with its defaults.
SimEnvConfig = signature_config(
    make_env, name="SimEnvConfig", path="peg_torchrl.envs.make_env",
    fields=("clearance_um", "task", "num_envs", "workers", "window", "eps", "history", "obs_keys", "robot",
            "randomize"),
    types={"task": SimTaskConfig, "robot": RobotModelConfig, "randomize": RandomizeConfig},
    bounds=ENV_BOUNDS)  # workers: resolve_workers, against the run's batches
