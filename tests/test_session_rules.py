"""The controller's session and stop rules (docs/protocol.md: Modes, Sequence rules, the
status flags, ``detail``, Watchdogs), packet by packet through real sockets on loopback.

Each test drives a controller from raw UDP senders and reads what it does from its replies
(state, status flags, ``detail``, the applied wrench, the session number): the
``controller`` fixture yields where it listens, so the same tests can run against another
backend (``BACKENDS``; the compiled controller of ``controller/`` through
``peg-robot-emulator backend=c``). The few checks that need the Python emulator's insides
(its counters, an e-stop pressed, a sensor made to fail) say so with ``ctl.emu``.
Then the PC side: a FAULT reply's reason named in the one-line error the hardware env
raises, a SENSOR_FAULT never taken as an observation, COMMISSIONING logged once."""

from __future__ import annotations

import contextlib
import logging
import math
import re
import shutil
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from peg_torchrl.emulator import EmulatorConfig, RobotEmulator, main
from peg_torchrl.envs.actions import N_ACTIONS
from peg_torchrl.envs.config import TaskConfig
from peg_torchrl.robot import ControllerLink, ControllerRefused, LinkConfig
from peg_torchrl.robot.config import GP8_RATED_FORCE_N, outside_box
from peg_torchrl.robot.link import FAULT_ADVICE, fault_message
from peg_torchrl.robot.protocol import (
    FAULT_REASONS,
    ZERO6,
    Command,
    ControllerState,
    Mode,
    PacketError,
    PacketType,
    State,
    Status,
    decode,
    encode_command,
    encode_state,
    fault_reason,
)

ROOT = Path(__file__).resolve().parents[1]
TASK = TaskConfig.from_overrides(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)
START = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
KEY = bytes(range(32))
needs_toolchain = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                     reason="the compiled controller needs make and a C compiler")
#: The backends the packet-level tests run against.
BACKENDS = ["python", pytest.param("c", marks=needs_toolchain)]
#: How long a sender waits for a reply that must come, and for one that must not.
ANSWER_S, SILENCE_S = 2.0, 0.15
TORQUE_MAX_NM = 5.0  # the emulator's default robot_max_torque_nm


# --- the controller under test and raw senders ------------------------------------------


@dataclass
class Controller:
    """A controller listening at ``host:port``; ``emu`` the Python emulator itself (None for
    another backend: tests that need its insides skip then)."""

    host: str
    port: int
    backend: str
    emu: Optional[RobotEmulator] = None
    key: Optional[bytes] = None

    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port

    def needs_emulator(self) -> RobotEmulator:
        if self.emu is None:
            pytest.skip(f"needs the Python emulator's insides (backend {self.backend})")
        return self.emu


@pytest.fixture(params=BACKENDS)
def start_controller(request, tmp_path):
    """``start(**settings)``: a controller with the EmulatorConfig ``settings`` (``key``: a
    pre-shared key), stopped at the end of the test."""
    backend = request.param
    with contextlib.ExitStack() as stack:
        def start(key: Optional[bytes] = None, **settings) -> Controller:
            settings.setdefault("watchdog_periods", 100)
            if key is not None:
                path = tmp_path / f"controller-{len(stack._exit_callbacks)}.key"
                path.write_text(key.hex())
                path.chmod(0o600)
                settings["auth_key_file"] = str(path)
            if backend == "c":  # the compiled controller, in its own process
                from realtime_peers import compiled_controller_process

                from peg_torchrl.envs.config import SimTaskConfig

                config = EmulatorConfig(port=0, **settings)  # refused as the emulator refuses it
                task = SimTaskConfig.from_overrides(base=TASK)
                peer = stack.enter_context(compiled_controller_process(task, config))
                return Controller("127.0.0.1", peer.port, backend=backend, key=key)
            emu = stack.enter_context(RobotEmulator(TASK, EmulatorConfig(port=0, **settings)))
            return Controller(*emu.address, backend=backend, emu=emu, key=key)

        yield start


@pytest.fixture
def controller(start_controller) -> Controller:
    return start_controller()


