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

#: Clearance presets (hole width minus peg width), µm.
CLEARANCE_PRESETS_UM = (3.0, 6.0, 10.0, 25.0, 50.0, 100.0)
HOLE_SHAPES = ("square", "round")
ACTION_MODES = ("discrete", "wrench")


def _check(ok: bool, name: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ValueError(f"{name}={value!r} is invalid: expected {allowed}")


@dataclass
class GeometryConfig:
    """Peg and hole. The hole's top surface is z = 0, its axis the z axis.

    ``clearance_um`` is diametral: hole width minus peg width (6 µm = 3 µm per side).
    """

    peg_width_mm: float = 10.0
    peg_length_mm: float = 40.0
    clearance_um: float = 6.0
    hole_depth_mm: float = 20.0
    chamfer_mm: float = 1.0
    hole_shape: str = "square"
    round_segments: int = 24
    block_margin_mm: float = 15.0

    def __post_init__(self) -> None:
        _check(self.peg_width_mm > 0, "geometry.peg_width_mm", self.peg_width_mm, "> 0 mm")
        _check(self.peg_length_mm > 0, "geometry.peg_length_mm", self.peg_length_mm, "> 0 mm")
        _check(
            self.clearance_um > 0,
            "geometry.clearance_um",
            self.clearance_um,
            "> 0 µm (a hole narrower than or as wide as the peg cannot be entered)",
        )
        _check(
            self.clearance_um < 1000.0 * self.peg_width_mm,
            "geometry.clearance_um",
            self.clearance_um,
            f"< {1000.0 * self.peg_width_mm:g} µm (the peg width)",
        )
        _check(self.hole_depth_mm > 0, "geometry.hole_depth_mm", self.hole_depth_mm, "> 0 mm")
        _check(
            0.0 <= self.chamfer_mm < self.hole_depth_mm,
            "geometry.chamfer_mm",
            self.chamfer_mm,
            f"in [0, hole_depth_mm={self.hole_depth_mm}) mm",
        )
        _check(
            self.hole_shape in HOLE_SHAPES,
            "geometry.hole_shape",
            self.hole_shape,
            f"one of {HOLE_SHAPES}",
        )
        _check(
            isinstance(self.round_segments, int) and self.round_segments >= 8,
            "geometry.round_segments",
            self.round_segments,
            "an integer >= 8",
        )
        _check(self.block_margin_mm > 0, "geometry.block_margin_mm", self.block_margin_mm, "> 0 mm")

    @property
    def hole_width_mm(self) -> float:
        return self.peg_width_mm + 1e-3 * self.clearance_um


@dataclass
class ContactConfig:
    """Solver and contact settings that hold micrometre penetration.

    ``timeconst_s`` is the contact's solref time constant, kept fixed when the timestep
    changes (so halving ``timestep_s`` tests the integration, not a stiffer contact);
    ``None`` means twice the timestep (the stiffest MuJoCo allows with refsafe on).
    The default timestep (0.125 ms) is a quarter of the default time constant: at half
    the time constant (0.25 ms) plain-push jams are partly a discretisation artefact
    (success moves by tens of points when dt is halved, ``docs/fidelity.md``).
    """

    timestep_s: float = 0.000125
    timeconst_s: Optional[float] = 0.0005
    dampratio: float = 1.0
    solimp: list = field(default_factory=lambda: [0.999, 0.9999, 1e-6, 0.5, 2.0])
    friction: float = 0.06
    torsional_friction: float = 0.0
    impratio: float = 10.0
    solver_iterations: int = 20
    solver_tolerance: float = 1e-8
    integrator: str = "Euler"

    def __post_init__(self) -> None:
        _check(self.timestep_s > 0, "contact.timestep_s", self.timestep_s, "> 0 s")
        steps = 0.01 / self.timestep_s
        _check(
            abs(steps - round(steps)) < 1e-6,
            "contact.timestep_s",
            self.timestep_s,
            "a divisor of the 0.01 s control period (e.g. 0.00025, 0.000125)",
        )
        if self.timeconst_s is not None:
            _check(
                self.timeconst_s >= 2.0 * self.timestep_s * (1 - 1e-9),
                "contact.timeconst_s",
                self.timeconst_s,
                f">= 2 x timestep_s = {2 * self.timestep_s:g} s (MuJoCo's stability limit)",
            )
        _check(self.dampratio > 0, "contact.dampratio", self.dampratio, "> 0")
        _check(
            len(self.solimp) == 5 and 0 < self.solimp[0] <= self.solimp[1] < 1,
            "contact.solimp",
            list(self.solimp),
            "5 numbers [dmin, dmax, width, midpoint, power] with 0 < dmin <= dmax < 1",
        )
        _check(self.friction > 0, "contact.friction", self.friction, "> 0")
        _check(self.torsional_friction >= 0, "contact.torsional_friction", self.torsional_friction, ">= 0")
        _check(self.impratio >= 1, "contact.impratio", self.impratio, ">= 1")
        _check(self.solver_iterations >= 1, "contact.solver_iterations", self.solver_iterations, ">= 1")
        _check(self.solver_tolerance > 0, "contact.solver_tolerance", self.solver_tolerance, "> 0")
        _check(
            self.integrator in ("implicitfast", "implicit", "Euler"),
            "contact.integrator",
            self.integrator,
            "one of ('implicitfast', 'implicit', 'Euler')",
        )

    @property
    def effective_timeconst_s(self) -> float:
        return 2.0 * self.timestep_s if self.timeconst_s is None else self.timeconst_s


@dataclass
class ControllerConfig:
    """Transimpedance controller of the end effector, acting inside every physics substep.

    Lateral and rotational axes are spring-dampers toward the start pose (critically
    damped when the damping fields are ``None``); the z axis is force-controlled: no
    spring, a damper ``z_damping_ns_per_m`` so that a force F gives a speed F / damping.
    ``compliance_offset_mm`` places the rotation centre of the wrist compliance above the
    peg tip (30 mm: a compliant wrist, not a remote-centre device at the tip): a contact
    force at the tip then also tilts the peg, which is what makes a plain push jam.
    """

    lateral_stiffness_n_per_m: float = 1000.0
    lateral_damping_ns_per_m: Optional[float] = None
    rotational_stiffness_nm_per_rad: float = 1.0
    rotational_damping_nms_per_rad: Optional[float] = None
    z_damping_ns_per_m: float = 10.0 / 0.003
    compliance_offset_mm: float = 30.0
    translational_inertia_kg: float = 1.0
    rotational_inertia_kgm2: float = 2e-3

    def __post_init__(self) -> None:
        for name in (
            "lateral_stiffness_n_per_m",
            "rotational_stiffness_nm_per_rad",
            "z_damping_ns_per_m",
            "translational_inertia_kg",
            "rotational_inertia_kgm2",
        ):
            value = getattr(self, name)
            _check(value > 0, f"controller.{name}", value, "> 0")
        for name in ("lateral_damping_ns_per_m", "rotational_damping_nms_per_rad"):
            value = getattr(self, name)
            _check(value is None or value >= 0, f"controller.{name}", value, ">= 0 or None")
        _check(
            self.compliance_offset_mm >= 0,
            "controller.compliance_offset_mm",
            self.compliance_offset_mm,
            ">= 0 mm (measured up the peg axis from the tip)",
        )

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

    mode: str = "discrete"
    push_force_n: float = 10.0
    retract_force_n: float = 3.0
    wiggle_torque_std_nm: float = 0.04
    wiggle_timeconst_s: float = 0.2
    wiggle_yaw: bool = True
    max_force_n: float = 20.0
    max_torque_nm: float = 0.5

    def __post_init__(self) -> None:
        _check(self.mode in ACTION_MODES, "actions.mode", self.mode, f"one of {ACTION_MODES}")
        _check(self.push_force_n > 0, "actions.push_force_n", self.push_force_n, "> 0 N")
        _check(self.retract_force_n >= 0, "actions.retract_force_n", self.retract_force_n, ">= 0 N")
        _check(
            self.wiggle_torque_std_nm >= 0,
            "actions.wiggle_torque_std_nm",
            self.wiggle_torque_std_nm,
            ">= 0 N·m",
        )
        _check(self.wiggle_timeconst_s > 0, "actions.wiggle_timeconst_s", self.wiggle_timeconst_s, "> 0 s")
        _check(self.max_force_n > 0, "actions.max_force_n", self.max_force_n, "> 0 N")
        _check(self.max_torque_nm > 0, "actions.max_torque_nm", self.max_torque_nm, "> 0 N·m")


@dataclass
class StartConfig:
    """Start distribution: peg just above the hole, uniform errors in ± ranges."""

    xy_range_mm: float = 1.0
    tilt_range_deg: float = 2.0
    yaw_range_deg: float = 0.0
    height_mm: float = 1.0

    def __post_init__(self) -> None:
        _check(self.xy_range_mm >= 0, "start.xy_range_mm", self.xy_range_mm, ">= 0 mm")
        _check(
            0 <= self.tilt_range_deg < 90,
            "start.tilt_range_deg",
            self.tilt_range_deg,
            "in [0, 90) degrees",
        )
        _check(
            0 <= self.yaw_range_deg < 90,
            "start.yaw_range_deg",
            self.yaw_range_deg,
            "in [0, 90) degrees",
        )
        _check(self.height_mm > 0, "start.height_mm", self.height_mm, "> 0 mm above the hole")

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
    """Episode rules.

    Success: the tip is within ``success_tolerance_mm`` of the hole bottom; the episode
    then terminates (discount 0). It is truncated (discount 1) at ``time_limit_s`` or when
    the physics fails (non-finite state, solver warning, or wall penetration above
    ``max_penetration_um``), the latter flagged in the ``physics_error`` observation.
    Task reward per step: ``-time_cost_per_s * dt``, plus ``success_bonus`` on success.
    """

    time_limit_s: float = 30.0
    control_timestep_s: float = 0.01
    success_tolerance_mm: float = 0.5
    max_penetration_um: float = 20.0
    success_bonus: float = 10.0
    time_cost_per_s: float = 1.0

    def __post_init__(self) -> None:
        _check(self.time_limit_s > 0, "episode.time_limit_s", self.time_limit_s, "> 0 s")
        _check(
            self.control_timestep_s > 0,
            "episode.control_timestep_s",
            self.control_timestep_s,
            "> 0 s",
        )
        _check(
            self.success_tolerance_mm > 0,
            "episode.success_tolerance_mm",
            self.success_tolerance_mm,
            "> 0 mm",
        )
        _check(
            self.max_penetration_um > 0,
            "episode.max_penetration_um",
            self.max_penetration_um,
            "> 0 µm",
        )
        _check(self.time_cost_per_s >= 0, "episode.time_cost_per_s", self.time_cost_per_s, ">= 0")


@dataclass
class TaskConfig:
    """All parameters of the simulated task."""

    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    actions: ActionConfig = field(default_factory=ActionConfig)
    start: StartConfig = field(default_factory=StartConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            cls = _GROUPS[f.name]
            if isinstance(value, cls):
                continue
            if isinstance(value, dict) or hasattr(value, "items"):
                setattr(self, f.name, _build(cls, dict(value), f.name))
            else:
                raise ValueError(
                    f"{f.name}={value!r} is invalid: expected a {cls.__name__} or a mapping"
                )
        c, e = self.contact, self.episode
        steps = e.control_timestep_s / c.timestep_s
        _check(
            abs(steps - round(steps)) < 1e-6,
            "contact.timestep_s",
            c.timestep_s,
            f"a divisor of episode.control_timestep_s={e.control_timestep_s}",
        )
        _check(
            e.success_tolerance_mm < self.geometry.hole_depth_mm,
            "episode.success_tolerance_mm",
            e.success_tolerance_mm,
            f"< geometry.hole_depth_mm={self.geometry.hole_depth_mm}",
        )

    @classmethod
    def from_overrides(cls, base: Optional[TaskConfig] = None, **overrides: Any) -> TaskConfig:
        """Build from ``base`` (defaults if ``None``) with group mappings
        (``contact={"friction": 0.2}``) and/or unique field names (``friction=0.2``)."""
        groups: dict[str, dict] = (
            {name: {} for name in _GROUPS} if base is None else base.to_dict()
        )
        for key, value in overrides.items():
            if key == "start" and isinstance(value, str):
                if value not in START_PRESETS:
                    raise ValueError(
                        f"start={value!r} is invalid: expected a mapping or one of {sorted(START_PRESETS)}"
                    )
                value = START_PRESETS[value]
            if key in _GROUPS:
                if isinstance(value, _GROUPS[key]):
                    value = dataclasses.asdict(value)
                if not hasattr(value, "items"):
                    raise ValueError(f"{key}={value!r} is invalid: expected a mapping")
                groups[key].update(dict(value))
                continue
            owners = [g for g, c in _GROUPS.items() if key in _FIELDS[c]]
            if not owners:
                raise ValueError(
                    f"unknown task parameter {key!r}: expected a group "
                    f"{tuple(_GROUPS)} or one of their fields"
                )
            groups[owners[0]][key] = value
        return cls(**{name: _build(_GROUPS[name], kw, name) for name, kw in groups.items()})

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @property
    def n_substeps(self) -> int:
        return int(round(self.episode.control_timestep_s / self.contact.timestep_s))


#: Named start distributions: ``load(start="paper")``.
START_PRESETS = {
    "paper": StartConfig(xy_range_mm=1.0, tilt_range_deg=2.0),  # the paper's ±1 mm, ±2°
    "moderate": StartConfig(xy_range_mm=1.0, tilt_range_deg=1.0),
    "aligned": StartConfig(xy_range_mm=1.0, tilt_range_deg=0.0),
}

_GROUPS = {
    "geometry": GeometryConfig,
    "contact": ContactConfig,
    "controller": ControllerConfig,
    "actions": ActionConfig,
    "start": StartConfig,
    "episode": EpisodeConfig,
}
_FIELDS = {cls: {f.name for f in dataclasses.fields(cls)} for cls in _GROUPS.values()}


def _build(cls, kwargs: dict, group: str):
    unknown = set(kwargs) - _FIELDS[cls]
    if unknown:
        raise ValueError(
            f"unknown field(s) {sorted(unknown)} in {group}: expected some of {sorted(_FIELDS[cls])}"
        )
    kwargs = {k: (list(v) if k == "solimp" else v) for k, v in kwargs.items()}
    return cls(**kwargs)
