"""The controller side, emulated: the MuJoCo task behind the UDP protocol.

:class:`RobotEmulator` does what the MotoPlus program on the YRC1000 does (``docs/protocol.md``):

- ``START_LINK`` (from ``peer_host``) binds the link to the sender's address and port and
  resets the command sequence tracking. The session is the owner's until it has been
  silent (no accepted command) for ``session_timeout_s``, whatever the state: meanwhile
  another sender's ``START_LINK`` is answered ``REFUSED`` and its other commands are
  dropped (``foreign``), and the owner's own ``START_LINK`` obeys the sequence rule (a
  replayed or duplicated one is dropped, ``old_seq``). After the lapse (or a
  ``STOP_LINK``) any sender of ``peer_host`` may link, with any sequence number;
- ``RESET`` puts the peg at the start pose in the packet (the simulated move is instant;
  a robot moves there and reports ``MOVING`` until it arrives), at rest, springs centred.
  A target outside the controller's box, tilted beyond its ``max_tilt_deg`` (10°, roll
  and pitch) or turned beyond 90° (yaw) is refused (``LIMIT_HIT``, no move);
- ``RUN`` applies the target wrench for exactly one control period, through the same
  compliant controller and physics substeps as the simulated env, then replies with the
  resulting state: on a perfect link the hardware env reproduces the simulated trajectory.
  The force vector is scaled down to a norm of ``robot_max_force_n`` and the torque vector
  to ``robot_max_torque_nm`` (direction kept, ``LIMIT_HIT``);
- ``HOLD`` holds position with zero wrench; ``SAFE_STOP`` too, and latches until
  ``RESET``. A SAFE_STOP is honoured from any sender of ``peer_host``, linked or not, with
  any sequence number, tagged or not, and answered to its sender; it moves the sequence
  state only when it is the owner's, authentic and newer (counted ``foreign_safe_stop``,
  ``stops_unlinked``, ``stops_untracked`` otherwise);
- the watchdog: with no command for ``watchdog_periods`` periods while running, hold
  position, zero the commanded wrench and refuse ``RUN`` until ``RESET``; the session
  timeout (never shorter than the watchdog time) zeroes it too;
- an emergency stop (:meth:`RobotEmulator.press_estop`, SIGUSR1 to the process toggles
  it): the wrench zeroed at once and, when READY or RUNNING, SAFE_STOPPED latched;
  ``ESTOP`` in every reply, ``RUN`` and ``RESET`` refused until released;
- faults: a FAULT reply's ``detail`` names why (:data:`~peg_torchrl.robot.protocol.FAULT_REASONS`):
  ``platform`` for a physics failure; a non-finite sensor reading is ``sensor``, and that
  reply carries ``SENSOR_FAULT`` with zeros for the pose and the wrench;
- with ``auth_key_file``, commands whose authentication tag is missing or wrong are
  dropped (``auth_failed``), a SAFE_STOP excepted; every accepted START_LINK starts a new
  session number, sent in every reply, that the tags cover.

Holding freezes the simulation (an ideal position hold). Commands with a sequence number
not above the last one are dropped (duplicates, reordered or delayed packets), as are
malformed packets; every drop is counted in :attr:`RobotEmulator.counts`.

``peg-robot-emulator port=PORT`` runs it as a process (:func:`main`): it imports MuJoCo
and dm_control but not torch, and stops cleanly on SIGINT/SIGTERM.
"""

from __future__ import annotations

import logging
import math
import platform
import secrets
import select
import socket
import struct
import sys
import threading
import time
from collections import Counter
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Optional

from peg_torchrl.bounds import bounded, require, validate
from peg_torchrl.envs.cell import episode_key
from peg_torchrl.envs.config import SimTaskConfig, TaskConfig
from peg_torchrl.robot.auth import load_key, tag_valid
from peg_torchrl.robot.config import (
    CONTROLLER_MAXIMA,
    GP8_RATED_FORCE_N,
    GP8_RATED_TORQUE_NM,
    MAX_START_YAW_DEG,
    check_host,
    check_port,
    controller_limits_problem,
    outside_box,
)
from peg_torchrl.robot.protocol import (
    CONFIG_FIELDS,
    FAULT_REASONS,
    RECEIVE_BUDGET,
    ZERO6,
    Command,
    ControllerState,
    Mode,
    PacketError,
    PacketType,
    State,
    Status,
    config_values,
    decode,
    encode_state,
    next_seq,
    seq_newer,
)
from peg_torchrl.robot.serving import Serving

log = logging.getLogger("peg_torchrl.hardware.emulator")

