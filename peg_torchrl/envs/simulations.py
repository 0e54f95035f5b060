"""``PegInHoleSimulations``: many simulations of the peg-in-hole task stepped together on
MuJoCo's thread pool (``mujoco.batch.Batch``), with the task contract applied over arrays.

It is the task of :class:`~peg_torchrl.envs.task.PegInsertion` for ``n`` simulations at
once: the same model, the same reset sequence, the same action → wrench mapping and RNG
draws, the same episode rules (:class:`~peg_torchrl.envs.contract.EpisodeRules`, written
for arrays), so simulation ``i`` seeded like a dm_control env from
:func:`~peg_torchrl.envs.task.load` runs its episode bit for bit, and the results do not
depend on the number of worker threads (MuJoCo's batch guarantees it for the physics; the
task's work is per simulation). :class:`~peg_torchrl.envs.torchrl_env.PegInHoleEnv` is the
TorchRL env over it; the dm_control ``load()`` env remains the single-simulation API.

A simulation whose physics raises (a MuJoCo error inside the step) keeps its state, its
episode ends as a physics failure, and the others' steps are kept.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Optional, Union

import mujoco
import numpy as np
from mujoco import batch as mj_batch

from peg_torchrl.envs.actions import WrenchMapping
from peg_torchrl.envs.config import SimTaskConfig
from peg_torchrl.envs.contract import RAW_OBS_SHAPES, EpisodeRules, depth_mm, simulation_rngs
from peg_torchrl.envs.model import JOINTS, MM, build_mjcf
from peg_torchrl.envs.physics import (
    FAILURE_WARNINGS,
    PegInHolePhysics,
    contact_normal_force_n,
    penetration_um,
    rpy_deg,
)

Workers = Union[int, str]

#: Column slices of the raw observation in :attr:`PegInHoleSimulations.observation`.
OBS_COLUMNS: dict[str, slice] = {}
_start = 0
for _key, _shape in RAW_OBS_SHAPES.items():
    OBS_COLUMNS[_key] = slice(_start, _start + int(np.prod(_shape)))
    _start += int(np.prod(_shape))
OBS_SIZE = _start
del _start, _key, _shape


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def resolve_workers(workers: Workers, n: int, name: str = "workers",
                    error: type[Exception] = ValueError) -> int:
    """Worker threads for ``n`` simulations: ``"auto"`` is the cores available to the
    process, at most ``n``; an int must lie in ``1..n``. A bad value raises ``error``
    naming ``name`` (``env.workers`` when a config is checked)."""
    if workers == "auto":
        return max(1, min(available_cores(), n))
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or not 1 <= workers <= n:
        raise error(f"{name}={workers!r} is invalid: expected 'auto' or an int in 1..{n} "
                    f"(at most one thread per simulation; the largest batch here has {n})")
    return int(workers)


def check_workers(workers: Workers, n: int, name: str = "env.workers",
                  error: type[Exception] = ValueError) -> None:
    """Check a config's ``workers`` against the largest batch ``n`` it will step (at
    composition, before anything is built): :func:`resolve_workers`'s rule and message."""
    resolve_workers(workers, n, name, error)


