"""The peg-in-hole ``control.Task`` and ``load``, in the style of ``dm_control.suite``."""

from __future__ import annotations

import collections
from typing import Any, Optional

import numpy as np
from dm_control.rl import control
from dm_control.suite import base

from peg_torchrl.envs.actions import WrenchMapping
from peg_torchrl.envs.cell import CellModel, draw_episode_keys
from peg_torchrl.envs.config import SimTaskConfig
from peg_torchrl.envs.contract import EpisodeRules, raw_observation
from peg_torchrl.envs.model import MIN_LAG_S, MM, ModelVariation, build_mjcf
from peg_torchrl.envs.physics import PegInHolePhysics


def make_physics(config: SimTaskConfig) -> PegInHolePhysics:
    """Compile the MJCF of ``config`` into a :class:`PegInHolePhysics`."""
    return PegInHolePhysics.from_xml_string(build_mjcf(config).to_xml_string())


class PegInsertion(base.Task):
    """Insert the peg to the bottom of the hole, starting just above it.

    Observations (float64 arrays): ``pose`` [x, y, z (mm), roll, pitch, yaw (deg)] of the
    tip in the hole frame; ``wrench`` [Fx, Fy, Fz (N), Mx, My, Mz (N·m)] at the wrist
    sensor; ``depth`` insertion depth (mm); ``commanded_wrench`` the wrench commanded
    during the last step; ``penetration_um`` the deepest contact penetration (µm);
    ``physics_error`` 1.0 when the physics failed (the episode then ends, truncated).

    After an episode, :attr:`insertion_time_s` is the time to success (``None`` if none).
    With a non-ideal cell (``config.robot``, ``config.randomize``), :attr:`cell` applies it
    (:class:`~peg_torchrl.envs.cell.CellModel`): the pose and wrench are then readings, the
    commanded wrench what was commanded, success judged on the true depth.
    """

    def __init__(self, config: SimTaskConfig, random=None):
        self.config = config
        self.rules = EpisodeRules(config)
        self.wrench_mapping = WrenchMapping(config.actions, config.episode.control_timestep_s)
        self.success = False
        self.physics_error = False
        self.terminated = False
        self.truncated = False
        self.penetration_um = 0.0
        self.insertion_time_s: Optional[float] = None
        self.start_pose: Optional[np.ndarray] = None
        self._steps = 0
        self.cell = CellModel(config.robot, config.randomize, 1, config.episode.control_timestep_s,
                              config.geometry.clearance_um, config.contact.friction)
        self._commanded = np.zeros(6)
        self._variation: Optional[ModelVariation] = None
        super().__init__(random=random)

    # --- episode ----------------------------------------------------------------------
    def initialize_episode(self, physics: PegInHolePhysics) -> None:
        rnd = self.random
        pose = self.config.start.draw(rnd)
        self.wrench_mapping.reset(rnd)
        key = draw_episode_keys([rnd])[0] if self.cell.active else None
        self.start_episode(physics, pose, cell_key=key)

    def start_cell(self, physics: PegInHolePhysics, key) -> None:
        """Draw the cell's values of an episode keyed ``key`` and write its parts and lag into
        ``physics``' model (:meth:`start_episode` does it with a ``cell_key``)."""
        cell = self.cell
        cell.start(slice(None), np.array([key], dtype=np.uint64))
        model = physics.model.ptr
        if self._variation is None:
            self._variation = ModelVariation(self.config, model, clearance=cell.varies["clearance_um"])
        if cell.varies["clearance_um"]:
            clearance = cell.episode_values(0, "clearance_um")
            for name, values in self._variation.clearance_fields(clearance).items():
                getattr(model, name)[:] = values[0]
        if cell.varies["friction"]:
            model.geom_friction[:, 0] = cell.episode_values(0, "friction")
        if cell.lags:
            model.actuator_dynprm[self._variation.wrench_ids, 0] = max(cell.episode_values(0, "wrench_lag_s"),
                                                                       MIN_LAG_S)

    def start_episode(self, physics: PegInHolePhysics, start_pose, cell_key=None) -> None:
        """Place the peg at ``start_pose`` [x, y, z (mm), roll, pitch, yaw (deg)] of the tip,
        at rest, springs centred there, no commanded wrench; clear the episode state. The
        wiggle state is not touched. A non-ideal cell starts the episode keyed ``cell_key``
        first (the start pose is then in the estimated hole frame)."""
        if self.cell.active:
            if cell_key is None:
                raise ValueError("a non-ideal cell's episode needs a cell_key "
                                 "(the task draws one per episode)")
            self.start_cell(physics, cell_key)
            start_pose = self.cell.true_start(slice(None), np.asarray(start_pose, dtype=np.float64)[None])[0]
        x, y, z, roll, pitch, yaw = (float(v) for v in start_pose)
        target_tip = np.array([x, y, z]) * MM
        q = np.concatenate([target_tip, np.radians([roll, pitch, yaw])])
        # With the rotation centre above the tip, a tilt moves the tip: correct once.
        for _ in range(2):
            physics.set_joint_positions(q)
            physics.forward()
            q[:3] += target_tip - physics.tip_position_mm() * MM
        physics.set_joint_positions(q)
        physics.data.ptr.qvel[:] = 0.0
        physics.set_impedance_target(q)
        physics.set_wrench_command(np.zeros(6))
        self._commanded = np.zeros(6)
        physics.forward()
        physics.reset_failure_monitor()
        self.start_pose = physics.peg_pose()
        self.success = False
        self.physics_error = False
        self.terminated = False
        self.truncated = False
        self.penetration_um = 0.0
        self.insertion_time_s = None
        self._steps = 0

    def before_step(self, action, physics: PegInHolePhysics) -> None:
        self.apply_command(physics, self.wrench_mapping(action, self.random))

    def apply_command(self, physics: PegInHolePhysics, wrench) -> None:
        """Command ``wrench`` [Fx, Fy, Fz (N), Mx, My, Mz (N·m)] for the next control period,
        through the cell's controller when it is not ideal."""
        self._commanded = np.array(wrench, dtype=np.float64)
        if self.cell.active:
            wrench = self.cell.command(slice(None), self._commanded[None])[0]
        physics.set_wrench_command(wrench)

    def readings(self, physics: PegInHolePhysics) -> tuple[np.ndarray, np.ndarray]:
        """The pose [mm, deg] and wrench [N, N·m] as the cell reads them now (the true ones
        for an ideal cell). Each call is one reading of the sensors."""
        pose, wrench = physics.peg_pose(), physics.wrist_wrench()
        if self.cell.active:
            pose, wrench = pose[None], wrench[None]
            self.cell.observe(slice(None), pose, wrench, physics.tip_rotation()[None])
            pose, wrench = pose[0], wrench[0]
        return pose, wrench

    def after_step(self, physics: PegInHolePhysics) -> None:
        rules = self.rules
        self._steps += 1
        self.penetration_um = physics.max_penetration_um()
        self.physics_error = bool(rules.failed(physics.solver_failed(), self.penetration_um))
        self.success = bool(rules.succeeded(physics.insertion_depth_mm(), self.physics_error))
        terminated, truncated = rules.end(self._steps, self.success, self.physics_error)
        self.terminated, self.truncated = bool(terminated), bool(truncated)
        if self.success:
            self.insertion_time_s = rules.insertion_time_s(self._steps)

    # --- dm_control interface ---------------------------------------------------------
    def action_spec(self, physics):
        return self.wrench_mapping.action_spec()

    def get_observation(self, physics: PegInHolePhysics) -> collections.OrderedDict:
        pose, wrench = self.readings(physics)
        return raw_observation(pose, wrench, self._commanded, self.penetration_um, self.physics_error)

    def get_reward(self, physics) -> float:
        return float(self.rules.reward(self.success))

    def get_termination(self, physics) -> Optional[float]:
        """dm_control's discount at the episode's end: 0 terminated, 1 truncated (the time
        limit is the contract's, :meth:`EpisodeRules.end`)."""
        if self.terminated:
            return 0.0
        if self.truncated:
            return 1.0
        return None