_STAMP_SPACE = socket.CMSG_SPACE(16)  # struct timespec
#: Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS; the Python socket module does not name it): 35
#: in asm-generic/socket.h, which x86, arm and riscv use (mips, parisc, sparc differ).
_SO_TIMESTAMPNS = 35 if sys.platform == "linux" and platform.machine() in (
    "x86_64", "aarch64", "armv7l", "i686", "riscv64") else None


def _arrival_ns(ancillary, fallback_ns: int) -> int:
    """The monotonic time (ns) a datagram reached the socket, from its SCM_TIMESTAMPNS
    (wall clock) ancillary data; ``fallback_ns`` when there is none."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= 16:
            sec, nsec = struct.unpack("qq", data[:16])
            return min(fallback_ns, sec * 1_000_000_000 + nsec - (time.time_ns() - time.monotonic_ns()))
    return fallback_ns


#: The serving loop wakes this long before the watchdog time and polls up to it.
WAKE_EARLY_S = 0.001
_RUNNABLE = (ControllerState.READY, ControllerState.RUNNING)
_LATCHED = (ControllerState.WATCHDOG_HOLD, ControllerState.SAFE_STOPPED, ControllerState.FAULT)
_FAULT_SENSOR = FAULT_REASONS.index("sensor")
_FAULT_PLATFORM = FAULT_REASONS.index("platform")


@dataclass
class EmulatorConfig:
    """The emulated controller (times s, forces N, torques N·m).

    ``host``/``port``: where it listens (port 0: a free port). ``peer_host``: the only
    IPv4 address commands are taken from (``None``: any). ``watchdog_periods``: periods
    without a command after which a running controller holds. ``robot_max_force_n`` /
    ``robot_max_torque_nm``: the controller's own limits on the norms of the applied force
    and torque vectors (a larger command is scaled down, its direction kept, and flagged
    ``LIMIT_HIT``). ``session_timeout_s``: a linked PC silent this long (no accepted
    command) is forgotten, the wrench zeroed (another may then START_LINK); until then the
    session is its own whatever the state. It may not be shorter than the watchdog time
    (``watchdog_periods`` control periods: :meth:`check_session_timeout`, refused when the
    emulator starts). ``auth_key_file``: the pre-shared key
    every command must be authenticated with (``docs/protocol.md``, "Authentication";
    ``None``: commands are not authenticated). ``reply_delay_s``: each answer leaves this
    long after its command arrived (a controller that reports at the end of its servo tick;
    the spec allows up to one period). ``cell_seed``: with a non-ideal cell (the task's
    ``robot``/``randomize``), RESET ``n`` starts the episode keyed
    :func:`~peg_torchrl.envs.cell.episode_key` ``(cell_seed, n)``.
    """

    host: str = "127.0.0.1"
    port: int = 10040
    peer_host: Optional[str] = "127.0.0.1"
    watchdog_periods: int = bounded(3, ge=1, integer=True)
    robot_max_force_n: float = bounded(GP8_RATED_FORCE_N, gt=0, le=GP8_RATED_FORCE_N, unit="N",
                                       note="the GP8's rated wrist load, 8 kg")
    robot_max_torque_nm: float = bounded(5.0, gt=0, le=GP8_RATED_TORQUE_NM, unit="N·m",
                                         note="the GP8's smallest allowable wrist moment")
    session_timeout_s: float = bounded(2.0, gt=0, unit="s")
    workspace_xy_mm: float = bounded(50.0, gt=0, unit="mm", note="the controller's own guarded box")
    workspace_z_min_mm: float = bounded(-30.0, unit="mm")
    workspace_z_max_mm: float = bounded(50.0, unit="mm")
    auth_key_file: Optional[str] = None
    reply_delay_s: float = bounded(0.0, ge=0, unit="s", note="after the command arrived")
    cell_seed: int = bounded(0, ge=0, lt=2**63, integer=True)

    def reset_target_outside(self, pose, max_tilt_deg: float = CONTROLLER_MAXIMA["max_tilt_deg"]
                             ) -> Optional[str]:
        """Why a RESET target (tip pose, hole frame) lies outside the controller's box, or None:
        x, y, z in the box, ``|roll|, |pitch| <= max_tilt_deg`` and ``|yaw| <=``
        :data:`~peg_torchrl.robot.config.MAX_START_YAW_DEG` (from the taught orientation)."""
        return outside_box(pose, self.workspace_xy_mm, self.workspace_z_min_mm, self.workspace_z_max_mm,
                           tilt_deg=max_tilt_deg, yaw_deg=MAX_START_YAW_DEG)

    def check_session_timeout(self, period_s: float) -> None:
        """Refuse a ``session_timeout_s`` shorter than the watchdog time (``watchdog_periods``
        periods of ``period_s``): a session would lapse, and another sender could link,
        before the controller's watchdog had held the robot."""
        watchdog_s = self.watchdog_periods * period_s
        require(self.session_timeout_s >= watchdog_s - 1e-12, "session_timeout_s", self.session_timeout_s,
                f">= the watchdog time, watchdog_periods={self.watchdog_periods} x {period_s * 1e3:g} ms "
                f"= {watchdog_s:g} s")

    def __post_init__(self) -> None:
        check_host("host", self.host)
        check_port("port", self.port, allow_zero=True)
        if self.peer_host is not None:
            check_host("peer_host", self.peer_host)
        validate(self)


