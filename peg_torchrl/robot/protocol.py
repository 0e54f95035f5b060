"""The YRC1000 UDP protocol: fixed-size little-endian packets (spec: ``docs/protocol.md``).

Two packet types share a 24-byte header (magic ``b"PEGH"``, version, type, total length,
sequence number, echoed sequence number, send timestamp) and end in a CRC32
(``zlib.crc32`` of every byte before it):

- :class:`Command` (PC → controller, 132 bytes; 148 with the optional authentication tag of
  :mod:`peg_torchrl.robot.auth`): a mode, the target wrench
  [Fx, Fy, Fz (N), Mx, My, Mz (N·m)] and, for ``RESET``, the start pose
  [x, y, z (mm), roll, pitch, yaw (deg)] of the peg tip in the hole frame.
- :class:`State` (controller → PC, 212 bytes): the controller state and status flags,
  its control period, the session number, the peg pose, the measured and the applied
  wrench, and the echo of the command it answers (sequence number and timestamp, so the PC
  gets the round trip).

:func:`decode` never raises anything but :class:`PacketError`, whose ``reason`` names the
check that failed (``short``, ``magic``, ``version``, ``type``, ``length``, ``crc``,
``value``): receivers drop such packets and count them by reason.

This module imports only the standard library.
"""

from __future__ import annotations

import enum
import math
import struct
import zlib
from dataclasses import dataclass
from typing import Optional

from peg_torchrl.robot.auth import SIGNED_SIZE, TAG_SIZE, command_tag

MAGIC = b"PEGH"
VERSION = 1

#: Header: magic, version u8, type u8, length u16, seq u32, echo_seq u32, t_send_ns u64.
HEADER = struct.Struct("<4sBBHIIQ")
#: Command body: mode u8, flags u8, 2 reserved bytes, reserved u32, wrench 6 f64, start pose 6 f64.
COMMAND_BODY = struct.Struct("<BB2xI6d6d")
#: State body: t_echo_ns u64, state u8, detail u8, 2 reserved, status u32, period_us u32, session u32,
#: time_ns u64, pose 6 f64, measured wrench 6 f64, applied wrench 6 f64, penetration_um f64.
STATE_BODY = struct.Struct("<QBB2xIIIQ6d6d6dd")
CRC = struct.Struct("<I")

COMMAND_SIZE = HEADER.size + COMMAND_BODY.size + CRC.size
#: An authenticated command: the tag (:mod:`peg_torchrl.robot.auth`) between the body and the CRC.
COMMAND_AUTH_SIZE = COMMAND_SIZE + TAG_SIZE
#: Command flags (byte 25): the command carries an authentication tag.
FLAG_AUTH = 1
assert HEADER.size + COMMAND_BODY.size == SIGNED_SIZE
STATE_SIZE = HEADER.size + STATE_BODY.size + CRC.size
MAX_SEQ = 2**32 - 1
#: Datagrams a receive loop reads before it looks at its deadline again: a flood of junk
#: (from any local sender) cannot keep either end's watchdog from firing on time.
RECEIVE_BUDGET = 32


def next_seq(seq: int) -> int:
    """The sequence number after ``seq``: 1, 2, ..., 2³² − 1, then 1 again (0 is never sent)."""
    return 1 if seq >= MAX_SEQ else seq + 1


def seq_newer(seq: int, last: int) -> bool:
    """Whether ``seq`` comes after ``last`` in serial-number arithmetic (RFC 1982 on u32):
    ``(seq - last) mod 2³²`` in 1 .. 2³¹ − 1, so that the wrap 2³² − 1 → 1 continues the
    sequence; ``last < 0`` (nothing accepted yet) accepts any ``seq``.

    >>> seq_newer(5, 4), seq_newer(4, 5), seq_newer(1, MAX_SEQ), seq_newer(MAX_SEQ, 1)
    (True, False, True, False)
    """
    if last < 0:
        return True
    return 0 < (seq - last) % 2**32 < 2**31

ZERO6 = (0.0,) * 6


class PacketType(enum.IntEnum):
    COMMAND = 1  #: PC → controller
    STATE = 2  #: controller → PC


