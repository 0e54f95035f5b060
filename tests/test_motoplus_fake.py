"""The YRC1000 application (controller/motoplus/peg_motoplus.c) on the fake MotoPlus library
(controller/linux/fake_motoplus.c), packet by packet from raw UDP senders.

The fake's clock is its tick count (4 ms ticks, never skipped), and both the application
and the fake print their events with tick stamps on stdout: every timing here is measured
in those ticks, not in wall-clock time, so a loaded machine slows the runs down but does not
change what they measure. Where no public source fixes the API's behaviour, the fake takes
each plausible reading as an option (the force scales of the reference and of the sensor),
and the application is run under each."""

from __future__ import annotations

import contextlib
import math
import re
import shutil
import subprocess
import threading
import time
from pathlib import Path
from typing import Optional

import pytest
from test_session_rules import Controller, Sender

from peg_torchrl.robot.config import GP8_RATED_FORCE_N
from peg_torchrl.robot.protocol import FAULT_REASONS, ZERO6, ControllerState, Mode, Status

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                reason="no C toolchain (.ci/run installs gcc and make)")

CONTROLLER = Path(__file__).resolve().parents[1] / "controller"
TICK_MS = 4
WATCHDOG_MS = 30  # the application's watchdog: 3 periods of 10 ms
START = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
ON_SURFACE = (12.0, 0.0, 1.0, 0.0, 0.0, 0.0)  # the whole peg over the block's top face
WAIT_S = 20.0  # a bound on waiting for an event that must come (never a measurement)


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> Path:
    from peg_torchrl.compiled_controller import write_model
    from peg_torchrl.envs.config import SimTaskConfig

    task = SimTaskConfig.from_overrides(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)
    return write_model(task, tmp_path_factory.mktemp("model") / "task.mjb")


@pytest.fixture(scope="module")
def binary() -> Path:
    from peg_torchrl.compiled_controller import build

    return build("motoplus")


