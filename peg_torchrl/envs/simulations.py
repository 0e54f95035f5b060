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

from collections.abc import Sequence
from typing import Optional, Union

import mujoco
import numpy as np
from mujoco import batch as mj_batch

from peg_torchrl.cores import Workers, available_cores, resolve_workers  # noqa: F401 (re-exported)
from peg_torchrl.envs.actions import WrenchMapping
from peg_torchrl.envs.cell import CellModel, draw_episode_keys
from peg_torchrl.envs.config import SimTaskConfig
from peg_torchrl.envs.contract import RAW_OBS_SHAPES, EpisodeRules, depth_mm, simulation_rngs
from peg_torchrl.envs.model import JOINTS, MIN_LAG_S, MM, ModelVariation, build_mjcf
from peg_torchrl.envs.physics import (
    FAILURE_WARNINGS,
    PegInHolePhysics,
    normal_force_from_contacts_n,
    penetration_from_contacts_um,
    rpy_deg,
    state_failed,
)

#: Column slices of the raw observation in :attr:`PegInHoleSimulations.observation`.
OBS_COLUMNS: dict[str, slice] = {}
_start = 0
for _key, _shape in RAW_OBS_SHAPES.items():
    OBS_COLUMNS[_key] = slice(_start, _start + int(np.prod(_shape)))
    _start += int(np.prod(_shape))
OBS_SIZE = _start
del _start, _key, _shape