class Mode(enum.IntEnum):
    """What a command asks of the controller."""

    START_LINK = 1  #: open the link: reset the controller's sequence tracking, hold
    RESET = 2  #: move to the start pose carried in the packet, then hold there
    RUN = 3  #: apply the target wrench for one control period
    HOLD = 4  #: hold the current position with zero commanded wrench
    SAFE_STOP = 5  #: hold, zero wrench, and latch: RUN is refused until RESET/START_LINK
    STOP_LINK = 6  #: close the link: hold and forget the PC
    CONFIGURE = 7  #: set the controller's own limits (:data:`CONFIG_FIELDS`), within its maxima


class ControllerState(enum.IntEnum):
    """What the controller is doing (``State.state``)."""

    IDLE = 0  #: no link
    HOLDING = 1  #: linked, holding position (after START_LINK or HOLD)
    MOVING = 2  #: moving to the start pose (RESET in progress)
    READY = 3  #: at the start pose, holding, RUN accepted
    RUNNING = 4  #: applying RUN commands
    WATCHDOG_HOLD = 5  #: no command for the watchdog time: holding, RUN refused until RESET
    SAFE_STOPPED = 6  #: safe-stop latched, RUN refused until RESET
    FAULT = 7  #: controller fault (why: ``detail``, :data:`FAULT_REASONS`), RUN refused until RESET


class Status(enum.IntFlag):
    """Status flags (``State.status``)."""

    NONE = 0
    LIMIT_HIT = 1  #: the controller clamped the last command to its own limits
    ESTOP = 2  #: emergency stop pressed (latched by the controller, cleared by an operator)
    FAULT = 4  #: controller fault
    WATCHDOG = 8  #: the controller's watchdog tripped (no command for 3 periods)
    AT_START = 16  #: the peg is at the start pose of the last RESET
    SAFE_STOPPED = 32  #: a safe-stop is latched
    REFUSED = 64  #: this START_LINK was refused: a live session belongs to another sender
    AUTH_REQUIRED = 128  #: the controller takes only authenticated commands (a key is configured)
    AUTH_FAILED = 256  #: this START_LINK was refused: its authentication tag was missing or wrong
    CONFIG_REFUSED = 512  #: this CONFIGURE was refused: ``detail`` names the first bad setting
    SENSOR_FAULT = 1024  #: this reply's pose and wrench are not measurements (zeros): the sensor failed
    SERVO_OFF = 2048  #: the robot's servo power is off (RUN and RESET refused)
    ALARM = 4096  #: the robot controller has an alarm (RUN and RESET refused)
    COMMISSIONING = 8192  #: a provisional force scale: the applied force is capped (docs/controller.md)


#: Why a controller is in FAULT, in code order: a FAULT reply's ``detail`` is the index
#: (the C core's ``peg_fault``, ``controller/include/peg/core.h``); 0 ``none``.
FAULT_REASONS = ("none", "workspace", "tilt", "measured_force", "measured_torque", "sensor", "platform",
                 "reference", "impedance", "force_scale", "impedance_setting", "tool_frame",
                 "force_disagrees", "off_target", "servo_off", "alarm", "move")


def fault_reason(detail: int) -> str:
    """The name of a FAULT's ``detail`` (:data:`FAULT_REASONS`); ``#<n>`` for a code this
    side does not know."""
    return FAULT_REASONS[detail] if 0 <= detail < len(FAULT_REASONS) else f"#{detail}"


#: The settings a CONFIGURE carries, in order: the command's wrench slots 0-5, then its
#: start-pose slots 0-3 (slots 4 and 5 are 0). A refusal's ``detail`` is the 1-based index
#: of the first bad one.
CONFIG_FIELDS = ("max_force_n", "max_torque_nm", "max_force_rate_n_per_s", "max_torque_rate_nm_per_s",
                 "workspace_xy_mm", "max_tilt_deg", "workspace_z_min_mm", "workspace_z_max_mm",
                 "max_measured_force_n", "max_measured_torque_nm")


def configure_command_values(values) -> tuple[tuple, tuple]:
    """The (wrench, start_pose) slots of a CONFIGURE carrying ``values`` (a mapping of
    :data:`CONFIG_FIELDS`)."""
    v = [float(values[name]) for name in CONFIG_FIELDS]
    return tuple(v[:6]), (*v[6:10], 0.0, 0.0)