@pytest.fixture(scope="module")
def unscaled_binary(tmp_path_factory) -> Path:
    """The application built without PEG_FCS_COUNTS_PER_N / _NM (MOTOPLUS_SCALE empty)."""
    import mujoco

    from peg_torchrl.compiled_controller import mujoco_library

    out = tmp_path_factory.mktemp("unscaled")
    mujoco_dir = Path(mujoco.__file__).resolve().parent
    run = subprocess.run(["make", "-C", str(CONTROLLER), f"BUILD={out}", f"MUJOCO_DIR={mujoco_dir}",
                          f"MUJOCO_LIB={mujoco_library(mujoco_dir)}", "MOTOPLUS_SCALE=", "motoplus-sim"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    return out / "peg-motoplus-sim"


class Fake:
    """A running fake MotoPlus: its stdout collected line by line (a thread), ``port``."""

    def __init__(self, args: list[str]):
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self.cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()
        self.port = int(self.wait(r"listening on 127\.0\.0\.1:(\d+)").group(1))
        self.ctl = Controller("127.0.0.1", self.port, backend="motoplus")

    def _read(self) -> None:
        for line in self.proc.stdout:
            with self.cond:
                self.lines.append(line.rstrip("\n"))
                self.cond.notify_all()
        with self.cond:
            self.lines.append("<eof>")
            self.cond.notify_all()

    def find(self, pattern: str) -> list[re.Match]:
        with self.cond:
            return [m for m in map(re.compile(pattern).search, self.lines) if m]

    def wait(self, pattern: str, count: int = 1, timeout_s: float = WAIT_S) -> re.Match:
        """The ``count``-th line matching ``pattern`` (waiting for it)."""
        rx, deadline = re.compile(pattern), time.monotonic() + timeout_s
        with self.cond:
            while True:
                found = [m for m in map(rx.search, self.lines) if m]
                if len(found) >= count:
                    return found[count - 1]
                left = deadline - time.monotonic()
                if left <= 0 or (self.lines and self.lines[-1] == "<eof>"):
                    raise AssertionError(f"no {pattern!r} (x{count}) in {self.lines[-30:]!r}")
                self.cond.wait(left)

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.terminate()
        self.proc.wait(timeout=10)
        self.wait("<eof>")
        return "\n".join(self.lines)


@pytest.fixture
def start_fake(binary, model):
    """``start(*options, binary=None)``: a fake MotoPlus running the application."""
    with contextlib.ExitStack() as stack:
        def start(*options: str, program: Optional[Path] = None) -> Fake:
            fake = Fake([str(program or binary), "--model", str(model), "--port", "0", *options])
            stack.callback(fake.stop)
            return fake

        yield start


@pytest.fixture
def sender():
    made = []

    def make(fake: Fake) -> Sender:
        made.append(Sender(fake.ctl))
        return made[-1]

    yield make
    for s in made:
        s.close()


def ready_at(s: Sender, pose, timeout_s: float = WAIT_S):
    """RESET to ``pose``, resent until the move has ended (READY, or anything but MOVING)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = s.ask(Mode.RESET, start_pose=pose)
        if st is not None and st.state != ControllerState.MOVING:
            return st
        time.sleep(0.02)
    raise AssertionError(f"still moving to {pose} after {timeout_s} s")


def end_imp_calls(fake: Fake) -> int:
    return len(fake.find(r"fake: tick \d+: mpFcsEndImp"))


# --- the clock: mpGetRtc() is a tick length, and the watchdog holds in ticks -------------------


def test_a_cut_link_holds_within_the_watchdog_time_counted_in_ticks(start_fake, sender):
    """mpGetRtc() is the tick's length (4 ms), logged at start, and the application's clock is
    the ticks it counts: with the link cut mid-run, its own log shows the hold, and
    impedance control ended, within 30 ms (7 ticks) of the last command, never at it."""
    fake = start_fake()
    assert fake.wait(r"peg: start: mpGetRtc\(\) = (\d+) ms per tick").group(1) == str(TICK_MS)
    s = sender(fake)
    s.link()
    assert ready_at(s, START).state == ControllerState.READY
    for _ in range(5):
        st = s.ask(Mode.RUN, (0.0, 0.0, -5.0, 0.0, 0.0, 0.0))
        assert st is not None and st.state == ControllerState.RUNNING
    # the link cut: nothing more is sent
    hold = fake.wait(r"peg: tick (\d+): watchdog hold \(last command at tick (\d+)\)")
    at, last = int(hold.group(1)), int(hold.group(2))
    assert 0 < (at - last) * TICK_MS <= WATCHDOG_MS, hold.group(0)
    off = fake.wait(r"peg: tick (\d+): impedance off")
    assert int(off.group(1)) == at  # the same tick: the force goes with the hold
    st = s.ask(Mode.HOLD)
    assert st.state == ControllerState.WATCHDOG_HOLD and st.applied_wrench == ZERO6


def test_session_numbers_differ_across_a_restart_with_the_same_variables(start_fake, sender, tmp_path):
    """The boot counter lives in a D variable (the fake keeps it in --variables): a second
    boot with the same variables gives other session numbers than the first."""
    variables = tmp_path / "variables.txt"
    sessions = []
    for boot in (1, 2):
        fake = start_fake("--variables", str(variables))
        assert fake.wait(r"peg: start: boot (\d+)").group(1) == str(boot)
        s = sender(fake)
        first = s.link().session
        s.seq += 1
        again = s.link().session  # a newer START_LINK of the owner: a new session
        sessions += [first, again]
        assert first >> 16 == boot and again == first + 1
        fake.stop()
    assert len(set(sessions)) == 4
    assert "D090 2" in variables.read_text()


def test_a_foreign_safe_stop_then_start_link_never_takes_the_session(start_fake, sender):
    """Another sender's SAFE_STOP stops the robot (impedance control ended); its START_LINK
    after more than the watchdog time (counted in the application's ticks) is REFUSED."""
    fake = start_fake()
    owner, other = sender(fake), sender(fake)
    owner.link()
    ready_at(owner, START)
    assert owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0)).state == ControllerState.RUNNING
    stopped = other.ask(Mode.SAFE_STOP, seq=1)
    assert stopped.state == ControllerState.SAFE_STOPPED and stopped.applied_wrench == ZERO6
    fake.wait(r"peg: tick (\d+): safe stop")
    fake.wait(r"peg: tick (\d+): impedance off")
    # the other sender's START_LINKs, until the application's own clock (the replies'
    # t_send_ns: its ticks times 4 ms) is three watchdog times past the stop: all refused
    seq, deadline = 2, time.monotonic() + WAIT_S
    while True:
        refused = other.ask(Mode.START_LINK, seq=seq)
        assert refused is not None and refused.status & Status.REFUSED, refused
        if refused.t_send_ns - stopped.t_send_ns > 3 * WATCHDOG_MS * 1_000_000:
            break
        assert time.monotonic() < deadline
        seq += 1
        time.sleep(0.02)
    st = owner.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0))
    assert st.state == ControllerState.SAFE_STOPPED and st.session == owner.session