def check_cell_latency(task: SimTaskConfig, watchdog_periods: int) -> None:
    """A cell whose commands can come as late as the controller's watchdog time is refused: the
    controller would hold on every late command. The latest is ``latency_periods`` (the
    randomised high end when set) plus one period when commands can be late."""
    robot, ranges = task.robot, task.randomize.ranges()
    latency = max(robot.latency_periods, ranges.get("latency_periods", [0, 0])[1])
    late = 1 if robot.late_probability > 0 or ranges.get("late_probability", [0, 0])[1] > 0 else 0
    name = "randomize.latency_periods" if ranges.get("latency_periods", [0, 0])[1] > robot.latency_periods \
        else "robot.latency_periods"
    require(latency + late < watchdog_periods, name, latency,
            f"0..{watchdog_periods - 1 - late} control periods: below the watchdog's {watchdog_periods} "
            f"periods{' less the one a late command adds' if late else ''}")


@dataclass
class EmulatorEvents:
    """Monotonic times (ns) of what happened, for the benchmark and the tests."""

    last_command_ns: Optional[int] = None
    watchdog_trips_ns: list = field(default_factory=list)
    safe_stops_ns: list = field(default_factory=list)


class RobotEmulator(Serving):
    """The emulated YRC1000 + MotoPlus program around the simulated task.

    Args:
        task: the simulated task (:class:`SimTaskConfig`: geometry, contacts, controller, control
            period); a plain :class:`TaskConfig` gets the default simulator.
        config: :class:`EmulatorConfig`.

    ``serve_forever()`` runs in the calling thread until :meth:`shutdown`; ``start()``
    runs it in a background thread (``with RobotEmulator(...) as emu:`` does both).
    """

    thread_name = "robot-emulator"

    def __init__(self, task: Optional[TaskConfig] = None, config: Optional[EmulatorConfig] = None):
        from peg_torchrl.envs.task import load

        # a plain task contract is simulated with the default simulator settings
        sim = task if isinstance(task, SimTaskConfig) else SimTaskConfig.from_overrides(base=task)
        self.task_config = sim
        # a copy: CONFIGURE changes this emulator's limits, never the caller's config
        self.config = replace(config) if config is not None else EmulatorConfig()
        check_cell_latency(sim, self.config.watchdog_periods)
        self.config.check_session_timeout(sim.episode.control_timestep_s)
        self.env = load(config=self.task_config)
        self.physics = self.env.physics
        self.task = self.env.task
        self.n_substeps = self.task_config.n_substeps
        self.period_s = self.task_config.episode.control_timestep_s
        self.period_us = int(round(self.period_s * 1e6))
        self.watchdog_ns = int(self.config.watchdog_periods * self.period_s * 1e9)
        self.counts: Counter = Counter()
        self.events = EmulatorEvents()
        self.state = ControllerState.IDLE
        self.peer: Optional[tuple] = None
        self.steps = 0
        self.max_abs_applied = [0.0] * 6  #: largest |component| of an applied wrench (N, N·m)
        self.max_applied_force_norm_n = 0.0  #: largest norm of an applied force vector (N)
        self.max_applied_torque_norm_nm = 0.0  #: largest norm of an applied torque vector (N·m)
        self.fault = 0  #: why FAULT (an index of FAULT_REASONS; the replies' detail), 0 otherwise
        self._sensor_fault = False  #: the last reading was not finite (SENSOR_FAULT, zeros sent)
        self._max_tilt_deg = CONTROLLER_MAXIMA["max_tilt_deg"]  #: CONFIGURE's, bounds RESET targets
        self._seq = 0
        self._last_cmd_seq = -1
        self._limit_hit = False
        self.estop = False  #: the emulated emergency stop (press_estop / release_estop, SIGUSR1)
        self.key = None if self.config.auth_key_file is None else load_key(self.config.auth_key_file)
        self.session = 0  #: picked at every accepted START_LINK, sent in every reply
        self._arrived_ns = 0  #: when the datagram being handled arrived (monotonic ns)
        self._delay_ns = int(self.config.reply_delay_s * 1e9)
        #: with a reply delay, count it from the kernel's receive time (Linux SO_TIMESTAMPNS):
        #: a command read late (the loop busy with the previous one) is still answered on time
        self._kernel_stamps = False
        self._stop = threading.Event()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((self.config.host, self.config.port))
        except OSError as e:
            self.sock.close()
            raise OSError(f"peg-robot-emulator cannot listen on {self.config.host}:{self.config.port} "
                          f"({e})") from None
        self.sock.setblocking(False)
        if self._delay_ns and _SO_TIMESTAMPNS is not None:
            self.sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
            self._kernel_stamps = True
        self.episodes = 0  #: RESETs so far (a non-ideal cell's episode number)
        with self.physics.reset_context():  # a defined pose before the first RESET
            self.task.start_episode(self.physics, [0.0, 0.0, self.task_config.start.height_mm, 0, 0, 0],
                                    cell_key=episode_key(self.config.cell_seed, 0))
        self._reference = list(ZERO6)  #: the wrench the controller applies (its reference), N, N·m
        self._read()  #: self._reading: the sensors' last reading (pose, wrench)

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    # --- the loop ------------------------------------------------------------------
    def serve_forever(self) -> None:
        log.info("emulator: listening on %s:%d (period %g s, %d substeps)", *self.address,
                 self.period_s, self.n_substeps)
        try:
            while not self._stop.is_set():
                timeout = 0.05
                last = self.events.last_command_ns
                if self.state == ControllerState.RUNNING and last is not None:
                    # wake a millisecond early and poll up to the watchdog time: a sleeping
                    # process wakes late (most of all on a virtual machine)
                    left = (last + self.watchdog_ns - time.monotonic_ns()) / 1e9 - WAKE_EARLY_S
                    timeout = min(timeout, max(0.0, left))
                try:
                    readable, _, _ = select.select([self.sock], [], [], timeout)
                except (OSError, ValueError):
                    if self._stop.is_set():
                        break
                    raise
                self._check_watchdog()
                if readable:
                    self._drain()
        finally:
            self.sock.close()

    def _check_watchdog(self) -> None:
        last = self.events.last_command_ns
        if last is None:
            return
        now = time.monotonic_ns()
        if self.state == ControllerState.RUNNING and now - last >= self.watchdog_ns:
            self.state = ControllerState.WATCHDOG_HOLD
            self._zero_wrench()
            self.events.watchdog_trips_ns.append(now)
            self.counts["watchdog_trips"] += 1
            log.warning("emulator: watchdog: no command for %.1f ms: holding, wrench zeroed",
                        (now - last) / 1e6)
        if self.peer is not None and now - last >= self.config.session_timeout_s * 1e9:
            log.info("emulator: link from %s:%d timed out: holding, wrench zeroed", *self.peer)
            self.peer = None
            self.counts["session_timeouts"] += 1
            self._zero_wrench()
            if self.state not in _LATCHED:
                self.state = ControllerState.IDLE

    def _drain(self) -> None:
        """Handle the waiting datagrams, at most :data:`RECEIVE_BUDGET`, with the watchdog
        checked between them: a flood of junk never delays a watchdog hold."""
        for _ in range(RECEIVE_BUDGET):
            try:
                if self._kernel_stamps:
                    data, ancillary, _, addr = self.sock.recvmsg(4096, _STAMP_SPACE)
                else:
                    data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:
                self.counts["receive_errors"] += 1
                log.debug("emulator: receive error %s", e)
                continue
            self.counts["received"] += 1
            self._arrived_ns = time.monotonic_ns()
            if self._kernel_stamps:
                self._arrived_ns = _arrival_ns(ancillary, self._arrived_ns)
            self._handle(data, addr)
            self._check_watchdog()

    def _handle(self, data: bytes, addr) -> None:
        c = self.counts
        if self.config.peer_host is not None and addr[0] != self.config.peer_host:
            c["foreign"] += 1
            return
        try:
            cmd = decode(data, expect=PacketType.COMMAND)
        except PacketError as e:
            c["foreign" if self.peer is not None and addr != self.peer else f"malformed_{e.reason}"] += 1
            return
        authentic = self.key is None or tag_valid(
            self.key, 0 if cmd.mode == Mode.START_LINK else self.session, data)
        if cmd.mode == Mode.SAFE_STOP:  # stopping is always allowed: any sender, seq, tag
            self._safe_stop(cmd, addr, authentic)
            return
        if not authentic:
            c["auth_failed"] += 1  # missing or wrong tag: not from the key's holder, or a replay
            if cmd.mode == Mode.START_LINK:
                self._reply(cmd, addr, Status.REFUSED | Status.AUTH_FAILED)
            return
        if self.peer is not None and addr != self.peer:
            if cmd.mode != Mode.START_LINK:
                c["foreign"] += 1  # a live session's commands come from its owner only
                return
            if self._session_live():
                c["start_link_refused"] += 1  # the owner has not been silent for the session timeout
                self._reply(cmd, addr, Status.REFUSED)
                return
        elif (cmd.mode == Mode.START_LINK and self.peer is not None and self._session_live()
              and not seq_newer(cmd.seq, self._last_cmd_seq)):
            c["old_seq"] += 1  # the owner's START_LINK replayed or duplicated: never re-keys the session
            return
        if cmd.mode == Mode.START_LINK:
            self.peer = addr
            self.session = secrets.randbits(32) or 1  # never 0: 0 is the tag's session of START_LINK
            self._last_cmd_seq = cmd.seq
            if self.state not in _LATCHED:
                self.state = ControllerState.HOLDING
            self._zero_wrench()
            c["start_link"] += 1
            log.info("emulator: link from %s:%d", *addr)
        elif self.peer is None:
            c["not_linked"] += 1
            return
        elif not seq_newer(cmd.seq, self._last_cmd_seq):
            c["old_seq"] += 1  # duplicate, reordered or delayed (serial-number order: wraps continue)
            return
        else:
            self._last_cmd_seq = cmd.seq
            if cmd.mode == Mode.CONFIGURE:
                detail = self._configure(cmd)
                self.events.last_command_ns = time.monotonic_ns()
                self._reply(cmd, addr, Status.CONFIG_REFUSED if detail else Status.NONE, detail)
                return
            self._apply(cmd)
        self.events.last_command_ns = time.monotonic_ns()
        self._reply(cmd, addr)

    def _safe_stop(self, cmd: Command, addr, authentic: bool) -> None:
        """A SAFE_STOP from any sender of the PC address, linked or not, any seq, tagged or
        not: honoured and answered to its sender. Only the owner's, authentic and newer,
        moves the sequence state (its seq, the time of the last accepted command)."""
        c = self.counts
        if self.peer is None:
            c["stops_unlinked"] += 1
        elif addr != self.peer:
            c["foreign_safe_stop"] += 1
        elif authentic and seq_newer(cmd.seq, self._last_cmd_seq):
            self._last_cmd_seq = cmd.seq
            self.events.last_command_ns = time.monotonic_ns()
        else:
            c["stops_untracked"] += 1  # the owner's, but old or untagged: no sequence state moves
        self._apply(cmd)
        self._reply(cmd, addr)

    def _configure(self, cmd: Command) -> int:
        """Apply the limits of a CONFIGURE (0), or refuse them: the 1-based index of the first
        setting outside the controller's maxima, nothing changed. The emulator models the
        force and torque clamps and the RESET box (``max_tilt_deg`` bounds a target's roll and
        pitch); the rate limits, the running tilt and measured-force stops are the compiled
        controller's (controller/)."""
        c = self.counts
        c["configure"] += 1
        values = config_values(cmd)
        problem = controller_limits_problem(values)
        if problem is not None:
            c["config_refused"] += 1
            log.warning("emulator: CONFIGURE refused: %s=%r is invalid: expected %s", problem[0],
                        values[problem[0]], problem[1])
            return CONFIG_FIELDS.index(problem[0]) + 1
        cfg = self.config
        cfg.robot_max_force_n, cfg.robot_max_torque_nm = values["max_force_n"], values["max_torque_nm"]
        cfg.workspace_xy_mm = values["workspace_xy_mm"]
        cfg.workspace_z_min_mm = values["workspace_z_min_mm"]
        cfg.workspace_z_max_mm = values["workspace_z_max_mm"]
        self._max_tilt_deg = values["max_tilt_deg"]
        return 0

    def press_estop(self) -> None:
        """Press the emulated emergency stop: hold, zero the reference at once, latch
        SAFE_STOPPED when under force control (READY, RUNNING), refuse RUN and RESET, and
        report ``ESTOP`` until :meth:`release_estop` (an operator on a real robot)."""
        self.estop = True
        self._zero_wrench()
        if self.state in _RUNNABLE:
            self.state = ControllerState.SAFE_STOPPED
        log.warning("emulator: EMERGENCY STOP pressed")

    def release_estop(self) -> None:
        self.estop = False
        if self.state == ControllerState.RUNNING:
            self.state = ControllerState.HOLDING
        log.warning("emulator: emergency stop released")

    def _apply(self, cmd: Command) -> None:
        c = self.counts
        c[cmd.mode.name.lower()] += 1
        if self.estop and cmd.mode in (Mode.RESET, Mode.RUN):
            c["refused_estop"] += 1
            return
        outside = self.config.reset_target_outside(cmd.start_pose, self._max_tilt_deg) \
            if cmd.mode == Mode.RESET else None
        if outside is not None:
            c["reset_refused"] += 1  # never moves there: holds, LIMIT_HIT in the reply
            self._zero_wrench()
            self._limit_hit = True
            if self.state not in _LATCHED:
                self.state = ControllerState.HOLDING
            log.warning("emulator: RESET target %s refused: %s", list(cmd.start_pose), outside)
        elif cmd.mode == Mode.RESET:
            with self.physics.reset_context():
                self.task.start_episode(self.physics, cmd.start_pose,
                                        cell_key=episode_key(self.config.cell_seed, self.episodes))
            self.episodes += 1
            self._reference = list(ZERO6)
            self.steps = 0
            self._limit_hit = False
            self.fault = 0
            self.state = ControllerState.READY
            if self._read():
                self._fault(_FAULT_SENSOR)
        elif cmd.mode == Mode.RUN:
            if self.state not in _RUNNABLE:
                c["run_refused"] += 1
                return
            self._run(cmd.wrench)
        elif cmd.mode == Mode.HOLD:
            self._zero_wrench()
            if self.state not in _LATCHED:
                self.state = ControllerState.HOLDING
        elif cmd.mode == Mode.SAFE_STOP:
            self._zero_wrench()
            if self.state != ControllerState.SAFE_STOPPED:
                now = time.monotonic_ns()
                self.events.safe_stops_ns.append(now)
                last = self.events.last_command_ns
                since = "" if last is None else f" {(now - last) / 1e6:.1f} ms after the last command"
                log.warning("emulator: SAFE-STOP from the PC (state %s)%s: holding, wrench zeroed",
                            self.state.name, since)
            self.state = ControllerState.SAFE_STOPPED
        elif cmd.mode == Mode.STOP_LINK:
            self._zero_wrench()
            log.info("emulator: link from %s:%d closed", *self.peer)
            self.peer = None
            if self.state not in _LATCHED:
                self.state = ControllerState.IDLE

    def _zero_wrench(self) -> None:
        """Hold: the reference and the applied wrench zero at once."""
        self.physics.set_wrench_command(ZERO6)
        self._reference = list(ZERO6)

    def _read(self) -> bool:
        """Read the sensors into ``_reading``; True when the reading failed (a non-finite
        value): then ``_reading`` is zeros and the replies carry ``SENSOR_FAULT``."""
        pose, wrench = self.task.readings(self.physics)
        self._sensor_fault = not all(math.isfinite(v) for v in (*pose, *wrench))
        self._reading = (ZERO6, ZERO6) if self._sensor_fault else (pose, wrench)
        return self._sensor_fault

    def _fault(self, why: int) -> None:
        """Hold with zero wrench and latch FAULT, ``why`` an index of FAULT_REASONS (until RESET)."""
        self._zero_wrench()
        if self.state != ControllerState.FAULT:
            self.counts["faults"] += 1
            log.warning("emulator: controller fault (%s): holding, wrench zeroed", FAULT_REASONS[why])
        self.fault = why
        self.state = ControllerState.FAULT

    @staticmethod
    def _norm_clamp(v: list, limit: float) -> tuple[list, bool]:
        """``v`` scaled down to the norm ``limit`` (its direction kept) when longer; whether it was."""
        norm = math.sqrt(sum(x * x for x in v))
        if norm <= limit:
            return v, False
        return [x * (limit / norm) for x in v], True

    def _run(self, wrench) -> None:
        """One control period with ``wrench``, exactly as the simulated env steps."""
        force, f_hit = self._norm_clamp(list(wrench[:3]), self.config.robot_max_force_n)
        torque, t_hit = self._norm_clamp(list(wrench[3:]), self.config.robot_max_torque_nm)
        clamped = force + torque
        self._limit_hit = f_hit or t_hit
        if self._limit_hit:
            self.counts["limit_hit"] += 1
        self.task.apply_command(self.physics, clamped)
        self._reference = clamped  # reported as applied (a cell's latency and lag act after it)
        self.max_abs_applied = [max(m, abs(w)) for m, w in zip(self.max_abs_applied, clamped)]
        self.max_applied_force_norm_n = max(self.max_applied_force_norm_n, math.hypot(*force))
        self.max_applied_torque_norm_nm = max(self.max_applied_torque_norm_nm, math.hypot(*torque))
        self.physics.step(self.n_substeps)
        self.task.after_step(self.physics)
        self.steps += 1
        self.state = ControllerState.RUNNING
        if self._read():
            self._fault(_FAULT_SENSOR)
        elif self.task.physics_error:
            log.warning("emulator: physics failure or penetration %.2f µm", self.task.penetration_um)
            self._fault(_FAULT_PLATFORM)

    def _status(self) -> Status:
        s = Status.ESTOP if self.estop else Status.NONE
        if self.key is not None:
            s |= Status.AUTH_REQUIRED
        if self._limit_hit:
            s |= Status.LIMIT_HIT
        if self.state == ControllerState.FAULT:
            s |= Status.FAULT
        if self.state == ControllerState.WATCHDOG_HOLD:
            s |= Status.WATCHDOG
        if self.state == ControllerState.READY:
            s |= Status.AT_START
        if self.state == ControllerState.SAFE_STOPPED:
            s |= Status.SAFE_STOPPED
        if self._sensor_fault:
            s |= Status.SENSOR_FAULT
        return s

    def _session_live(self) -> bool:
        """Whether the linked PC has had a command accepted within ``session_timeout_s``: its
        session is its own until then, whatever the state (a newcomer's START_LINK is refused)."""
        last = self.events.last_command_ns
        return last is not None and time.monotonic_ns() - last < self.config.session_timeout_s * 1e9

    def _reply(self, cmd: Command, addr, extra: Status = Status.NONE, detail: int = 0) -> None:
        self._seq = next_seq(self._seq)
        pose, wrench = self._reading  # finite (_read sent zeros for a failed reading)
        penetration = self.task.penetration_um  # the reference is a clamped, decoded command: finite
        if not math.isfinite(penetration):  # a failed simulation: report a fault
            penetration = 0.0
            self._fault(_FAULT_PLATFORM)
        if self.state == ControllerState.FAULT and not detail:
            detail = self.fault
        st = State(seq=self._seq, echo_seq=cmd.seq, state=self.state, status=self._status() | extra,
                   pose=pose, wrench=wrench, applied_wrench=self._reference,
                   period_us=self.period_us, time_ns=int(round(self.steps * self.period_s * 1e9)),
                   t_send_ns=time.monotonic_ns(), t_echo_ns=cmd.t_send_ns, penetration_um=penetration,
                   session=self.session, detail=detail)
        if self._delay_ns:
            self._wait_until(self._arrived_ns + self._delay_ns)
        try:
            self.sock.sendto(encode_state(st), addr)
        except OSError as e:
            self.counts["send_errors"] += 1
            log.debug("emulator: reply failed: %s", e)
        else:
            self.counts["replies"] += 1

    @staticmethod
    def _wait_until(t_ns: int) -> None:
        """Sleep, then spin the last millisecond (a sleeping process wakes late)."""
        while True:
            left = t_ns - time.monotonic_ns()
            if left <= 0:
                return
            if left > 1_500_000:
                time.sleep((left - 1_000_000) / 1e9)


