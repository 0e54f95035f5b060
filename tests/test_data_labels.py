"""Labeller on hand-made command sequences, the command mapping, the pacer and the input
devices (keyboard through its key callback, SpaceMouse through a stand-in library)."""

import sys
import types

import numpy as np
import pytest

from peg_torchrl.collection import WrenchLabeller, action_index
from peg_torchrl.collection.devices import (
    DEFAULT_BINDINGS,
    GLFW_KEYS,
    KeyboardDevice,
    ReplayDevice,
    SpaceMouseDevice,
    key_code,
)
from peg_torchrl.collection.teleop import CommandMapping, RatePacer
from peg_torchrl.envs import PegAction, WrenchMapping
from peg_torchrl.envs.config import ActionConfig

P, PW, W, N = PegAction.PUSH, PegAction.PUSH_WIGGLE, PegAction.WIGGLE, PegAction.IDLE


def cmd(fx=0.0, fy=0.0, fz=0.0, mx=0.0, my=0.0, mz=0.0):
    return [fx, fy, fz, mx, my, mz]


# --- labeller ---------------------------------------------------------------------------
@pytest.mark.parametrize("command, label", [
    (cmd(fz=-10), P),                       # the constant downward force alone
    (cmd(fz=-2.0), P),                      # exactly at the push threshold
    (cmd(fz=-1.9), N),                      # below it
    (cmd(fz=+3), N),                        # backing off
    (cmd(fz=-10, fx=0.6), PW),              # lateral force above 0.5 N
    (cmd(fz=-10, fy=-0.6), PW),
    (cmd(fz=-10, fx=0.5), P),               # at the force threshold: not above it
    (cmd(fz=-10, mx=0.006), PW),            # tilt torque above 0.005 N·m
    (cmd(fz=-10, my=-0.006), PW),
    (cmd(fz=-10, mz=0.006), PW),            # yaw torque counts too
    (cmd(fz=-10, mx=0.004, fx=0.4), P),     # everything small
    (cmd(fz=+3, mx=0.02), W),               # wiggle without the downward force
    (cmd(fz=0.0, fx=-2.0), W),
])
def test_single_commands(command, label):
    assert WrenchLabeller(hold_s=0.0).label([command]).tolist() == [int(label)]


def test_wiggle_is_held_after_the_last_swing():
    labeller = WrenchLabeller(hold_s=0.03)  # 3 steps at 100 Hz
    seq = [cmd(fz=-10, fx=1.0)] + [cmd(fz=-10)] * 6 + [cmd(fz=3, mx=-0.01)] + [cmd(fz=3)] * 5
    assert labeller.label(seq).tolist() == [PW, PW, PW, PW, P, P, P, W, W, W, W, N, N]
    # A zero-crossing swing (a person's wiggle) stays one wiggle; pure thresholding splits it.
    t = np.arange(60) * 0.01
    swing = [cmd(fz=-10, mx=0.03 * np.sin(2 * np.pi * 2 * s)) for s in t]
    assert set(WrenchLabeller(hold_s=0.1).label(swing)[2:].tolist()) == {PW}  # from the first swing
    assert P in WrenchLabeller(hold_s=0.0).label(swing).tolist()
    # label() starts each sequence fresh; the streaming call keeps state across calls.
    assert labeller.label([cmd(fz=-10)]).tolist() == [P]
    labeller.reset()
    assert [labeller(c) for c in seq[:2]] == [PW, PW]


def test_labels_mean_what_the_env_does_with_them():
    """The env's own wrenches for push (1) and no push (3) are labelled back to 1 and 3,
    and action_index agrees with the env's tables for all four actions."""
    mapping = WrenchMapping(ActionConfig())
    rng = np.random.RandomState(0)
    labeller = WrenchLabeller(hold_s=0.0)
    assert labeller.label([mapping(int(P), rng), mapping(int(N), rng)]).tolist() == [P, N]
    assert [action_index(True, True), action_index(True, False), action_index(False, True),
            action_index(False, False)] == [PW, P, W, N]
    one_hot = labeller.one_hot([cmd(fz=-10), cmd(fz=3, fx=1)])
    assert one_hot.tolist() == [[0, 1, 0, 0], [0, 0, 1, 0]]