class Sender:
    """A raw UDP sender on its own local port: commands with the sequence numbers, tags and
    sessions a test picks; the replies that answer them."""

    def __init__(self, ctl: Controller, key: Optional[bytes] = None):
        self.ctl, self.key = ctl, key
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.seq = 0
        self.session = 0

    def close(self) -> None:
        self.sock.close()

    def packet(self, mode: Mode, wrench=ZERO6, start_pose=ZERO6, seq: Optional[int] = None,
               tagged: Optional[bool] = None) -> tuple[int, bytes]:
        """``(seq, bytes)`` of a command: the next seq unless given; tagged when this sender
        holds a key unless ``tagged`` says otherwise."""
        if seq is None:
            self.seq += 1
            seq = self.seq
        key = self.key if tagged is None or tagged else None
        session = 0 if mode == Mode.START_LINK else self.session
        cmd = Command(seq, mode, tuple(wrench), tuple(start_pose), time.monotonic_ns())
        return seq, encode_command(cmd, key, session)

    def send(self, mode: Mode, wrench=ZERO6, start_pose=ZERO6, **kw) -> int:
        seq, data = self.packet(mode, wrench, start_pose, **kw)
        self.sock.sendto(data, self.ctl.address)
        return seq

    def reply(self, echo: int, timeout_s: float = ANSWER_S) -> Optional[State]:
        """The reply answering command ``echo``, or None when none comes within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.sock.settimeout(left)
            try:
                data, addr = self.sock.recvfrom(4096)
            except TimeoutError:
                return None
            if addr != self.ctl.address:
                continue
            try:
                state = decode(data, expect=PacketType.STATE)
            except PacketError:
                continue
            if state.echo_seq == echo:
                return state

    def ask(self, mode: Mode, wrench=ZERO6, start_pose=ZERO6, timeout_s: float = ANSWER_S,
            **kw) -> Optional[State]:
        return self.reply(self.send(mode, wrench, start_pose, **kw), timeout_s)

    def silent(self, mode: Mode, wrench=ZERO6, start_pose=ZERO6, **kw) -> bool:
        """Whether the command goes unanswered (dropped)."""
        return self.ask(mode, wrench, start_pose, timeout_s=SILENCE_S, **kw) is None

    def link(self) -> State:
        st = self.ask(Mode.START_LINK)
        assert st is not None and not st.status & Status.REFUSED, st
        self.session = st.session
        return st

    def ready(self) -> State:
        """Linked (if not yet) and READY at the start pose."""
        if not self.session:
            self.link()
        st = self.ask(Mode.RESET, start_pose=START)
        assert st is not None and st.state == ControllerState.READY, st
        return st


@pytest.fixture
def senders():
    """``make(ctl, key=None)``: a new :class:`Sender`, closed at the end of the test."""
    made = []

    def make(ctl: Controller, key: Optional[bytes] = None) -> Sender:
        made.append(Sender(ctl, key))
        return made[-1]

    yield make
    for s in made:
        s.close()


def norm3(v) -> float:
    return math.sqrt(sum(x * x for x in v))


# --- S1, S2: the session is the owner's until it lapses ----------------------------------


def test_a_foreign_safe_stop_then_start_link_never_takes_the_session(start_controller, senders):
    """Another sender's SAFE_STOP stops the robot and is answered; its START_LINK right after,
    the owner silent for more than the watchdog time, is REFUSED; the owner's next RUN is
    answered (refused: safe-stopped) and its RESET re-arms it."""
    ctl = start_controller(watchdog_periods=3)  # a 30 ms watchdog, a 2 s session timeout
    owner, other = senders(ctl), senders(ctl)
    owner.ready()
    assert owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0)).state == ControllerState.RUNNING
    stopped = other.ask(Mode.SAFE_STOP, seq=1)
    assert stopped is not None and stopped.state == ControllerState.SAFE_STOPPED
    assert stopped.status & Status.SAFE_STOPPED and stopped.applied_wrench == ZERO6
    time.sleep(0.1)  # the owner silent for over three watchdog times
    refused = other.ask(Mode.START_LINK, seq=2)
    assert refused is not None and refused.status & Status.REFUSED
    st = owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0))
    assert st is not None and st.state == ControllerState.SAFE_STOPPED and st.session == owner.session
    assert owner.ask(Mode.RESET, start_pose=START).state == ControllerState.READY
    assert owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0)).state == ControllerState.RUNNING
    assert other.silent(Mode.RUN, (0, 0, -50.0, 0, 0, 0))  # still foreign
    if ctl.emu is not None:
        assert ctl.emu.counts["foreign_safe_stop"] == 1 and ctl.emu.counts["start_link_refused"] == 1


@pytest.mark.parametrize("keyed", [False, True], ids=["plain", "keyed"])
def test_the_owners_replayed_start_link_is_dropped_while_its_session_is_live(start_controller, senders,
                                                                            keyed):
    """A duplicated or replayed START_LINK of the owner (its seq not newer) neither re-keys
    nor resets the live session: the next RUN goes on RUNNING, in the same session. A
    newer START_LINK of the owner re-links (a restarted link)."""
    key = KEY if keyed else None
    ctl = start_controller(key=key)
    owner = senders(ctl, key)
    seq, start_link = owner.packet(Mode.START_LINK)
    owner.sock.sendto(start_link, ctl.address)
    first = owner.reply(seq)
    owner.session = first.session
    owner.ready()
    assert owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0)).state == ControllerState.RUNNING
    owner.sock.sendto(start_link, ctl.address)  # the same bytes again
    assert owner.reply(seq, SILENCE_S) is None
    assert owner.silent(Mode.START_LINK, seq=owner.seq)  # the last seq again
    st = owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0))
    assert st.state == ControllerState.RUNNING and st.session == first.session
    again = owner.ask(Mode.START_LINK)
    assert again is not None and not again.status & Status.REFUSED and again.state == ControllerState.HOLDING
    if ctl.emu is not None:
        assert ctl.emu.counts["old_seq"] == 2 and ctl.emu.counts["start_link"] == 2


def test_the_session_stays_the_owners_past_the_watchdog_time_and_lapses_after_the_timeout(
        start_controller, senders):
    """Silent past its watchdog time (the robot held), the owner still owns the session: a
    newcomer is REFUSED; once silent for session_timeout_s the session lapses, the wrench
    zeroed: the owner's commands go unanswered and the newcomer links, with any seq."""
    ctl = start_controller(watchdog_periods=3, session_timeout_s=0.4)
    owner, newcomer = senders(ctl), senders(ctl)
    owner.ready()
    assert owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0)).state == ControllerState.RUNNING
    time.sleep(0.1)
    refused = newcomer.ask(Mode.START_LINK, seq=1)
    assert refused is not None and refused.status & Status.REFUSED
    st = owner.ask(Mode.HOLD)  # answered: the session is still the owner's
    assert st is not None and st.state == ControllerState.WATCHDOG_HOLD and st.applied_wrench == ZERO6
    time.sleep(0.6)
    if ctl.emu is not None:
        assert ctl.emu.counts["session_timeouts"] == 1 and ctl.emu.peer is None
        assert list(ctl.emu._reference) == list(ZERO6)
    assert owner.silent(Mode.RUN, (0, 0, -5.0, 0, 0, 0))  # not linked any more
    st = newcomer.ask(Mode.START_LINK, seq=1)  # any seq after the lapse
    assert st is not None and not st.status & Status.REFUSED
    assert st.state == ControllerState.WATCHDOG_HOLD  # a latch outlives the session