# --- peg-robot-emulator ---------------------------------------------------------------


@dataclass
class EmulatorAppConfig(EmulatorConfig):
    """``peg-robot-emulator`` (overrides as ``key=value``, Hydra style).

    ``host``, ``port`` (0: any free port), ``peer_host``, ``watchdog_periods``,
    ``robot_max_force_n``, ``robot_max_torque_nm``, ``session_timeout_s``, ``workspace_*``,
    ``auth_key_file``, ``reply_delay_s`` as :class:`EmulatorConfig`; ``clearance_um`` and
    ``task.*`` the simulated task (as ``env.clearance_um`` / ``env.task.*`` of ``env=sim``);
    ``duration_s``: stop after this long (``null``: until SIGINT/SIGTERM); ``log_level``.
    ``backend``: ``python`` (this module); ``c``, the compiled controller of ``controller/``
    with the same task model as its robot; or ``motoplus``, the YRC1000 application itself
    on a fake MotoPlus library whose robot is that model, in real time
    (:mod:`peg_torchrl.compiled_controller`; built on first use, needs gcc and make).
    ``robot``: a robot model preset for ``task.robot`` (``ideal``, ``yrc1000``; fields given as
    ``task.robot.*`` win), the non-ideal cell the python and c backends emulate.
    """

    backend: str = bounded("python", choices=("python", "c", "motoplus"))
    robot: Optional[str] = None
    clearance_um: Optional[float] = None
    task: SimTaskConfig = field(default_factory=SimTaskConfig)
    duration_s: Optional[float] = None
    log_level: str = "INFO"


