"""Settings of the hardware link and of the PC-side safety limits (the Hydra schema of
``env.link`` and ``env.safety``; see :mod:`peg_torchrl.conf_schema`).

Values are checked in ``__post_init__``: a bad value raises ``ValueError`` naming the
field, the value and what was expected, when the config is loaded. Units are in the names
(``_s``, ``_mm``, ``_n``, ``_nm``).
"""

from __future__ import annotations

import ipaddress
import math
from dataclasses import dataclass
from typing import Any, Optional

from peg_torchrl.bounds import bounded, require, validate


def check_port(name: str, port: Any, allow_zero: bool = False) -> None:
    low = 0 if allow_zero else 1
    require(isinstance(port, int) and not isinstance(port, bool) and low <= port <= 65535, name, port,
            f"a UDP port in {low}..65535")


def check_host(name: str, host: Any) -> None:
    """A literal IPv4 address: the link compares reply sources with it, so no names."""
    try:
        ipaddress.IPv4Address(host)
    except (ipaddress.AddressValueError, ValueError, TypeError):
        raise ValueError(f"{name}={host!r} is invalid: expected an IPv4 address such as "
                         "'127.0.0.1' or '192.168.255.1'") from None


#: The GP8's rated wrist load as a force: its maximum payload, 8 kg (YASKAWA MOTOMAN-GP8
#: specifications), times standard gravity 9.80665 m/s² = 78.45 N. No robot force maximum may
#: exceed it (``robot_max_force_n`` of the PC's limits and of the controller's).
GP8_RATED_FORCE_N = 78.45
#: The GP8's smallest allowable wrist moment (same specifications: R and B axes 17 N·m, T
#: axis 10 N·m): the bound of every robot torque maximum, whichever axis a torque loads.
GP8_RATED_TORQUE_NM = 10.0


#: The C controller's compile-time maxima (controller/include/peg/limits.h): no setting of a
#: CONFIGURE may exceed them (z_min may not be below its minimum). A test keeps both equal.
CONTROLLER_MAXIMA = {
    "max_force_n": GP8_RATED_FORCE_N, "max_torque_nm": GP8_RATED_TORQUE_NM,
    "max_force_rate_n_per_s": 5000.0, "max_torque_rate_nm_per_s": 100.0,
    "workspace_xy_mm": 50.0, "max_tilt_deg": 10.0, "workspace_z_min_mm": -30.0, "workspace_z_max_mm": 50.0,
    "max_measured_force_n": GP8_RATED_FORCE_N, "max_measured_torque_nm": GP8_RATED_TORQUE_NM,
}


def controller_limits_problem(values) -> Optional[tuple[str, str]]:
    """``(field, expected)`` for the first setting of a CONFIGURE (a mapping of
    :data:`~peg_torchrl.robot.protocol.CONFIG_FIELDS`) outside the controller's maxima, or
    ``None``: the rule the C core's ``peg_config_check`` applies."""
    m = CONTROLLER_MAXIMA
    for name in ("max_force_n", "max_torque_nm", "max_force_rate_n_per_s", "max_torque_rate_nm_per_s",
                 "workspace_xy_mm", "max_tilt_deg"):
        v = values[name]
        if not (math.isfinite(v) and 0 < v <= m[name]):
            return name, f"in (0, {m[name]:g}]"
    lo, hi = values["workspace_z_min_mm"], values["workspace_z_max_mm"]
    if not (math.isfinite(lo) and m["workspace_z_min_mm"] <= lo <= m["workspace_z_max_mm"]):
        return "workspace_z_min_mm", f"in [{m['workspace_z_min_mm']:g}, {m['workspace_z_max_mm']:g}]"
    if not (math.isfinite(hi) and lo < hi <= m["workspace_z_max_mm"]):
        return "workspace_z_max_mm", f"in ({lo:g}, {m['workspace_z_max_mm']:g}]"
    for name in ("max_measured_force_n", "max_measured_torque_nm"):
        v = values[name]
        if not (math.isfinite(v) and 0 < v <= m[name]):
            return name, f"in (0, {m[name]:g}]"
    return None