# --- RESET restarts the move; READY only at the pose asked for --------------------------------


def test_a_reset_to_a_new_pose_mid_move_ends_ready_at_the_new_pose(start_fake, sender):
    """A RESET far away (a move of many ticks at 10 mm/s), then, mid-move, a RESET to another
    pose (tilted and turned): the first move is dropped and the reply READY comes at the
    second pose, as read back from the fake's arm (orientation composed with rx 180)."""
    fake = start_fake()
    s = sender(fake)
    s.link()
    far, near = (20.0, -10.0, 30.0, 0.0, 0.0, 0.0), (-3.0, 2.0, 2.0, 4.0, -3.0, 10.0)
    st = s.ask(Mode.RESET, start_pose=far)
    assert st.state == ControllerState.MOVING
    fake.wait(r"fake: tick \d+: MOVL 1: ")
    assert not fake.find(r"MOVL \d arrived")  # the lift alone takes 29 mm at 10 mm/s
    st = ready_at(s, near)
    assert st.state == ControllerState.READY, (st, FAULT_REASONS[st.detail])
    for got, want in zip(st.pose[:3], near[:3]):
        assert abs(got - want) <= 0.1
    for got, want in zip(st.pose[3:], near[3:]):
        assert abs(got - want) <= 0.1
    assert len(fake.find(r"fake: tick \d+: mpFcsStartImp")) == 1  # only at the new pose


# --- stops and faults end impedance control ---------------------------------------------------


def test_every_stop_state_ends_impedance_control(start_fake, sender):
    """HOLD, SAFE_STOP, the watchdog, and a fault (a failed mpFcsSetReferenceForce, the
    fake's --fail-reference-after) each end impedance control: one mpFcsEndImp each, and
    the application's log says so."""
    fake = start_fake("--fail-reference-after", "40")
    s = sender(fake)
    s.link()
    expected = 0
    for stop in ("hold", "safe_stop", "watchdog", "fault"):
        assert ready_at(s, START).state == ControllerState.READY
        assert end_imp_calls(fake) == expected
        if stop == "fault":
            for _ in range(60):
                st = s.ask(Mode.RUN, (0, 0, -2.0, 0, 0, 0))
                if st.state == ControllerState.FAULT:
                    break
            assert st.state == ControllerState.FAULT and FAULT_REASONS[st.detail] == "reference"
            fake.wait(r"peg: tick \d+: fault reference")
        else:
            assert s.ask(Mode.RUN, (0, 0, -2.0, 0, 0, 0)).state == ControllerState.RUNNING
            if stop == "hold":
                assert s.ask(Mode.HOLD).state == ControllerState.HOLDING
            elif stop == "safe_stop":
                assert s.ask(Mode.SAFE_STOP).state == ControllerState.SAFE_STOPPED
            else:
                fake.wait(r"peg: tick \d+: watchdog hold", 1)
        expected += 1
        fake.wait(r"fake: tick \d+: mpFcsEndImp", expected)
        assert end_imp_calls(fake) == expected
        fake.wait(r"peg: tick \d+: impedance off", expected)


def test_an_impedance_start_failure_is_a_fault(start_fake, sender):
    """mpFcsStartImp failing at the end of the move (the fake's --fail-start-imp): FAULT impedance."""
    fake = start_fake("--fail-start-imp", "1")
    s = sender(fake)
    s.link()
    assert s.ask(Mode.RESET, start_pose=START).state == ControllerState.MOVING
    fake.wait(r"peg: tick \d+: fault impedance")
    st = s.ask(Mode.HOLD)  # a fault stays latched: the reply says why
    assert st.state == ControllerState.FAULT and FAULT_REASONS[st.detail] == "impedance"
    assert not fake.find(r"fake: tick \d+: mpFcsStartImp \d+: impedance on")