USAGE = """usage: peg-robot-emulator [key=value ...]

Runs the simulated peg-in-hole task behind the YRC1000 UDP protocol (docs/protocol.md).
  peg-robot-emulator port=10040
  peg-robot-emulator port=10040 clearance_um=50 task.episode.time_limit_s=5
  peg-robot-emulator port=10040 backend=c      # the compiled C controller (controller/)
  peg-robot-emulator port=10040 robot=yrc1000  # a non-ideal cell (docs/robustness.md)
then, in another shell:
  peg-eval env=hardware env.host=127.0.0.1 env.port=10040

SIGUSR1 presses / releases the emulated emergency stop; SIGINT/SIGTERM stop the emulator.

keys: host, port (0: a free port), peer_host (null: any sender), watchdog_periods,
robot_max_force_n, robot_max_torque_nm, session_timeout_s, cell_seed, workspace_xy_mm, workspace_z_min_mm,
workspace_z_max_mm, auth_key_file (a file with the pre-shared key), reply_delay_s (answer this
long after each command arrived), backend (python; c: the compiled controller of
controller/; motoplus: the YRC1000 application on a fake MotoPlus), robot (a robot model:
ideal, yrc1000; docs/robustness.md), clearance_um, task.<group>.<field>
(as env.task.* of env=sim), duration_s, log_level.
"""