def test_a_lapsed_session_of_a_ready_controller_goes_idle(start_controller, senders):
    ctl = start_controller(watchdog_periods=3, session_timeout_s=0.1)
    owner = senders(ctl)
    owner.ready()
    time.sleep(0.3)
    st = senders(ctl).ask(Mode.START_LINK, seq=7)
    assert st is not None and not st.status & Status.REFUSED and st.state == ControllerState.HOLDING
    if ctl.emu is not None:
        assert ctl.emu.counts["session_timeouts"] == 1


def test_a_session_timeout_below_the_watchdog_time_is_refused(capsys):
    with pytest.raises(ValueError, match=r"session_timeout_s=0.05 is invalid: expected >= the watchdog time, "
                                         r"watchdog_periods=10 x 10 ms = 0.1 s"):
        RobotEmulator(TASK, EmulatorConfig(port=0, watchdog_periods=10, session_timeout_s=0.05))
    assert main(["port=0", "watchdog_periods=10", "session_timeout_s=0.05"]) == 2
    assert "session_timeout_s=0.05 is invalid" in capsys.readouterr().err
    EmulatorConfig(watchdog_periods=10, session_timeout_s=0.1).check_session_timeout(0.01)  # equal: allowed


# --- S3, S4: SAFE_STOP always honoured; sequence state moved only by the owner's ------------