def test_labeller_validates():
    with pytest.raises(ValueError, match="push_threshold_n=0"):
        WrenchLabeller(push_threshold_n=0)
    with pytest.raises(ValueError, match="hold_s=-1"):
        WrenchLabeller(hold_s=-1)
    with pytest.raises(ValueError, match=r"\[T, 6\]"):
        WrenchLabeller().label([[0, 0, -10]])
    with pytest.raises(ValueError, match="6 finite numbers"):
        WrenchLabeller()(cmd(fz=float("nan")))


# --- command mapping and pacing -----------------------------------------------------------
def test_command_mapping_and_its_inverse():
    m = CommandMapping()
    np.testing.assert_allclose(m(np.zeros(6)), cmd(fz=-10))            # the constant downward force
    np.testing.assert_allclose(m([1, -1, 1, 1, -1, 1]), cmd(5, -5, 3, 0.05, -0.05, 0.0))
    np.testing.assert_allclose(m([0.04, 0, -1, 0, 0, 0]), cmd(fz=-10))  # deadzone; z only lifts
    np.testing.assert_allclose(m([0.525, 0, 0, 0, 0, 0])[0], 2.5)       # rescaled past the deadzone
    axes = np.random.default_rng(0).uniform(-1, 1, (50, 6))
    axes[:, 2] = np.abs(axes[:, 2])
    axes[np.abs(axes) <= 0.05] = 0.0
    axes[:, 5] = 0.0  # yaw_torque_nm is 0: yaw cannot be recovered
    np.testing.assert_allclose(m.inverse(m(axes)), axes, atol=1e-12)
    with pytest.raises(ValueError, match="deadzone=1"):
        CommandMapping(deadzone=1.0)


def test_rate_pacer_sleeps_to_the_next_tick_and_resyncs_when_late():
    now = [0.0]
    slept = []

    def sleep(s):
        slept.append(s)
        now[0] += s

    pacer = RatePacer(100.0, clock=lambda: now[0], sleep=sleep)
    pacer.reset()
    for work in (0.002, 0.004, 0.0):
        now[0] += work
        pacer.wait()
    np.testing.assert_allclose(slept, [0.008, 0.006, 0.01], atol=1e-12)
    now[0] += 0.05  # a long stall: no burst of catch-up ticks
    pacer.wait()
    assert pacer.overruns == 1
    pacer.wait()
    assert slept[-1] == pytest.approx(0.01)


# --- devices ----------------------------------------------------------------------------
def test_keyboard_device_through_its_key_callback():
    now = [0.0]
    kb = KeyboardDevice(step=0.5, return_time_s=0.3, clock=lambda: now[0])
    press = kb.key_callback
    press(GLFW_KEYS["RIGHT"])
    press(GLFW_KEYS["UP"])
    press(GLFW_KEYS["UP"])
    press(GLFW_KEYS["UP"])      # clipped at full scale
    press(GLFW_KEYS["DELETE"])  # roll -
    state = kb.read()
    np.testing.assert_allclose(state.axes, [0.5, 1.0, 0.0, -0.5, 0.0, 0.0])
    assert state.events == ()
    now[0] += 0.3  # released: back toward 0 with the 0.3 s time constant
    np.testing.assert_allclose(kb.read().axes[:2], np.array([0.5, 1.0]) * np.exp(-1.0))
    press(key_code("7"))        # downward force off: z = +1
    press(GLFW_KEYS["ENTER"])
    press(key_code("8"))
    press(1234)                 # unbound keys are ignored
    state = kb.read()
    assert state.axes[2] == 1.0 and state.events == ("start", "save", "discard")
    assert kb.read().events == ()  # events are delivered once
    press(key_code("6"))
    press(key_code("7"))
    assert np.all(kb.read().axes == 0.0)
    press(key_code("9"))
    assert kb.read().events == ("quit",)
    assert "ENTER" in kb.help() and "LEFT" in kb.help()