def parse_args(argv: list[str]) -> tuple[SimTaskConfig, EmulatorConfig, EmulatorAppConfig]:
    """Hydra-style ``key=value`` overrides onto :class:`EmulatorAppConfig`."""
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    for arg in argv:
        if "=" not in arg:
            raise ValueError(f"argument {arg!r} is invalid: expected key=value (e.g. port=10040)")
    try:
        cfg = OmegaConf.merge(OmegaConf.structured(EmulatorAppConfig), OmegaConf.from_dotlist(argv))
        app = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as e:
        raise ValueError(f"bad override: {e}") from None
    task = app.task
    if app.robot is not None:  # the preset, under the task.robot.* fields given
        from peg_torchrl.envs.cell import RobotModelConfig, robot_model

        preset, default = robot_model(app.robot), RobotModelConfig()
        given = {f.name: getattr(task.robot, f.name) for f in fields(RobotModelConfig)
                 if getattr(task.robot, f.name) != getattr(default, f.name)}
        task = SimTaskConfig.from_overrides(base=task, robot={**asdict(preset), **given})
    if app.clearance_um is not None:
        task = SimTaskConfig.from_overrides(base=task, clearance_um=app.clearance_um)
    emu = EmulatorConfig(**{f.name: getattr(app, f.name) for f in fields(EmulatorConfig)})
    return task, emu, app