def test_a_safe_stop_with_no_link_is_answered(controller, senders):
    stopper = senders(controller)
    st = stopper.ask(Mode.SAFE_STOP, seq=12345)
    assert st is not None and st.state == ControllerState.SAFE_STOPPED and st.status & Status.SAFE_STOPPED
    if controller.emu is not None:
        assert controller.emu.counts["stops_unlinked"] == 1
    owner = senders(controller)
    assert owner.link().state == ControllerState.SAFE_STOPPED  # latched until RESET
    assert owner.ready().state == ControllerState.READY


def test_an_untagged_safe_stop_of_the_owner_is_honoured_and_moves_no_seq(start_controller, senders):
    """With a key: the owner's SAFE_STOP without a tag, far ahead in seq, stops the robot but
    moves no sequence state: the owner's next tagged command (its next seq) is accepted."""
    ctl = start_controller(key=KEY)
    owner = senders(ctl, KEY)
    owner.ready()
    assert owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0)).state == ControllerState.RUNNING
    st = owner.ask(Mode.SAFE_STOP, seq=owner.seq + 1000, tagged=False)
    assert st is not None and st.state == ControllerState.SAFE_STOPPED
    st = owner.ask(Mode.RESET, start_pose=START)
    assert st is not None and st.state == ControllerState.READY
    if ctl.emu is not None:
        assert ctl.emu.counts["stops_untracked"] == 1 and ctl.emu.counts["old_seq"] == 0


def test_an_old_safe_stop_of_the_owner_is_honoured_and_moves_no_seq(controller, senders):
    owner = senders(controller)
    owner.ready()
    st = owner.ask(Mode.SAFE_STOP, seq=1)  # the seq of its START_LINK
    assert st is not None and st.state == ControllerState.SAFE_STOPPED
    assert owner.ask(Mode.RESET, start_pose=START).state == ControllerState.READY
    if controller.emu is not None:
        assert controller.emu.counts["stops_untracked"] == 1


def test_the_owners_authentic_newer_safe_stop_moves_the_seq(start_controller, senders):
    ctl = start_controller(key=KEY)
    owner = senders(ctl, KEY)
    owner.ready()
    st = owner.ask(Mode.SAFE_STOP, seq=owner.seq + 10)
    assert st is not None and st.state == ControllerState.SAFE_STOPPED
    assert owner.silent(Mode.RESET, start_pose=START, seq=owner.seq + 5)  # now old
    owner.seq += 10
    assert owner.ask(Mode.RESET, start_pose=START).state == ControllerState.READY
    if ctl.emu is not None:
        assert ctl.emu.counts["stops_untracked"] == 0


# --- T6: norm clamps --------------------------------------------------------------------