def config_values(cmd: Command) -> dict:
    """The settings a CONFIGURE command carries, by name."""
    return dict(zip(CONFIG_FIELDS, (*cmd.wrench, *cmd.start_pose[:4])))


class PacketError(ValueError):
    """A packet that fails a check; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


REASONS = ("short", "magic", "version", "type", "length", "crc", "value")


def _vec6(name: str, values) -> tuple:
    out = tuple(float(v) for v in values)
    if len(out) != 6:
        raise ValueError(f"{name}={values!r} is invalid: expected 6 numbers")
    return out


@dataclass(frozen=True)
class Command:
    """PC → controller. ``wrench`` N and N·m, ``start_pose`` mm and deg, ``t_send_ns`` the
    PC's monotonic clock (ns) when sent. ``tagged``: a decoded command carried an
    authentication tag (checked by the receiver with :func:`~peg_torchrl.robot.auth.tag_valid`)."""

    seq: int
    mode: Mode
    wrench: tuple = ZERO6
    start_pose: tuple = ZERO6
    t_send_ns: int = 0
    tagged: bool = False

    def __post_init__(self):
        object.__setattr__(self, "mode", Mode(self.mode))
        object.__setattr__(self, "wrench", _vec6("wrench", self.wrench))
        object.__setattr__(self, "start_pose", _vec6("start_pose", self.start_pose))


@dataclass(frozen=True)
class State:
    """Controller → PC: the state after the command ``echo_seq`` was applied.

    ``pose`` [x, y, z (mm), roll, pitch, yaw (deg)] of the peg tip in the hole frame,
    ``wrench`` measured [Fx, Fy, Fz (N), Mx, My, Mz (N·m)] at the wrist sensor,
    ``applied_wrench`` the wrench the controller applied over the last period (zero while
    holding), ``time_ns`` controller time since the last RESET (ns), ``period_us`` its
    control period (µs), ``t_echo_ns`` the answered command's ``t_send_ns``, ``session`` the
    number the controller picked when it accepted the last START_LINK (0: none yet),
    ``detail`` the 1-based index in :data:`CONFIG_FIELDS` of the setting a refused CONFIGURE
    got wrong, in FAULT why (an index of :data:`FAULT_REASONS`), 0 otherwise.
    ``penetration_um`` is a simulation diagnostic (µm); a real controller sends 0.
    """

    seq: int
    echo_seq: int
    state: ControllerState
    status: Status = Status.NONE
    pose: tuple = ZERO6
    wrench: tuple = ZERO6
    applied_wrench: tuple = ZERO6
    period_us: int = 10_000
    time_ns: int = 0
    t_send_ns: int = 0
    t_echo_ns: int = 0
    penetration_um: float = 0.0
    session: int = 0
    detail: int = 0

    def __post_init__(self):
        object.__setattr__(self, "state", ControllerState(self.state))
        object.__setattr__(self, "status", Status(self.status))
        for name in ("pose", "wrench", "applied_wrench"):
            object.__setattr__(self, name, _vec6(name, getattr(self, name)))


def _header(ptype: PacketType, size: int, seq: int, echo_seq: int, t_send_ns: int) -> bytes:
    return HEADER.pack(MAGIC, VERSION, int(ptype), size, seq, echo_seq, t_send_ns)


def _seal(body: bytes) -> bytes:
    return body + CRC.pack(zlib.crc32(body))


def encode_command(cmd: Command, key: Optional[bytes] = None, session: int = 0) -> bytes:
    """The 132 bytes of ``cmd``; with ``key``, the 148 bytes of it authenticated for
    ``session`` (0 for START_LINK)."""
    if key is None:
        head = _header(PacketType.COMMAND, COMMAND_SIZE, cmd.seq, 0, cmd.t_send_ns)
        return _seal(head + COMMAND_BODY.pack(int(cmd.mode), 0, 0, *cmd.wrench, *cmd.start_pose))
    head = _header(PacketType.COMMAND, COMMAND_AUTH_SIZE, cmd.seq, 0, cmd.t_send_ns)
    signed = head + COMMAND_BODY.pack(int(cmd.mode), FLAG_AUTH, 0, *cmd.wrench, *cmd.start_pose)
    return _seal(signed + command_tag(key, session, signed))


def encode_state(st: State) -> bytes:
    """The 212 bytes of ``st``."""
    head = _header(PacketType.STATE, STATE_SIZE, st.seq, st.echo_seq, st.t_send_ns)
    body = STATE_BODY.pack(st.t_echo_ns, int(st.state), st.detail, int(st.status), st.period_us, st.session,
                           st.time_ns, *st.pose, *st.wrench, *st.applied_wrench, st.penetration_um)
    return _seal(head + body)


def encode(packet: Command | State) -> bytes:
    if isinstance(packet, Command):
        return encode_command(packet)
    if isinstance(packet, State):
        return encode_state(packet)
    raise TypeError(f"packet={packet!r} is invalid: expected a Command or a State")


_SIZES = {PacketType.COMMAND: (COMMAND_SIZE, COMMAND_AUTH_SIZE), PacketType.STATE: (STATE_SIZE,)}


def decode(data: bytes, expect: PacketType | None = None) -> Command | State:
    """Check and decode one datagram. ``expect`` refuses the other packet type (a PC
    only takes states, a controller only commands). Raises :class:`PacketError`."""
    if len(data) < HEADER.size + CRC.size:
        raise PacketError("short", f"packet of {len(data)} bytes is invalid: expected at least "
                                   f"{HEADER.size + CRC.size}")
    magic, version, ptype, length, seq, echo_seq, t_send_ns = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise PacketError("magic", f"magic {magic!r} is invalid: expected {MAGIC!r}")
    if version != VERSION:
        raise PacketError("version", f"protocol version {version} is invalid: expected {VERSION}")
    if ptype not in _SIZES or (expect is not None and ptype != expect):
        wanted = [int(expect)] if expect is not None else sorted(int(t) for t in _SIZES)
        raise PacketError("type", f"packet type {ptype} is invalid: expected one of {wanted}")
    sizes = _SIZES[PacketType(ptype)]
    size = len(data)
    if size not in sizes or length != size:
        raise PacketError("length", f"{PacketType(ptype).name} of {len(data)} bytes (length field "
                                    f"{length}) is invalid: expected {' or '.join(map(str, sizes))}")
    (crc,) = CRC.unpack_from(data, size - CRC.size)
    if crc != zlib.crc32(data[: size - CRC.size]):
        raise PacketError("crc", f"CRC32 {crc:#010x} is invalid: expected "
                                 f"{zlib.crc32(data[: size - CRC.size]):#010x}")
    try:
        if ptype == PacketType.COMMAND:
            mode, flags, _, *values = COMMAND_BODY.unpack_from(data, HEADER.size)
            tagged = size == COMMAND_AUTH_SIZE
            want = FLAG_AUTH if tagged else 0
            if flags != want:
                raise ValueError(f"command flags {flags:#x} are invalid: expected {want:#x} in a "
                                 f"{size}-byte command")
            _finite("wrench/start_pose", values)
            return Command(seq, Mode(mode), tuple(values[:6]), tuple(values[6:]), t_send_ns, tagged)
        body = STATE_BODY.unpack_from(data, HEADER.size)
        t_echo, state, detail, status, period_us, session, time_ns, *values = body
        _finite("pose/wrench", values)
        if status & ~int(_ALL_STATUS):
            raise ValueError(f"status flags {status:#x} are invalid: expected bits of {int(_ALL_STATUS):#x}")
        return State(seq, echo_seq, ControllerState(state), Status(status), tuple(values[:6]),
                     tuple(values[6:12]), tuple(values[12:18]), period_us, time_ns, t_send_ns, t_echo,
                     values[18], session, detail)
    except ValueError as e:  # unknown mode/state, non-finite numbers, bad flags
        raise PacketError("value", str(e)) from None


_ALL_STATUS = Status(0)
for _flag in Status:
    _ALL_STATUS |= _flag


def _finite(name: str, values) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name} value {v!r} is invalid: expected finite numbers")