@dataclass
class ControllerLimits:
    """The controller's own limits, sent in a CONFIGURE after every START_LINK when
    ``configure`` is true (``docs/protocol.md``; ``false``: the controller keeps its
    compile-time settings). Forces N, torques N·m, rates per second, positions mm (hole
    frame), angles deg. The controller refuses values above its compile-time maxima
    (:data:`CONTROLLER_MAXIMA`); the PC then raises ``ControllerRefused`` naming the field.
    They are the backstop behind the PC's tighter :class:`SafetyConfig`."""

    configure: bool = False
    max_force_n: float = CONTROLLER_MAXIMA["max_force_n"]
    max_torque_nm: float = 5.0
    max_force_rate_n_per_s: float = CONTROLLER_MAXIMA["max_force_rate_n_per_s"]
    max_torque_rate_nm_per_s: float = CONTROLLER_MAXIMA["max_torque_rate_nm_per_s"]
    workspace_xy_mm: float = CONTROLLER_MAXIMA["workspace_xy_mm"]
    max_tilt_deg: float = CONTROLLER_MAXIMA["max_tilt_deg"]
    workspace_z_min_mm: float = CONTROLLER_MAXIMA["workspace_z_min_mm"]
    workspace_z_max_mm: float = CONTROLLER_MAXIMA["workspace_z_max_mm"]
    max_measured_force_n: float = CONTROLLER_MAXIMA["max_measured_force_n"]
    max_measured_torque_nm: float = CONTROLLER_MAXIMA["max_measured_torque_nm"]

    def values(self) -> dict:
        from peg_torchrl.robot.protocol import CONFIG_FIELDS

        return {name: float(getattr(self, name)) for name in CONFIG_FIELDS}


@dataclass
class LinkConfig:
    """The PC end of the UDP link (:class:`~peg_torchrl.robot.link.ControllerLink`).

    ``realtime``: send one command per control period on a monotonic-clock schedule
    (100 Hz; what a robot needs). ``False`` (lock-step) sends the next command as soon as
    the previous reply is in, for tests and fast emulation; the watchdog is the same.
    ``reply_timeout_s``: how long one command waits for its reply before it is sent again
    (``None``: 1.5 control periods: an answer may take up to the period, plus a margin).
    ``watchdog_periods``: control periods without a valid reply after which the link sends
    safe-stop and raises ``LinkLost`` (3 = 30 ms at 100 Hz). ``connect_timeout_s``: how long
    opening the link may wait for the controller; ``reset_timeout_s``: how long a move to the
    start pose may take.
    ``bind_host``/``bind_port``: local address of the PC's socket (port 0: any free port).
    ``reply_spin_s`` (real time only): poll the socket for the reply this long before
    sleeping in ``select`` — a sleeping process wakes up late, most of all on a virtual
    machine (loopback p99 round trip 0.76–0.82 ms polling vs 1.00–1.08 ms sleeping, side
    by side in ``docs/hardware.md``); it costs CPU up to the round trip each period.
    0 always sleeps.
    ``hold_periods`` (real time only): RUN commands go through the link's own thread, which
    keeps the 100 Hz schedule when the caller (the policy, the env's transforms) is late: it
    repeats the last RUN wrench for up to this many periods, then lets the controller's
    watchdog hold the robot. 0 (the default): the caller's step sends each command.
    ``thread_priority``: run that thread (only it) under ``SCHED_FIFO`` at this priority
    (Linux, needs CAP_SYS_NICE; a warning and the normal priority otherwise).
    ``auth_key_file``: a file holding the pre-shared key that authenticates every command
    (``docs/protocol.md``, "Authentication"; :mod:`peg_torchrl.robot.auth`), for a link that
    crosses a shared network; the controller must hold the same key. ``None``: commands
    are not authenticated (a link on its own cable).
    """

    bind_host: str = "127.0.0.1"
    bind_port: int = 0
    realtime: bool = True
    reply_timeout_s: float | None = bounded(None, gt=0, optional=True, unit="s",
                                            note="None: 1.5 control periods")
    watchdog_periods: int = bounded(3, ge=1, integer=True, unit="control periods")
    connect_timeout_s: float = bounded(1.0, gt=0, unit="s")
    reset_timeout_s: float = bounded(10.0, gt=0, unit="s")
    stop_repeats: int = bounded(3, ge=1, integer=True, note="copies of a safe-stop packet")
    rtt_window: int = bounded(100_000, ge=1, integer=True, unit="round-trip samples")
    reply_spin_s: float = bounded(0.002, ge=0, unit="s", note="0: no polling")
    auth_key_file: Optional[str] = None
    hold_periods: int = bounded(0, ge=0, le=50, integer=True, unit="control periods",
                                note="0: no hold-on thread")
    thread_priority: Optional[int] = bounded(None, ge=1, le=99, integer=True, optional=True,
                                             note="SCHED_FIFO priority of the link's thread")

    def __post_init__(self) -> None:
        check_host("link.bind_host", self.bind_host)
        check_port("link.bind_port", self.bind_port, allow_zero=True)
        validate(self, "link")