def check_norms(owner: Sender, wrench, backend: str) -> State:
    st = owner.ask(Mode.RUN, wrench)
    assert st is not None
    if st.state != ControllerState.RUNNING:  # a wild push faulted the physics, or it was refused
        owner.ready()
        return st
    force, torque = st.applied_wrench[:3], st.applied_wrench[3:]
    assert norm3(force) <= GP8_RATED_FORCE_N * (1 + 1e-12), (wrench, st.applied_wrench)
    assert norm3(torque) <= TORQUE_MAX_NM * (1 + 1e-12), (wrench, st.applied_wrench)
    over = norm3(wrench[:3]) > GP8_RATED_FORCE_N or norm3(wrench[3:]) > TORQUE_MAX_NM
    assert bool(st.status & Status.LIMIT_HIT) == over or backend != "python", (wrench, st.status)
    if backend == "python":  # scaled down, direction kept (a rate limit would change it)
        for sent, applied, limit in ((wrench[:3], force, GP8_RATED_FORCE_N),
                                     (wrench[3:], torque, TORQUE_MAX_NM)):
            scale = min(1.0, limit / norm3(sent)) if norm3(sent) else 1.0
            assert applied == pytest.approx([v * scale for v in sent], rel=1e-12, abs=1e-12)
    return st


DIAGONALS = [(s * f, s * f, s * f, s * t, -s * t, s * t) for s in (1, -1) for f, t in
             ((50.0, 3.0), (78.45, 5.0), (200.0, 20.0), (45.3, 2.9))]


def test_no_run_applies_more_than_the_rated_force_norm_sweep(controller, senders):
    """Per-axis clamps would let a diagonal push reach sqrt(3) x the rated force."""
    owner = senders(controller)
    owner.ready()
    for wrench in DIAGONALS:
        check_norms(owner, wrench, controller.backend)
    check_applied_norms(controller)
    if controller.emu is not None:
        assert controller.emu.max_applied_force_norm_n > 70.0  # the sweep reached the limit


def check_applied_norms(controller: Controller) -> None:
    """The Python emulator's record of every applied wrench: within the rated norms."""
    if controller.emu is not None:
        assert controller.emu.max_applied_force_norm_n <= GP8_RATED_FORCE_N * (1 + 1e-12)
        assert controller.emu.max_applied_torque_norm_nm <= TORQUE_MAX_NM * (1 + 1e-12)


component = st.floats(-400.0, 400.0, allow_nan=False)
torque_component = st.floats(-40.0, 40.0, allow_nan=False)
wrenches = st.tuples(component, component, component, torque_component, torque_component, torque_component)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sequence=st.lists(wrenches, min_size=1, max_size=4))
def test_no_packet_sequence_applies_more_than_the_rated_norms(controller, senders, sequence):
    """Random RUN sequences (the compiled core's own clamp is proven over any sequence through
    ctypes in test_safety_properties.py; its process gets the sweep above)."""
    if controller.backend != "python":
        pytest.skip("the compiled core: hypothesis through ctypes (test_safety_properties.py)")
    owner = controller.__dict__.setdefault("owner", senders(controller))  # one owner for every example
    owner.ready()
    for wrench in sequence:
        check_norms(owner, wrench, controller.backend)
    check_applied_norms(controller)


# --- T5: the RESET target's orientation --------------------------------------------------


@pytest.mark.parametrize("pose, ok", [
    ((0.0, 0.0, 1.0, 10.0, -10.0, 90.0), True),
    ((0.0, 0.0, 1.0, 10.5, 0.0, 0.0), False),
    ((0.0, 0.0, 1.0, 0.0, -11.0, 0.0), False),
    ((0.0, 0.0, 1.0, 0.0, 0.0, 91.0), False),
    ((0.0, 0.0, 1.0, 0.0, 0.0, -120.0), False),
])
def test_a_reset_target_tilted_or_turned_too_far_is_refused(controller, senders, pose, ok):
    owner = senders(controller)
    owner.link()
    st = owner.ask(Mode.RESET, start_pose=pose)
    assert st is not None
    if ok:
        assert st.state == ControllerState.READY and not st.status & Status.LIMIT_HIT
    else:
        assert st.state != ControllerState.READY and st.status & Status.LIMIT_HIT


def test_outside_box_bounds_the_orientation_only_when_asked():
    tilted = [0.0, 0.0, 1.0, 30.0, 0.0, 170.0]
    assert outside_box(tilted, 5.0, -25.0, 20.0) is None  # the PC's workspace: position only
    assert "max_tilt_deg=±10 deg" in outside_box(tilted, 5.0, -25.0, 20.0, tilt_deg=10.0)
    assert "yaw = 170 deg lies outside ±90 deg" in outside_box(tilted, 5.0, -25.0, 20.0, yaw_deg=90.0)