# --- the force scale -----------------------------------------------------------------------------


def test_a_build_without_a_force_scale_refuses_force_control_and_raises_an_alarm(start_fake, sender,
                                                                                  unscaled_binary):
    fake = start_fake(program=unscaled_binary)
    alarm = fake.wait(r"fake: tick \d+: alarm (\d+)\[\d+\]: (.*)")
    assert 8000 <= int(alarm.group(1)) <= 8999 and alarm.group(2) == "PEG FORCE SCALE NOT SET"
    s = sender(fake)
    s.link()
    st = s.ask(Mode.RESET, start_pose=START)
    assert st.state == ControllerState.FAULT and FAULT_REASONS[st.detail] == "force_scale"
    assert s.ask(Mode.RUN, (0, 0, -5.0, 0, 0, 0)).state == ControllerState.FAULT
    assert not fake.find(r"mpFcsStartImp")


def push_on_surface(s: Sender, periods: int, fz: float = -10.0):
    """RUNs of a steady push against the block's top face; the replies."""
    replies = []
    for _ in range(periods):
        st = s.ask(Mode.RUN, (0.0, 0.0, fz, 0.0, 0.0, 0.0))
        replies.append(st)
        if st.state != ControllerState.RUNNING:
            break
    return replies


@pytest.mark.parametrize("sensor_counts", [100.0, 300.0, 10.0], ids=["one-scale", "sensor-x3", "sensor-x0.1"])
def test_a_sensor_scale_unlike_the_references_is_caught_by_a_steady_push(start_fake, sender, sensor_counts):
    """The two plausible readings of the force API: reference and sensor data in one scale
    (the push reads back its own force), or in different ones. Under the second, a steady
    push against the surface ends in FAULT force_disagrees within a bounded number of
    periods, instead of pushing on with a force the application cannot see."""
    fake = start_fake("--true-counts-per-n", "100", "--sensor-counts-per-n", repr(sensor_counts))
    s = sender(fake)
    s.link()
    assert ready_at(s, ON_SURFACE).state == ControllerState.READY
    replies = push_on_surface(s, 150)
    last = replies[-1]
    if sensor_counts == 100.0:
        assert last.state == ControllerState.RUNNING and len(replies) == 150
        assert abs(last.wrench[2] - 10.0) < 1.0  # settled: the surface pushes back 10 N
    else:
        assert last.state == ControllerState.FAULT and FAULT_REASONS[last.detail] == "force_disagrees", last
        assert len(replies) < 150
        fake.wait(r"peg: tick \d+: fault force_disagrees")
        fake.wait(r"fake: tick \d+: mpFcsEndImp")


def test_no_packet_sequence_applies_more_than_the_rated_force_norm(start_fake, sender):
    """Ten times the limits, on every axis, in every direction: the fake's robot never gets
    more than the rated force norm (78.45 N, measured in the fake's own newtons)."""
    fake = start_fake()
    s = sender(fake)
    s.link()
    assert ready_at(s, ON_SURFACE).state == ControllerState.READY
    big = 10.0 * GP8_RATED_FORCE_N
    for signs in ((1, 1, -1), (-1, -1, 1)):
        for _ in range(8):
            st = s.ask(Mode.RUN, (signs[0] * big, signs[1] * big, signs[2] * big, 50.0, -50.0, 50.0))
            if st.state != ControllerState.RUNNING:
                break
            assert math.hypot(*st.applied_wrench[:3]) <= GP8_RATED_FORCE_N + 1e-9
        if st.state != ControllerState.RUNNING:
            assert ready_at(s, ON_SURFACE).state == ControllerState.READY
    out = fake.stop()
    norm = float(re.search(r"max applied force norm ([0-9.eE+-]+) N", out).group(1))
    assert 0.0 < norm <= GP8_RATED_FORCE_N + 1e-6