def _columns(field: np.ndarray, index) -> np.ndarray:
    """Columns ``index`` of an ``(n, m)`` field as a live view (they are consecutive in the
    task's model: joints, actuators and warnings are declared in order)."""
    index = np.asarray(index, dtype=np.int64)
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return field[:, index[0]:index[0] + index.size]
    raise ValueError(f"columns {index.tolist()} are not consecutive: the model's layout changed")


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
        tip = model.site("tip").id
        qpos, qvel, ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        sensordata = b.bind("sensordata")
        # Live (n, ...) views of the fields the task reads and writes, made once: the hot
        # path then indexes rows only (a slice for all simulations, ids for some).
        self._qpos, self._qvel = qpos, qvel
        self._joint_qpos = _columns(qpos, [model.joint(j).qposadr[0] for j in JOINTS])
        self._target_ctrl = _columns(ctrl, [model.actuator(f"impedance_{j}").id for j in JOINTS])
        self._wrench_ctrl = _columns(ctrl, [model.actuator(f"wrench_{j}").id for j in JOINTS])
        self._tip_xpos = b.bind("site_xpos")[:, tip]
        self._tip_xmat = b.bind("site_xmat")[:, tip]
        f, t = model.sensor("wrist_force").adr[0], model.sensor("wrist_torque").adr[0]
        self._force, self._torque = sensordata[:, f:f + 3], sensordata[:, t:t + 3]
        contacts = model.sensor("peg_contacts")
        adr, dim = contacts.adr[0], contacts.dim[0]
        self._contacts = sensordata[:, adr:adr + dim].reshape(self.n, -1, 5)
        if not np.shares_memory(self._contacts, sensordata):  # a copy would never refresh
            raise RuntimeError("the peg_contacts sensor readings are not a view of the batch's sensordata")
        self._warning_counts = _columns(b.warning[:, :, 1], np.sort(FAILURE_WARNINGS))  # any() of them
        self._disable = b.expand("opt.disableflags")
        self._flags = int(model.opt.disableflags)
        self._warnings = np.zeros((self.n, len(FAILURE_WARNINGS)), dtype=np.int64)
        self.mapping = WrenchMapping(config.actions, config.episode.control_timestep_s, n=self.n)
        self.cell = CellModel(config.robot, config.randomize, self.n, config.episode.control_timestep_s,
                              config.geometry.clearance_um, config.contact.friction)
        self._commanded = np.zeros((self.n, 6))
        self._cell_fields: dict[str, np.ndarray] = {}
        if self.cell.active:
            self._variation = ModelVariation(config, model, clearance=self.cell.varies["clearance_um"])
            self._cell_fields = {name: b.expand(name) for name in self._variation.base}
            if self.cell.varies["friction"]:
                self._cell_fields["geom_friction"] = b.expand("geom_friction")
            if self.cell.lags:
                self._cell_fields["actuator_dynprm"] = b.expand("actuator_dynprm")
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
    def _select(self, ids: Optional[Sequence[int]]) -> tuple[Union[slice, np.ndarray], Optional[np.ndarray]]:
        """``(rows, call_ids)``: the rows of the state arrays (a slice for all simulations)
        and the ids for MuJoCo's batch (``None`` for all)."""
        if ids is None:
            return slice(None), None
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        if ids.size and (ids[0] < 0 or ids[-1] >= self.n or np.any(np.diff(ids) <= 0)):
            raise ValueError(f"ids={ids.tolist()!r} is invalid: expected sorted unique simulations "
                             f"in 0..{self.n - 1}")
        return ids, ids

    def reset(self, ids: Optional[Sequence[int]] = None, cell_keys: Optional[Sequence[int]] = None) -> None:
        """Start a new episode in simulations ``ids`` (all when ``None``), as the dm_control
        env's reset does: each draws its start pose, its wiggle state, then (a non-ideal cell)
        its episode key from its RNG; the peg is placed at rest with its tip at the start pose,
        springs centred there. ``cell_keys``: the episodes' keys instead of drawn ones (to
        replay an emulator's episode, :func:`~peg_torchrl.envs.cell.episode_key`)."""
        rows, call = self._select(ids)
        sel = self._all[rows]
        if not sel.size:
            return
        b = self.batch
        b.reset(call, stage=mujoco.mjtStage.mjSTAGE_NONE)
        rngs = [self.rngs[i] for i in sel]
        starts = np.array([self.config.start.draw(r) for r in rngs], dtype=np.float64).reshape(-1, 6)
        self.mapping.reset_many(rngs, rows)
        if self.cell.active:
            keys = draw_episode_keys(rngs) if cell_keys is None else np.asarray(cell_keys, dtype=np.uint64)
            self._start_cell(rows, keys)
            starts = self.cell.true_start(rows, starts)
        target_tip = starts[:, :3] * MM
        q = np.concatenate([target_tip, np.radians(starts[:, 3:])], axis=1)
        # With the rotation centre above the tip, a tilt moves the tip: correct once.
        for _ in range(2):
            self._joint_qpos[rows] = q
            b.forward(call)
            q[:, :3] += target_tip - (1e3 * self._tip_xpos[rows]) * MM
        self._joint_qpos[rows] = q
        self._qvel[rows] = 0.0
        self._target_ctrl[rows] = q
        self._wrench_ctrl[rows] = 0.0
        self._commanded[rows] = 0.0
        b.forward(call)
        self._warnings[rows] = self._warning_counts[rows]
        # dm_control's after_reset: forward with the actuators off (the first observation)
        self._disable[rows] = self._flags | int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
        b.forward(call)
        self._disable[rows] = self._flags
        self.reward[rows] = 0.0
        self.steps[rows] = 0
        for flags in (self.success, self.physics_error, self.terminated, self.truncated):
            flags[rows] = False
        self.penetration_um[rows] = 0.0
        self.insertion_time_s[rows] = np.nan
        self._observe(rows, sel.size)

    def step(self, actions: np.ndarray, ids: Optional[Sequence[int]] = None) -> None:
        """One control step of simulations ``ids`` (all when ``None``): ``actions`` holds
        their action indices ``(k,)`` (discrete) or wrenches ``(k, 6)`` (N, N·m)."""
        rows, call = self._select(ids)
        k = self.n if call is None else call.size
        if not k:
            return
        randoms = self.rngs if call is None else [self.rngs[i] for i in call]
        commanded = self.mapping.map_many(actions, randoms, rows)
        self._commanded[rows] = commanded
        self._wrench_ctrl[rows] = self.cell.command(rows, commanded) if self.cell.active else commanded
        raised = None
        try:
            self.batch.step(call, self.n_substeps, mujoco.mjtStage.mjSTAGE_NONE)
        except mj_batch.SimulationError as error:  # those kept their state; the others ran
            raised = np.isin(self._all[rows], error.ids)
        self._after_step(rows, k, raised)

    def _after_step(self, rows, k: int, raised: Optional[np.ndarray]) -> None:
        rules = self.rules
        steps = self.steps[rows] + 1
        self.steps[rows] = steps
        pen = penetration_from_contacts_um(self._contacts[rows])
        counts = self._warning_counts[rows]
        fault = state_failed(counts, self._warnings[rows], self._qpos[rows])
        if raised is not None:
            fault |= raised
        self._warnings[rows] = counts
        failed = rules.failed(fault, pen)
        success = rules.succeeded(depth_mm(1e3 * self._tip_xpos[rows, 2]), failed)
        terminated, truncated = rules.end(steps, success, failed)
        self.penetration_um[rows] = pen
        self.physics_error[rows] = failed
        self.success[rows] = success
        self.terminated[rows] = terminated
        self.truncated[rows] = truncated
        self.reward[rows] = rules.reward(success)
        if success.any():
            won = self._all[rows][success]
            self.insertion_time_s[won] = rules.insertion_time_s(self.steps[won])
        self._observe(rows, k)

    def _observe(self, rows, k: int) -> None:
        obs, cols = self.observation, OBS_COLUMNS
        pose = np.empty((k, 6))
        pose[:, :3] = 1e3 * self._tip_xpos[rows]
        xmat = self._tip_xmat[rows]
        for j in range(k):
            pose[j, 3:] = rpy_deg(xmat[j])
        wrench = np.empty((k, 6))  # the load on the wrist: minus the sensor's reading
        np.negative(self._force[rows], out=wrench[:, :3])
        np.negative(self._torque[rows], out=wrench[:, 3:])
        if self.cell.active:
            self.cell.observe(rows, pose, wrench, xmat)
        obs[rows, cols["pose"]] = pose
        obs[rows, cols["wrench"]] = wrench
        obs[rows, cols["depth"].start] = depth_mm(pose[:, 2])
        obs[rows, cols["commanded_wrench"]] = self._commanded[rows]
        obs[rows, cols["penetration_um"].start] = self.penetration_um[rows]
        obs[rows, cols["physics_error"].start] = self.physics_error[rows]

    def _start_cell(self, rows, keys: np.ndarray) -> None:
        """Draw the cell's episode values and write the parts and the lag into the model."""
        cell = self.cell
        cell.start(rows, keys)
        fields = self._cell_fields
        if cell.varies["clearance_um"]:
            clearance = cell.episode_values(rows, "clearance_um")
            for name, values in self._variation.clearance_fields(clearance).items():
                fields[name][rows] = values
        if "geom_friction" in fields:
            fields["geom_friction"][rows, :, 0] = cell.episode_values(rows, "friction")[:, None]
        if "actuator_dynprm" in fields:
            lag = np.maximum(cell.episode_values(rows, "wrench_lag_s"), MIN_LAG_S)
            fields["actuator_dynprm"][rows[:, None] if isinstance(rows, np.ndarray) else rows,
                                      self._variation.wrench_ids, 0] = lag[:, None]

    @property
    def cell_values(self) -> np.ndarray:
        """Each simulation's episode values of the cell ``(n, len(EPISODE_FIELDS))``
        (:data:`~peg_torchrl.envs.cell.EPISODE_FIELDS`; zeros for an ideal cell)."""
        return self.cell.values

    # --- readings beyond the observation ------------------------------------------------------
    def contact_normal_force_n(self) -> np.ndarray:
        """Total normal force of each simulation's peg contacts after its last call, N ``(n,)``."""
        return normal_force_from_contacts_n(self._contacts)

    def time_s(self) -> np.ndarray:
        """Simulated time of each simulation's episode, s ``(n,)``."""
        return self.batch.bind("time").copy()

    def physics(self, i: int = 0) -> PegInHolePhysics:
        """Simulation ``i`` as a :class:`PegInHolePhysics`, for rendering and inspection:
        one object for every call, its ``MjData`` overwritten in place with simulation
        ``i``'s whole ``MjData`` now (writes to it do not reach the simulation)."""
        if not 0 <= i < self.n:
            raise ValueError(f"i={i!r} is invalid: expected a simulation in 0..{self.n - 1}")
        if self._physics is None:
            self._physics = PegInHolePhysics.from_xml_string(self._xml)
        self.batch.get_data(i, self._physics.data.ptr)
        return self._physics