# --- T9, T8: e-stop, sensor fault (the Python emulator's insides) -------------------------


def test_an_estop_zeroes_the_reference_and_latches_a_safe_stop(controller, senders):
    emu = controller.needs_emulator()
    owner = senders(controller)
    owner.ready()
    assert owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0)).state == ControllerState.RUNNING
    emu.press_estop()
    assert list(emu._reference) == list(ZERO6)
    st = owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0))
    assert st.state == ControllerState.SAFE_STOPPED and st.status & Status.ESTOP
    assert st.applied_wrench == ZERO6
    st = owner.ask(Mode.RESET, start_pose=START)
    assert st.state == ControllerState.SAFE_STOPPED and st.status & Status.ESTOP  # refused
    emu.release_estop()
    assert owner.ask(Mode.RESET, start_pose=START).state == ControllerState.READY


def test_a_non_finite_reading_is_a_sensor_fault_with_zeros(controller, senders, monkeypatch):
    emu = controller.needs_emulator()
    owner = senders(controller)
    owner.ready()
    nan6 = (math.nan,) * 6
    monkeypatch.setattr(emu.task, "readings", lambda physics: (nan6, (0.0, 0.0, math.inf, 0, 0, 0)))
    st = owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0))
    assert st.state == ControllerState.FAULT and st.status & Status.FAULT and st.status & Status.SENSOR_FAULT
    assert fault_reason(st.detail) == "sensor" and st.pose == ZERO6 and st.wrench == ZERO6
    assert st.applied_wrench == ZERO6  # held
    assert fault_reason(owner.ask(Mode.HOLD).detail) == "sensor"  # every FAULT reply names it
    monkeypatch.undo()
    st = owner.ask(Mode.RESET, start_pose=START)
    assert st.state == ControllerState.READY and st.detail == 0 and not st.status & Status.SENSOR_FAULT


def test_a_physics_failure_is_a_platform_fault(controller, senders, monkeypatch):
    emu = controller.needs_emulator()
    owner = senders(controller)
    owner.ready()
    after_step = emu.task.after_step

    def failing(physics):
        after_step(physics)
        emu.task.physics_error = True  # as a solver failure or a deep penetration sets it

    monkeypatch.setattr(emu.task, "after_step", failing)
    st = owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0))
    assert st.state == ControllerState.FAULT and fault_reason(st.detail) == "platform"
    assert not st.status & Status.SENSOR_FAULT


# --- the protocol: the contract of the C headers -----------------------------------------


def header(name: str) -> str:
    return (ROOT / "controller" / "include" / "peg" / name).read_text()


def test_fault_reasons_are_the_c_cores_in_order():
    body = re.search(r"typedef enum \{(.*?)\} peg_fault;", header("core.h"), re.S).group(1)
    names = re.findall(r"PEG_FAULT_(\w+)", body)
    assert tuple(n.lower() for n in names) == FAULT_REASONS
    assert set(FAULT_ADVICE) == set(FAULT_REASONS) - {"none"}
    assert fault_reason(len(FAULT_REASONS)) == f"#{len(FAULT_REASONS)}"


def test_status_bits_are_the_c_headers_and_decode_takes_them():
    flags = dict(re.findall(r"PEG_STATUS_(\w+) = (\d+)u", header("protocol.h")))
    assert {name: int(v) for name, v in flags.items()} == {s.name: int(s) for s in Status if s}
    everything = int(re.search(r"PEG_STATUS_ALL 0x([0-9A-Fa-f]+)u", header("protocol.h")).group(1), 16)
    for bits in (Status.SENSOR_FAULT, Status.SERVO_OFF, Status.ALARM, Status.COMMISSIONING, everything):
        back = decode(encode_state(State(seq=1, echo_seq=1, state=ControllerState.FAULT, status=bits)))
        assert back.status == bits
    with pytest.raises(PacketError) as e:
        decode(encode_state(State(seq=1, echo_seq=1, state=ControllerState.IDLE, status=everything + 1)))
    assert e.value.reason == "value"