#: The largest yaw of a RESET target from the taught nominal orientation, deg (the C
#: controller's PEG_MAX_START_YAW_DEG; its roll and pitch are bounded by ``max_tilt_deg``).
MAX_START_YAW_DEG = 90.0


def outside_box(pose, xy_mm: float, z_min_mm: float, z_max_mm: float, prefix: str = "",
                tilt_deg: Optional[float] = None, yaw_deg: Optional[float] = None) -> Optional[str]:
    """Why a tip pose ``[x, y, z (mm), roll, pitch, yaw (deg)]`` lies outside the box x, y in
    ``±xy_mm``, z in [``z_min_mm``, ``z_max_mm``] (its settings named ``<prefix>workspace_*``),
    or ``None`` inside it; non-finite values are outside. With ``tilt_deg`` (``yaw_deg``), a
    roll or pitch beyond ``±tilt_deg`` (a yaw beyond ``±yaw_deg``) is outside too: the
    orientation bound of a RESET target. The PC's safety workspace and the controller's own
    guarded box both use it."""
    if len(pose) != 6 or not all(math.isfinite(v) for v in pose):
        return f"pose {list(pose)} is not 6 finite values"
    x, y, z, roll, pitch, yaw = pose
    if abs(x) > xy_mm or abs(y) > xy_mm:
        return f"x, y = ({x:g}, {y:g}) mm lie outside {prefix}workspace_xy_mm=±{xy_mm:g} mm"
    if not z_min_mm <= z <= z_max_mm:
        return (f"z = {z:g} mm lies outside [{prefix}workspace_z_min_mm={z_min_mm:g}, "
                f"{prefix}workspace_z_max_mm={z_max_mm:g}] mm")
    if tilt_deg is not None and (abs(roll) > tilt_deg or abs(pitch) > tilt_deg):
        return f"roll, pitch = ({roll:g}, {pitch:g}) deg lie outside {prefix}max_tilt_deg=±{tilt_deg:g} deg"
    if yaw_deg is not None and abs(yaw) > yaw_deg:
        return f"yaw = {yaw:g} deg lies outside ±{yaw_deg:g} deg of the taught orientation"
    return None