def test_keyboard_bindings_and_key_names():
    kb = KeyboardDevice(bindings={"discard": "F12", "x_plus": "L", "quit": None}, return_time_s=None)
    assert kb.bindings["discard"] == "F12" and kb.bindings["start"] == DEFAULT_BINDINGS["start"]
    kb.press(GLFW_KEYS["F12"])
    kb.press(ord("L"))
    kb.press(key_code("9"))  # quit is unbound
    state = kb.read()
    assert state.events == ("discard",) and state.axes[0] == 0.5
    assert key_code("kp_4") == 324 and key_code("a") == ord("A")
    with pytest.raises(ValueError, match="bindings\\['jump'\\]"):
        KeyboardDevice(bindings={"jump": "J"})
    with pytest.raises(ValueError, match="key='NOPE'"):
        key_code("NOPE")


class _FakeState:
    def __init__(self, axes, buttons):
        self.x, self.y, self.z, self.roll, self.pitch, self.yaw = axes
        self.buttons = buttons


def _fake_pyspacemouse(states, fail=None):
    module = types.ModuleType("pyspacemouse")
    handle = types.SimpleNamespace(closed=False)
    handle.read = lambda: states.pop(0)
    handle.close = lambda: setattr(handle, "closed", True)

    def open_(device=None, device_index=0):
        if fail:
            raise fail
        return handle

    module.open = open_
    return module, handle


def test_spacemouse_device_axes_signs_and_button_edges(monkeypatch):
    states = [_FakeState([0.1, -0.2, 0.3, 0.4, -0.5, 0.6], [0, 0]),
              _FakeState([1.5, 0, 0, 0, 0, 0], [1, 0]),
              _FakeState([0, 0, 0, 0, 0, 0], [1, 0]),   # still held: no new event
              _FakeState([0, 0, 0, 0, 0, 0], [0, 1])]
    module, handle = _fake_pyspacemouse(states)
    monkeypatch.setitem(sys.modules, "pyspacemouse", module)
    with SpaceMouseDevice(axis_signs=[1, -1, 1, 1, 1, 1]) as sm:
        first = sm.read()
        np.testing.assert_allclose(first.axes, [0.1, 0.2, 0.3, 0.4, -0.5, 0.6])
        assert first.events == ()
        second = sm.read()
        assert second.axes[0] == 1.0 and second.events == ("start", "save")
        assert sm.read().events == ()
        assert sm.read().events == ("discard",)
    assert handle.closed


def test_spacemouse_missing_library_or_device_gives_a_clear_message(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyspacemouse", None)  # not installed
    with pytest.raises(RuntimeError, match=r"pip install 'peg-torchrl\[teleop\]'"):
        SpaceMouseDevice().open()
    module, _ = _fake_pyspacemouse([], fail=RuntimeError("No connected or supported devices found."))
    monkeypatch.setitem(sys.modules, "pyspacemouse", module)
    with pytest.raises(RuntimeError, match="no SpaceMouse could be opened.*No connected"):
        SpaceMouseDevice().open()
    with pytest.raises(RuntimeError, match="before open"):
        SpaceMouseDevice().read()


def test_spacemouse_with_the_real_library_and_no_device():
    pytest.importorskip("pyspacemouse")
    with pytest.raises(RuntimeError, match="no SpaceMouse could be opened"):
        SpaceMouseDevice().open()


def test_replay_device_plays_axes_events_then_saves_and_quits():
    axes = np.array([[0.1] * 6, [0.2] * 6, [2.0] * 6])
    dev = ReplayDevice(axes, events={1: "discard", 2: ["start"]})
    reads = [dev.read() for _ in range(6)]
    expected = [("start",), ("discard",), ("start",), ("save",), ("quit",), ("quit",)]
    assert [r.events for r in reads] == expected
    np.testing.assert_allclose(reads[2].axes, 1.0)  # clipped to full scale
    assert np.all(reads[4].axes == 0)
    with pytest.raises(ValueError, match=r"\[N, 6\]"):
        ReplayDevice(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="'jump'"):
        ReplayDevice(np.zeros((3, 6)), events={0: "jump"})