def test_the_protocol_doc_lists_every_status_bit_and_fault_reason():
    doc = (ROOT / "docs" / "protocol.md").read_text()
    bits = {(int(v), name) for v, name in re.findall(r"^\| \d+ \| (\d+) \| `(\w+)` \|", doc, re.M)}
    assert bits == {(int(s), s.name) for s in Status if s}
    table = doc.split("### FAULT reasons")[1].split("\n## ")[0]
    rows = re.findall(r"^\| (\d+) \| `(\w+)` \|", table, re.M)
    assert [(int(code), name) for code, name in rows] == list(enumerate(FAULT_REASONS))


# --- the PC side: a fault's reason in one line ---------------------------------------------


class FakeController:
    """A controller that links, then answers RESET (and RUN) as ``answer(cmd)`` says:
    ``(state, status, detail)``."""

    def __init__(self, answer):
        self.answer = answer
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2)
        self.sock.close()

    def _serve(self):
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(4096)
                cmd = decode(data, expect=PacketType.COMMAND)
            except (TimeoutError, PacketError):
                continue
            holding = cmd.mode in (Mode.START_LINK, Mode.HOLD, Mode.SAFE_STOP, Mode.STOP_LINK)
            state, status, detail = (ControllerState.HOLDING, Status.NONE, 0) if holding else self.answer(cmd)
            self.seq += 1
            reply = State(seq=self.seq, echo_seq=cmd.seq, state=state, status=status, detail=detail,
                          applied_wrench=cmd.wrench if state == ControllerState.RUNNING else ZERO6,
                          session=7, t_echo_ns=cmd.t_send_ns)
            with contextlib.suppress(OSError):
                self.sock.sendto(encode_state(reply), addr)


def hardware_env(port):
    from peg_torchrl.envs.hardware import HardwareEnv

    return HardwareEnv(TASK, host="127.0.0.1", port=port,
                       link=dict(realtime=False, watchdog_periods=100, reply_timeout_s=0.5))


def faulted(reason):
    code = FAULT_REASONS.index(reason)
    return lambda cmd: (ControllerState.FAULT, Status.FAULT, code)


FORCE_SCALE_LINE = ('the controller refused force control: its force scale is not set (controller setting '
                    'counts_per_n / PEG_FCS_COUNTS_PER_N): measure it in commissioning mode '
                    '(docs/controller.md, "Force units")')


@pytest.mark.parametrize("reason, says", [
    ("force_scale", f"^{re.escape(FORCE_SCALE_LINE)}$"),
    ("off_target", "ended away from the RESET target: check the taught hole frame"),
    ("impedance_setting", "refused force control: an impedance coefficient .*PEG_IMP_M"),
    ("tool_frame", "refused force control: its tool or user frame number .*tool 1"),
    ("servo_off", "servo power is off: switch it on at the pendant"),
    ("alarm", "has an alarm: read and clear it at the pendant"),
    ("force_disagrees", "measured Fz does not balance the reference.*counts_per_n.*commissioning mode"),
    ("move", "could not start the move"),
])
def test_a_fault_at_reset_names_its_reason_in_one_line(reason, says):
    with FakeController(faulted(reason)) as fake:
        env = hardware_env(fake.port)
        try:
            with pytest.raises(ControllerRefused, match=says) as e:
                env.reset()
        finally:
            env.close()
    assert "\n" not in str(e.value)


def test_servo_off_or_an_alarm_without_a_fault_is_named_too():
    for bit, reason in ((Status.SERVO_OFF, "servo_off"), (Status.ALARM, "alarm")):
        with FakeController(lambda cmd, bit=bit: (ControllerState.HOLDING, bit, 0)) as fake:
            env = hardware_env(fake.port)
            try:
                with pytest.raises(ControllerRefused) as e:
                    env.reset()
            finally:
                env.close()
        assert str(e.value) == "the controller " + FAULT_ADVICE[reason]