def load(
    clearance_um: Optional[float] = None,
    seed: Optional[int] = None,
    *,
    config: Optional[SimTaskConfig] = None,
    environment_kwargs: Optional[dict] = None,
    **overrides: Any,
) -> control.Environment:
    """Return the peg-in-hole task as a ``dm_control`` ``control.Environment``.

    Args:
        clearance_um: hole width minus peg width, µm (presets 3, 6, 10, 25, 50, 100);
            ``None`` keeps the config's value (6 µm by default).
        seed: seed of the task's RNG (start poses and wiggle torques).
        config: a full :class:`SimTaskConfig`; ``overrides`` are applied on top of it.
        environment_kwargs: extra arguments of ``control.Environment``.
        **overrides: group mappings (``contact={"friction": 0.2}``) or unique field names
            (``friction=0.2``, ``tilt_range_deg=1.0``) of :class:`SimTaskConfig`.

    Example:
        >>> env = load(clearance_um=50.0, seed=0)
        >>> ts = env.reset()
        >>> ts.observation["pose"].shape
        (6,)
    """
    if clearance_um is not None:
        overrides["clearance_um"] = clearance_um
    config = SimTaskConfig.from_overrides(base=config, **overrides)
    physics = make_physics(config)
    task = PegInsertion(config, random=seed)
    # legacy_step=False: one mj_step(n) per control step. Observations (poses, contacts,
    # the acceleration-stage force/torque sensor) then all come from the last substep's
    # forward pass; the legacy mode's trailing mj_step1 would zero the F/T reading.
    kwargs = dict(legacy_step=False)
    kwargs.update(environment_kwargs or {})
    # No dm_control time limit: the task ends the episode at the contract's limit.
    return control.Environment(physics, task, control_timestep=config.episode.control_timestep_s, **kwargs)