class PegInHoleSimulations:
    """``n`` simulations of the task on ``workers`` threads.

    Args:
        config: the simulated task.
        n: number of simulations.
        workers: threads stepping them (``"auto"``: the cores available, at most ``n``).

    State after :meth:`reset` / :meth:`step`, one entry per simulation: ``observation``
    ``(n, 21)`` float64, the raw observation in :data:`OBS_COLUMNS` order (``pose`` mm/deg,
    ``wrench`` N/N·m, ``depth`` mm, ``commanded_wrench``, ``penetration_um``,
    ``physics_error``); ``reward``; ``terminated``, ``truncated``, ``success``,
    ``physics_error``; ``steps`` of the episode; ``insertion_time_s`` (NaN until success).
    ``rngs`` are the task RNGs (start poses, wiggle torques), one per simulation.

    Example:
        >>> sims = PegInHoleSimulations(SimTaskConfig(), n=2, workers=1)
        >>> sims.rngs = simulation_rngs(0, 2)
        >>> sims.reset()
        >>> sims.step(np.array([1, 1]))
        >>> sims.observation.shape, sims.steps.tolist()
        ((2, 21), [1, 1])
    """

    def __init__(self, config: SimTaskConfig, n: int, workers: Workers = 1):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n={n!r} is invalid: expected an int >= 1 simulations")
        self.config = config
        self.n = int(n)
        self.workers = resolve_workers(workers, self.n)
        self.rules = EpisodeRules(config)
        self.n_substeps = config.n_substeps
        self._xml = build_mjcf(config).to_xml_string()
        self.model = mujoco.MjModel.from_xml_string(self._xml)
        # persistent: one MjData per simulation, as the dm_control env has, so that a
        # materialised simulation (physics(i)) is exactly the one the task observed.
        self.batch = mj_batch.Batch(self.model, self.n, self.workers, persistent=True)
        model, b = self.model, self.batch
        self._all = np.arange(self.n)
        self._tip = model.site("tip").id
        qadr = np.array([model.joint(j).qposadr[0] for j in JOINTS])
        self._qpos_adr = qadr
        self._target_ctrl = np.array([model.actuator(f"impedance_{j}").id for j in JOINTS])
        self._wrench_ctrl = np.array([model.actuator(f"wrench_{j}").id for j in JOINTS])
        f, t = model.sensor("wrist_force").adr[0], model.sensor("wrist_torque").adr[0]
        self._wrench_cols = np.r_[f:f + 3, t:t + 3]
        contacts = model.sensor("peg_contacts")
        self._contact_cols = slice(contacts.adr[0], contacts.adr[0] + contacts.dim[0])
        self._qpos, self._qvel, self._ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self._site_xpos, self._site_xmat = b.bind("site_xpos"), b.bind("site_xmat")
        self._sensordata = b.bind("sensordata")
        self._disable = b.expand("opt.disableflags")
        self._flags = int(model.opt.disableflags)
        self._warnings = np.zeros((self.n, len(FAILURE_WARNINGS)), dtype=np.int64)
        self.mapping = WrenchMapping(config.actions, config.episode.control_timestep_s, n=self.n)
        self.rngs: list[np.random.RandomState] = simulation_rngs(None, self.n)
        self.observation = np.zeros((self.n, OBS_SIZE))
        self.reward = np.zeros(self.n)
        self.steps = np.zeros(self.n, dtype=np.int64)
        self.success = np.zeros(self.n, dtype=bool)
        self.physics_error = np.zeros(self.n, dtype=bool)
        self.terminated = np.zeros(self.n, dtype=bool)
        self.truncated = np.zeros(self.n, dtype=bool)
        self.penetration_um = np.zeros(self.n)
        self.insertion_time_s = np.full(self.n, np.nan)
        self._physics: Optional[PegInHolePhysics] = None

    # --- episodes ---------------------------------------------------------------------------
    def _ids(self, ids: Optional[Sequence[int]]) -> np.ndarray:
        if ids is None:
            return self._all
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= self.n or np.any(np.diff(ids) <= 0)):
            raise ValueError(f"ids={ids.tolist()!r} is invalid: expected sorted unique simulations "
                             f"in 0..{self.n - 1}")
        return ids

    def reset(self, ids: Optional[Sequence[int]] = None) -> None:
        """Start a new episode in simulations ``ids`` (all when ``None``), as the dm_control
        env's reset does: each draws its start pose then its wiggle state from its RNG; the
        peg is placed at rest with its tip at the start pose, springs centred there."""
        sel = self._ids(ids)
        if not sel.size:
            return
        call = None if ids is None else sel
        b = self.batch
        b.reset(call, stage=mujoco.mjtStage.mjSTAGE_NONE)
        rngs = [self.rngs[i] for i in sel]
        starts = np.array([self.config.start.draw(r) for r in rngs], dtype=np.float64).reshape(-1, 6)
        self.mapping.reset_many(rngs, sel)
        target_tip = starts[:, :3] * MM
        q = np.concatenate([target_tip, np.radians(starts[:, 3:])], axis=1)
        rows, joints = sel[:, None], self._qpos_adr[None, :]
        # With the rotation centre above the tip, a tilt moves the tip: correct once.
        for _ in range(2):
            self._qpos[rows, joints] = q
            b.forward(call)
            q[:, :3] += target_tip - (1e3 * self._site_xpos[sel, self._tip]) * MM
        self._qpos[rows, joints] = q
        self._qvel[sel] = 0.0
        self._ctrl[rows, self._target_ctrl[None, :]] = q
        self._ctrl[rows, self._wrench_ctrl[None, :]] = 0.0
        b.forward(call)
        self._warnings[sel] = b.warning[sel][:, FAILURE_WARNINGS, 1]
        # dm_control's after_reset: forward with the actuators off (the first observation)
        self._disable[sel] = self._flags | int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
        b.forward(call)
        self._disable[sel] = self._flags
        self.reward[sel] = 0.0
        self.steps[sel] = 0
        for flags in (self.success, self.physics_error, self.terminated, self.truncated):
            flags[sel] = False
        self.penetration_um[sel] = 0.0
        self.insertion_time_s[sel] = np.nan
        self._observe(sel)

    def step(self, actions: np.ndarray, ids: Optional[Sequence[int]] = None) -> None:
        """One control step of simulations ``ids`` (all when ``None``): ``actions`` holds
        their action indices ``(k,)`` (discrete) or wrenches ``(k, 6)`` (N, N·m)."""
        sel = self._ids(ids)
        if not sel.size:
            return
        call = None if ids is None else sel
        wrench = self.mapping.map_many(actions, [self.rngs[i] for i in sel], sel)
        self._ctrl[sel[:, None], self._wrench_ctrl[None, :]] = wrench
        raised = np.zeros(sel.size, dtype=bool)
        try:
            self.batch.step(call, self.n_substeps, mujoco.mjtStage.mjSTAGE_NONE)
        except mj_batch.SimulationError as error:  # those kept their state; the others ran
            raised = np.isin(sel, error.ids)
        self._after_step(sel, raised)

    def _after_step(self, sel: np.ndarray, raised: np.ndarray) -> None:
        rules = self.rules
        steps = self.steps[sel] + 1
        self.steps[sel] = steps
        readings = self._sensordata[sel, self._contact_cols].reshape(sel.size, -1, 5)
        pen = penetration_um(readings)
        counts = self.batch.warning[sel][:, FAILURE_WARNINGS, 1]
        fault = (counts > self._warnings[sel]).any(axis=1) | ~np.isfinite(self._qpos[sel].sum(axis=1))
        self._warnings[sel] = counts
        failed = rules.failed(fault | raised, pen)
        z = self._site_xpos[sel, self._tip, 2]
        success = rules.succeeded(depth_mm(1e3 * z), failed)
        terminated, truncated = rules.end(steps, success, failed)
        self.penetration_um[sel] = pen
        self.physics_error[sel] = failed
        self.success[sel] = success
        self.terminated[sel] = terminated
        self.truncated[sel] = truncated
        self.reward[sel] = rules.reward(success)
        won = sel[success]
        self.insertion_time_s[won] = rules.insertion_time_s(self.steps[won])
        self._observe(sel)

    def _observe(self, sel: np.ndarray) -> None:
        obs, cols = self.observation, OBS_COLUMNS
        pose = np.empty((sel.size, 6))
        pose[:, :3] = 1e3 * self._site_xpos[sel, self._tip]
        xmat = self._site_xmat[sel, self._tip]
        for j in range(sel.size):
            pose[j, 3:] = rpy_deg(xmat[j])
        obs[sel, cols["pose"]] = pose
        obs[sel, cols["wrench"]] = -self._sensordata[sel[:, None], self._wrench_cols[None, :]]
        obs[sel, cols["depth"].start] = depth_mm(pose[:, 2])
        obs[sel, cols["commanded_wrench"]] = self._ctrl[sel[:, None], self._wrench_ctrl[None, :]]
        obs[sel, cols["penetration_um"].start] = self.penetration_um[sel]
        obs[sel, cols["physics_error"].start] = self.physics_error[sel]

    # --- readings beyond the observation ------------------------------------------------------
    def contact_normal_force_n(self) -> np.ndarray:
        """Total normal force of each simulation's peg contacts after its last call, N ``(n,)``."""
        readings = self._sensordata[:, self._contact_cols].reshape(self.n, -1, 5)
        return contact_normal_force_n(readings)

    def time_s(self) -> np.ndarray:
        """Simulated time of each simulation's episode, s ``(n,)``."""
        return self.batch.bind("time").copy()

    def physics(self, i: int = 0) -> PegInHolePhysics:
        """Simulation ``i`` as a :class:`PegInHolePhysics` (a copy of its whole ``MjData``
        now, for rendering and inspection; writes to it do not reach the simulation)."""
        if not 0 <= i < self.n:
            raise ValueError(f"i={i!r} is invalid: expected a simulation in 0..{self.n - 1}")
        if self._physics is None:
            self._physics = PegInHolePhysics.from_xml_string(self._xml)
        self.batch.get_data(i, self._physics.data.ptr)
        return self._physics