def episode_controller(run_answer):
    """READY on RESET, ``run_answer(cmd)`` on RUN."""
    def answer(cmd):
        if cmd.mode == Mode.RESET:
            return ControllerState.READY, Status.AT_START, 0
        return run_answer(cmd)
    return FakeController(answer)


def test_a_sensor_fault_mid_episode_raises_and_is_never_an_observation():
    import torch

    with episode_controller(lambda cmd: (ControllerState.FAULT, Status.FAULT | Status.SENSOR_FAULT,
                                         FAULT_REASONS.index("sensor"))) as fake:
        env = hardware_env(fake.port)
        try:
            td = env.reset()
            with pytest.raises(ControllerRefused, match=r"^the controller stopped: a measurement failed "
                                                         r"\(SENSOR_FAULT"):
                env.step(td.set("action", torch.nn.functional.one_hot(torch.tensor(0), N_ACTIONS)))
        finally:
            env.close()


def test_the_controllers_own_stop_mid_episode_ends_it_as_a_fault():
    import torch

    with episode_controller(faulted("workspace")) as fake:
        env = hardware_env(fake.port)
        try:
            td = env.step(env.reset().set("action", torch.nn.functional.one_hot(torch.tensor(0), N_ACTIONS)))
            assert bool(td["next", "truncated"]) and float(td["next", "physics_error"]) == 1.0
            assert env.controller_faults == 1 and env.safety_stops == []
        finally:
            env.close()


def test_a_controller_in_commissioning_mode_is_logged_once_per_link(caplog):
    def running(cmd):
        if cmd.mode == Mode.RESET:
            return ControllerState.READY, Status.AT_START | Status.COMMISSIONING, 0
        return ControllerState.RUNNING, Status.COMMISSIONING, 0

    with FakeController(running) as fake:
        with caplog.at_level(logging.WARNING, logger="peg_torchrl.hardware.link"):
            for _ in range(2):
                with ControllerLink("127.0.0.1", fake.port, 0.01, LinkConfig(realtime=False)) as link:
                    link.start()
                    link.exchange(Mode.RESET, start_pose=START)
                    for _ in range(3):
                        link.exchange(Mode.RUN, (0, 0, -1.0, 0, 0, 0))
    said = [r.getMessage() for r in caplog.records if "commissioning mode" in r.getMessage()]
    assert len(said) == 2 and "force scale is provisional" in said[0]  # once for each of the two links


def test_a_link_of_this_process_takes_over_an_idle_ones_session_not_a_running_ones(controller):
    """The controller keeps a session for its 2 s timeout: a second link of the same process
    (the trainer's evaluation env after its training env) closes the first one's session
    when that one is idle (its episode held), and is refused while it drives one."""
    loose = dict(realtime=False, watchdog_periods=100, reply_timeout_s=0.5)
    first = ControllerLink(*controller.address, 0.01, LinkConfig(**loose))
    second = ControllerLink(*controller.address, 0.01, LinkConfig(**loose, connect_timeout_s=0.3))
    with first, second:
        first.start()
        first.exchange(Mode.RESET, start_pose=START)
        first.exchange(Mode.RUN, (0, 0, -1.0, 0, 0, 0))
        with pytest.raises(ControllerRefused, match="a live session belongs to another sender"):
            second.start()  # the first one mid-episode
        first.exchange(Mode.HOLD)  # its episode ended
        t = time.monotonic()
        assert not second.start().status & Status.REFUSED
        assert time.monotonic() - t < 0.3 and not first.started
        assert second.exchange(Mode.RESET, start_pose=START).state == ControllerState.READY
        second.exchange(Mode.HOLD)
        assert first.start().state == ControllerState.HOLDING and not second.started  # and back
    if controller.emu is not None:
        assert controller.emu.counts["stop_link"] >= 1


def test_fault_message_of_an_unknown_reason():
    st = State(seq=1, echo_seq=1, state=ControllerState.FAULT, status=Status.FAULT, detail=200)
    assert fault_message(st) == ("the controller reports FAULT (reason #200): see the controller's log, "
                                 "then reset")
