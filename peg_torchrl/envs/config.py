"""Parameters of the simulated peg-in-hole task, one dataclass per concern.

Every field carries its unit in its name (``_mm``, ``_um``, ``_deg``, ``_n``, ``_nm``,
``_s``). Values are validated in ``__post_init__`` so that a bad value raises
``ValueError`` at construction, never in the middle of an episode. The same dataclasses
are the Hydra schema of ``env=sim`` (see :mod:`peg_torchrl.conf_schema`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Optional

from peg_torchrl.bounds import bounded, from_mapping, require, validate
from peg_torchrl.envs.cell import RandomizeConfig, RobotModelConfig, robot_model

#: Clearance presets (hole width minus peg width), µm.
CLEARANCE_PRESETS_UM = (3.0, 6.0, 10.0, 25.0, 50.0, 100.0)
HOLE_SHAPES = ("square", "round")
ACTION_MODES = ("discrete", "wrench")
INTEGRATORS = ("implicitfast", "implicit", "Euler")


@dataclass
class GeometryConfig:
    """Peg and hole. The hole's top surface is z = 0, its axis the z axis.

    ``clearance_um`` is diametral: hole width minus peg width (6 µm = 3 µm per side).
    """

    peg_width_mm: float = bounded(10.0, gt=0, unit="mm")
    peg_length_mm: float = bounded(40.0, gt=0, unit="mm")
    clearance_um: float = bounded(6.0, gt=0, unit="µm",
                                  note="a hole narrower than or as wide as the peg cannot be entered")
    hole_depth_mm: float = bounded(20.0, gt=0, unit="mm")
    chamfer_mm: float = bounded(1.0, ge=0, unit="mm")
    hole_shape: str = bounded("square", choices=HOLE_SHAPES)
    round_segments: int = bounded(24, ge=8, integer=True)
    block_margin_mm: float = bounded(15.0, gt=0, unit="mm")

    def __post_init__(self) -> None:
        validate(self, "geometry")
        require(self.clearance_um < 1000.0 * self.peg_width_mm, "geometry.clearance_um", self.clearance_um,
                f"< {1000.0 * self.peg_width_mm:g} µm (the peg width)")
        require(self.chamfer_mm < self.hole_depth_mm, "geometry.chamfer_mm", self.chamfer_mm,
                f"in [0, hole_depth_mm={self.hole_depth_mm}) mm")

    @property
    def hole_width_mm(self) -> float:
        return self.peg_width_mm + 1e-3 * self.clearance_um

    @property
    def block_half_width_mm(self) -> float:
        """Half the width of the simulated block the hole is cut in, mm: the bore, the
        chamfer and ``block_margin_mm`` beside it (:mod:`peg_torchrl.envs.model`)."""
        return 0.5 * self.hole_width_mm + self.chamfer_mm + self.block_margin_mm

    @property
    def max_start_offset_mm(self) -> float:
        """The largest ``start.xy_range_mm`` of the simulated task, mm (whole micrometres,
        rounded down): every start, x and y each within the range, holds the upright peg
        wholly over the block's top face (a round peg's farthest start is a corner, √2 times
        the range out). Beyond it the model has no surface to land on."""
        reach = self.block_half_width_mm - 0.5 * self.peg_width_mm
        if self.hole_shape == "round":
            reach /= math.sqrt(2.0)
        return math.floor(1000.0 * reach + 1e-6) / 1000.0


@dataclass
class ContactConfig:
    """Solver and contact settings that hold micrometre penetration (simulator only).

    ``timeconst_s`` is the contact's solref time constant, kept fixed when the timestep
    changes (so halving ``timestep_s`` tests the integration, not a stiffer contact);
    ``None`` means twice the timestep (the stiffest MuJoCo allows with refsafe on).
    The default timestep (0.125 ms) is a quarter of the default time constant: at half
    the time constant (0.25 ms) plain-push jams are partly a discretisation artefact
    (``docs/fidelity.md``).
    """

    timestep_s: float = bounded(0.000125, gt=0, unit="s")
    timeconst_s: Optional[float] = bounded(0.0005, gt=0, optional=True, unit="s")
    dampratio: float = bounded(1.0, gt=0)
    solimp: list = field(default_factory=lambda: [0.999, 0.9999, 1e-6, 0.5, 2.0])
    friction: float = bounded(0.06, gt=0)
    torsional_friction: float = bounded(0.0, ge=0)
    impratio: float = bounded(10.0, ge=1)
    solver_iterations: int = bounded(20, ge=1, integer=True)
    solver_tolerance: float = bounded(1e-8, gt=0)
    integrator: str = bounded("Euler", choices=INTEGRATORS)

    def __post_init__(self) -> None:
        validate(self, "contact")
        require(len(self.solimp) == 5 and 0 < self.solimp[0] <= self.solimp[1] < 1, "contact.solimp",
                list(self.solimp), "5 numbers [dmin, dmax, width, midpoint, power] with 0 < dmin <= dmax < 1")

    @property
    def effective_timeconst_s(self) -> float:
        return 2.0 * self.timestep_s if self.timeconst_s is None else self.timeconst_s


@dataclass
class ControllerConfig:
    """Transimpedance controller of the end effector, acting inside every physics substep
    (simulator only: on the robot the YRC1000's own force control plays this part).

    Lateral and rotational axes are spring-dampers toward the start pose (critically
    damped when the damping fields are ``None``); the z axis is force-controlled: no
    spring, a damper ``z_damping_ns_per_m`` so that a force F gives a speed F / damping.
    ``compliance_offset_mm`` places the rotation centre of the wrist compliance above the
    peg tip (30 mm: a compliant wrist, not a remote-centre device at the tip): a contact
    force at the tip then also tilts the peg, which is what makes a plain push jam.
    """

    lateral_stiffness_n_per_m: float = bounded(1000.0, gt=0, unit="N/m")
    lateral_damping_ns_per_m: Optional[float] = bounded(None, ge=0, optional=True, unit="N·s/m")
    rotational_stiffness_nm_per_rad: float = bounded(1.0, gt=0, unit="N·m/rad")
    rotational_damping_nms_per_rad: Optional[float] = bounded(None, ge=0, optional=True, unit="N·m·s/rad")
    z_damping_ns_per_m: float = bounded(10.0 / 0.003, gt=0, unit="N·s/m")
    compliance_offset_mm: float = bounded(30.0, ge=0, unit="mm", note="measured up the peg axis from the tip")
    translational_inertia_kg: float = bounded(1.0, gt=0, unit="kg")
    rotational_inertia_kgm2: float = bounded(2e-3, gt=0, unit="kg·m²")

    def __post_init__(self) -> None:
        validate(self, "controller")

    @property
    def lateral_damping(self) -> float:
        if self.lateral_damping_ns_per_m is not None:
            return self.lateral_damping_ns_per_m
        return 2.0 * math.sqrt(self.lateral_stiffness_n_per_m * self.translational_inertia_kg)

    @property
    def rotational_damping(self) -> float:
        if self.rotational_damping_nms_per_rad is not None:
            return self.rotational_damping_nms_per_rad
        return 2.0 * math.sqrt(self.rotational_stiffness_nm_per_rad * self.rotational_inertia_kgm2)


@dataclass
class ActionConfig:
    """The paper's 4 actions as commanded wrenches.

    0: push + wiggle, 1: push, 2: wiggle without push, 3: neither. "Push" commands
    ``push_force_n`` downward; without it the wrist backs off with ``retract_force_n``
    upward. "Wiggle" adds roll/pitch/yaw torques from an Ornstein-Uhlenbeck process
    (std ``wiggle_torque_std_nm``, time constant ``wiggle_timeconst_s``) drawn every
    step from the task's seeded RNG. ``mode="wrench"`` instead takes a continuous
    6-vector [Fx, Fy, Fz (N), Mx, My, Mz (N·m)] bounded by the ``max_*`` fields.
    """

    mode: str = bounded("discrete", choices=ACTION_MODES)
    push_force_n: float = bounded(10.0, gt=0, unit="N")
    retract_force_n: float = bounded(3.0, ge=0, unit="N")
    wiggle_torque_std_nm: float = bounded(0.04, ge=0, unit="N·m")
    wiggle_timeconst_s: float = bounded(0.2, gt=0, unit="s")
    wiggle_yaw: bool = True
    max_force_n: float = bounded(20.0, gt=0, unit="N")
    max_torque_nm: float = bounded(0.5, gt=0, unit="N·m")

    def __post_init__(self) -> None:
        validate(self, "actions")


@dataclass
class StartConfig:
    """Start distribution: peg just above the hole, uniform errors in ± ranges."""

    xy_range_mm: float = bounded(1.0, ge=0, unit="mm")
    tilt_range_deg: float = bounded(2.0, ge=0, lt=90, unit="degrees")
    yaw_range_deg: float = bounded(0.0, ge=0, lt=90, unit="degrees")
    height_mm: float = bounded(1.0, gt=0, unit="mm above the hole")

    def __post_init__(self) -> None:
        validate(self, "start")

    def draw(self, random) -> list:
        """A start pose [x, y, z (mm), roll, pitch, yaw (deg)] of the tip from ``random``
        (a ``numpy.random.RandomState``): uniform x, y, roll, pitch (and yaw when its range
        is > 0) at ``height_mm``. The simulated task and the hardware env draw the same way,
        so a seed gives the same start in both."""
        x, y = random.uniform(-self.xy_range_mm, self.xy_range_mm, size=2)
        roll, pitch = random.uniform(-self.tilt_range_deg, self.tilt_range_deg, size=2)
        yaw = random.uniform(-self.yaw_range_deg, self.yaw_range_deg) if self.yaw_range_deg > 0 else 0.0
        return [float(x), float(y), float(self.height_mm), float(roll), float(pitch), float(yaw)]


@dataclass
class EpisodeConfig:
    """Episode rules (applied by :class:`~peg_torchrl.envs.contract.EpisodeRules`).

    Success: the tip is within ``success_tolerance_mm`` of the hole bottom; the episode
    then terminates (discount 0). It is truncated (discount 1) at ``time_limit_s`` or when
    the physics fails (non-finite state, solver warning, or wall penetration above
    ``max_penetration_um``; on the robot: a controller fault or a PC safety stop), the
    latter flagged in the ``physics_error`` observation.
    Task reward per step: ``-time_cost_per_s * dt``, plus ``success_bonus`` on success.
    """

    time_limit_s: float = bounded(30.0, gt=0, unit="s")
    control_timestep_s: float = bounded(0.01, gt=0, unit="s")
    success_tolerance_mm: float = bounded(0.5, gt=0, unit="mm")
    max_penetration_um: float = bounded(20.0, gt=0, unit="µm")
    success_bonus: float = bounded(10.0)
    time_cost_per_s: float = bounded(1.0, ge=0)

    def __post_init__(self) -> None:
        validate(self, "episode")

    @property
    def max_steps(self) -> int:
        """Control steps in the time limit (``time_limit_s / control_timestep_s``, at least 1)."""
        # 1e-9: 2.5 s / 0.01 s is 250 steps, not 251 for a rounding error in the division
        return max(1, math.ceil(self.time_limit_s / self.control_timestep_s - 1e-9))


class _GroupedConfig:
    """Construction from group mappings and unique field names (``from_overrides``)."""

    @classmethod
    def groups(cls) -> dict[str, type]:
        """Group name -> its dataclass, in field order."""
        return {f.name: f.default_factory for f in dataclasses.fields(cls)}

    def _build_groups(self) -> None:
        for name, group_cls in self.groups().items():
            value = getattr(self, name)
            if isinstance(value, group_cls):
                continue
            setattr(self, name, _build(group_cls, value, name))

    @classmethod
    def from_overrides(cls, base=None, **overrides: Any):
        """Build from ``base`` (defaults if ``None``; a config of this class or of the task
        contract) with group mappings (``start={"tilt_range_deg": 1.0}``) and/or unique
        field names (``tilt_range_deg=1.0``)."""
        groups_cls = cls.groups()
        groups: dict[str, dict] = {name: {} for name in groups_cls}
        if base is not None:
            groups.update({k: v for k, v in base.to_dict().items() if k in groups_cls})
        for key, value in overrides.items():
            if key == "start" and isinstance(value, str):
                if value not in START_PRESETS:
                    raise ValueError(
                        f"start={value!r} is invalid: expected a mapping or one of {sorted(START_PRESETS)}")
                value = START_PRESETS[value]
            if key == "robot" and isinstance(value, str):
                value = robot_model(value)
            if key in groups_cls:
                if isinstance(value, groups_cls[key]):
                    value = dataclasses.asdict(value)
                if not hasattr(value, "items"):
                    raise ValueError(f"{key}={value!r} is invalid: expected a mapping")
                groups[key].update(dict(value))
                continue
            owners = [g for g, c in groups_cls.items() if key in _field_names(c)]
            if not owners:
                raise ValueError(_unknown_parameter(cls, key))
            groups[owners[0]][key] = value
        return cls(**{name: _build(groups_cls[name], kw, name) for name, kw in groups.items()})

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class TaskConfig(_GroupedConfig):
    """The task contract: what the peg-in-hole task is, in simulation and on the robot.

    The parts and their tolerances (``geometry``), the action semantics (``actions``:
    forces and wiggle), the start distribution (``start``) and the episode rules and
    limits (``episode``). ``env=hardware`` takes this; the simulator adds how MuJoCo
    realises it (:class:`SimTaskConfig`).
    """

    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    actions: ActionConfig = field(default_factory=ActionConfig)
    start: StartConfig = field(default_factory=StartConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)

    def __post_init__(self) -> None:
        self._build_groups()
        e, g = self.episode, self.geometry
        require(e.success_tolerance_mm < g.hole_depth_mm, "episode.success_tolerance_mm",
                e.success_tolerance_mm, f"< geometry.hole_depth_mm={g.hole_depth_mm}")
        require(e.time_limit_s >= e.control_timestep_s, "episode.time_limit_s", e.time_limit_s,
                f">= episode.control_timestep_s={e.control_timestep_s} s (at least one control step)")

    def task(self) -> TaskConfig:
        """The task contract alone (a plain :class:`TaskConfig`)."""
        return TaskConfig(**{name: getattr(self, name) for name in TaskConfig.groups()})


@dataclass
class SimTaskConfig(TaskConfig):
    """The task as MuJoCo simulates it: the :class:`TaskConfig` contract plus the simulator
    (``contact``: timestep, contact and solver settings; ``controller``: the simulated
    transimpedance controller's gains and the wrist's inertia; ``robot``: the non-ideal cell,
    :class:`~peg_torchrl.envs.cell.RobotModelConfig`, ideal by default; ``randomize``: its
    domain randomisation, :class:`~peg_torchrl.envs.cell.RandomizeConfig`). What ``env=sim``,
    :func:`~peg_torchrl.envs.load` and the controller emulator take."""

    contact: ContactConfig = field(default_factory=ContactConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    robot: RobotModelConfig = field(default_factory=RobotModelConfig)
    randomize: RandomizeConfig = field(default_factory=RandomizeConfig)

    def __post_init__(self) -> None:
        if isinstance(self.robot, str):
            self.robot = robot_model(self.robot)
        super().__post_init__()
        width_um = 1000.0 * self.geometry.peg_width_mm
        for name, r in (("robot.clearance_range_um", self.robot.clearance_range_um),
                        ("randomize.clearance_um", self.randomize.clearance_um)):
            if r is not None:
                require(r[1] < width_um, name, r, f"[low, high] below {width_um:g} µm (the peg width)")
        c, e = self.contact, self.episode
        limit = self.geometry.max_start_offset_mm
        require(self.start.xy_range_mm <= limit, "start.xy_range_mm", self.start.xy_range_mm,
                f"in [0, {limit:g}] mm (every start holds the peg over the simulated block's top face, "
                f"geometry.block_margin_mm={self.geometry.block_margin_mm:g} mm beyond the chamfer)")
        latest = e.max_steps - 1  # a command is applied within its episode
        require(self.robot.latency_periods <= latest, "robot.latency_periods", self.robot.latency_periods,
                f"an integer in 0..{latest} control periods (fewer than the episode's {e.max_steps}, "
                "episode.time_limit_s / episode.control_timestep_s: a later command is never applied)")
        ranged = self.randomize.latency_periods
        if ranged is not None:
            require(ranged[1] <= latest, "randomize.latency_periods", ranged,
                    f"[low, high] with high <= {latest} control periods (fewer than the episode's "
                    f"{e.max_steps}: a later command is never applied)")
        steps = e.control_timestep_s / c.timestep_s
        require(abs(steps - round(steps)) < 1e-6, "contact.timestep_s", c.timestep_s,
                f"a divisor of episode.control_timestep_s={e.control_timestep_s} (e.g. 0.00025, 0.000125)")
        if c.timeconst_s is not None:
            require(c.timeconst_s >= 2.0 * c.timestep_s * (1 - 1e-9), "contact.timeconst_s", c.timeconst_s,
                    f">= 2 x timestep_s = {2 * c.timestep_s:g} s (MuJoCo's stability limit)")

    @property
    def n_substeps(self) -> int:
        return int(round(self.episode.control_timestep_s / self.contact.timestep_s))


#: Groups of the simulator only (not part of the task contract).
SIMULATOR_GROUPS = tuple(g for g in SimTaskConfig.groups() if g not in TaskConfig.groups())

#: Named start distributions: ``load(start="paper")``.
START_PRESETS = {
    "paper": StartConfig(xy_range_mm=1.0, tilt_range_deg=2.0),  # the paper's ±1 mm, ±2°
    "moderate": StartConfig(xy_range_mm=1.0, tilt_range_deg=1.0),
    "aligned": StartConfig(xy_range_mm=1.0, tilt_range_deg=0.0),
}


def _field_names(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def _unknown_parameter(cls, key: str) -> str:
    for group in SIMULATOR_GROUPS:
        if key == group or key in _field_names(SimTaskConfig.groups()[group]):
            where = group if key == group else f"{group}.{key}"
            return (f"{key!r} is a simulator setting ({where}), not part of the task contract "
                    f"{cls.__name__}: pass it to the simulated task (SimTaskConfig, env=sim)")
    return f"unknown task parameter {key!r}: expected a group {tuple(cls.groups())} or one of their fields"


def _build(cls, value, group: str):
    if hasattr(value, "items") and "solimp" in value:
        value = {**dict(value), "solimp": list(value["solimp"])}
    return from_mapping(cls, value, group)