def main(argv: Optional[list[str]] = None) -> int:
    """``peg-robot-emulator``: serve until SIGINT/SIGTERM (or ``duration_s``)."""
    import signal
    import sys

    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in argv):
        print(USAGE)
        return 0
    try:
        task, emu_cfg, app = parse_args(argv)
    except ValueError as e:
        print(f"peg-robot-emulator: {e}", file=sys.stderr)
        return 2
    logging.basicConfig(level=app.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        check_cell_latency(task, emu_cfg.watchdog_periods)
        emu_cfg.check_session_timeout(task.episode.control_timestep_s)
    except ValueError as e:
        print(f"peg-robot-emulator: {e}", file=sys.stderr)
        return 2
    if app.backend in ("c", "motoplus"):
        from peg_torchrl.compiled_controller import ControllerBuildError, serve

        try:
            return serve(task, emu_cfg, app.duration_s, app.backend)
        except (ControllerBuildError, ValueError) as e:
            print(f"peg-robot-emulator: {e}", file=sys.stderr)
            return 1
    try:
        emulator = RobotEmulator(task, emu_cfg)
    except (OSError, ValueError) as e:
        print(f"peg-robot-emulator: {e}", file=sys.stderr)
        return 1

    def stop(signum, frame):
        emulator._stop.set()

    def toggle_estop(signum, frame):
        emulator.release_estop() if emulator.estop else emulator.press_estop()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGUSR1, toggle_estop)
    if app.duration_s is not None:
        timer = threading.Timer(app.duration_s, emulator._stop.set)
        timer.daemon = True
        timer.start()
    host, port = emulator.address
    print(f"peg-robot-emulator: listening on {host}:{port} (clearance {task.geometry.clearance_um:g} µm, "
          f"period {emulator.period_s * 1e3:g} ms)", flush=True)
    emulator.serve_forever()
    print(f"peg-robot-emulator: stopped; counters {dict(emulator.counts)}; max |applied wrench| "
          f"{[round(v, 6) for v in emulator.max_abs_applied]} (N, N·m)", flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