@dataclass
class SafetyConfig:
    """Limits the PC enforces before any command leaves
    (:class:`~peg_torchrl.robot.safety.SafetyFilter`).

    Commanded wrench, clamped per axis: downward force ``-Fz <= max_down_force_n``, upward
    ``Fz <= max_up_force_n``, lateral ``|Fx|, |Fy|`` and their norm ``<= max_lateral_force_n``,
    torques
    ``|Mx|, |My|, |Mz| <= max_torque_nm``; rate-limited per axis to
    ``max_force_rate_n_per_s`` and ``max_torque_rate_nm_per_s`` (from zero after a reset).
    Workspace: a box around the hole (tip x, y within ``±workspace_xy_mm``, z in
    [``workspace_z_min_mm``, ``workspace_z_max_mm``], hole frame): on its faces the force
    pushing further out is zeroed; more than ``workspace_stop_margin_mm`` outside it, safe-stop.
    Measured wrench: a force norm above ``max_measured_force_n`` or a torque norm above
    ``max_measured_torque_nm`` at the wrist triggers safe-stop, as does a tip tilted more than
    ``max_tilt_deg`` (roll or pitch). ``max_down_force_n`` may not exceed
    ``max_measured_force_n``. The controller's reply: a
    ``LIMIT_HIT``, or an applied wrench more than ``applied_force_tolerance_n`` /
    ``applied_torque_tolerance_nm`` from the sent one on an axis, triggers safe-stop.
    No limit may exceed the robot's configured maximum (``robot_max_force_n``,
    ``robot_max_torque_nm``), and those not the GP8's rated values
    (:data:`GP8_RATED_FORCE_N`, :data:`GP8_RATED_TORQUE_NM`): such a config is refused at load.
    """

    robot_max_force_n: float = bounded(GP8_RATED_FORCE_N, gt=0, le=GP8_RATED_FORCE_N, unit="N",
                                       note="the GP8's rated wrist load, 8 kg")
    robot_max_torque_nm: float = bounded(5.0, gt=0, le=GP8_RATED_TORQUE_NM, unit="N·m",
                                         note="the GP8's smallest allowable wrist moment")
    max_down_force_n: float = bounded(20.0, gt=0, unit="N")
    max_up_force_n: float = bounded(20.0, gt=0, unit="N")
    max_lateral_force_n: float = bounded(10.0, gt=0, unit="N")
    max_torque_nm: float = bounded(0.5, gt=0, unit="N·m")
    max_force_rate_n_per_s: float = bounded(2000.0, gt=0, unit="N/s")
    max_torque_rate_nm_per_s: float = bounded(50.0, gt=0, unit="N·m/s")
    workspace_xy_mm: float = bounded(5.0, gt=0, unit="mm")
    workspace_z_min_mm: float = bounded(-25.0, unit="mm")
    workspace_z_max_mm: float = bounded(20.0, unit="mm")
    workspace_stop_margin_mm: float = bounded(2.0, ge=0, unit="mm")
    max_measured_force_n: float = bounded(60.0, gt=0, unit="N")
    max_measured_torque_nm: float = bounded(3.0, gt=0, unit="N·m")
    max_tilt_deg: float = bounded(10.0, gt=0, le=90.0, unit="deg", note="|roll|, |pitch| of the tip")
    applied_force_tolerance_n: float = bounded(0.5, ge=0, unit="N", note="applied vs sent, per axis")
    applied_torque_tolerance_nm: float = bounded(0.05, ge=0, unit="N·m", note="applied vs sent, per axis")

    def __post_init__(self) -> None:
        validate(self, "safety")
        fmax, tmax = self.robot_max_force_n, self.robot_max_torque_nm
        for name, bound, robot in (
            ("max_down_force_n", fmax, "robot_max_force_n"), ("max_up_force_n", fmax, "robot_max_force_n"),
            ("max_lateral_force_n", fmax, "robot_max_force_n"),
            ("max_measured_force_n", fmax, "robot_max_force_n"),
            ("max_torque_nm", tmax, "robot_max_torque_nm"),
            ("max_measured_torque_nm", tmax, "robot_max_torque_nm"),
        ):
            value = getattr(self, name)
            require(value <= bound, f"safety.{name}", value,
                    f"in (0, {robot}={bound:g}]: a limit above the robot maximum is refused")
        require(self.max_down_force_n <= self.max_measured_force_n, "safety.max_down_force_n",
                self.max_down_force_n, f"<= safety.max_measured_force_n={self.max_measured_force_n:g} N "
                "(pushing at the limit must not trip the measured-force stop)")
        require(self.workspace_z_min_mm < self.workspace_z_max_mm, "safety.workspace_z_min_mm",
                self.workspace_z_min_mm, f"< workspace_z_max_mm={self.workspace_z_max_mm} mm")

    def pose_outside(self, pose) -> Optional[str]:
        """Why a tip pose ``[x, y, z (mm), roll, pitch, yaw (deg)]`` (hole frame) lies outside
        the workspace box, or ``None`` inside it (non-finite values are outside)."""
        return outside_box(pose, self.workspace_xy_mm, self.workspace_z_min_mm, self.workspace_z_max_mm,
                           "safety.")

    def check_start_distribution(self, xy_range_mm: float, height_mm: float,
                                 error: type[Exception] = ValueError) -> None:
        """Every start pose the task can draw (x, y within ``±xy_range_mm``, z at
        ``height_mm``) lies in the workspace box; else ``error`` names the start setting."""
        require(xy_range_mm <= self.workspace_xy_mm, "task.start.xy_range_mm", xy_range_mm,
                f"<= safety.workspace_xy_mm={self.workspace_xy_mm:g} mm (every RESET target inside the "
                "guarded box)", error)
        require(self.workspace_z_min_mm <= height_mm <= self.workspace_z_max_mm, "task.start.height_mm",
                height_mm, f"in [safety.workspace_z_min_mm={self.workspace_z_min_mm:g}, "
                f"safety.workspace_z_max_mm={self.workspace_z_max_mm:g}] mm (every RESET target inside the "
                "guarded box)", error)
