"""Teleoperation input devices behind one small interface.

A device is read once per control step and returns a :class:`DeviceState`: six axes in
[-1, 1] (``x, y, z, roll, pitch, yaw``, what a 3Dconnexion SpaceMouse reports) and the
events since the last read (``start``, ``save``, ``discard``, ``quit``). The teleop loop
maps the axes to a wrench (:class:`~peg_torchrl.collection.teleop.CommandMapping`).

- :class:`KeyboardDevice`: keys pressed in MuJoCo's viewer (its ``key_callback``).
- :class:`SpaceMouseDevice`: a SpaceMouse through ``pyspacemouse`` (optional extra
  ``peg-torchrl[teleop]``; needs the system hidapi library).
- :class:`ReplayDevice`: plays back a recorded stream of axes and events; it drives the
  whole teleop loop headless, without a viewer or a person.
"""

from __future__ import annotations

import abc
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
EVENTS = ("start", "save", "discard", "quit")


@dataclass
class DeviceState:
    """One reading: ``axes`` [6] in [-1, 1] and the ``events`` since the last reading."""

    axes: np.ndarray = field(default_factory=lambda: np.zeros(6))
    events: tuple = ()


class InputDevice(abc.ABC):
    """A teleoperation input. Use as a context manager (``open`` / ``close``)."""

    #: a callable for the viewer's ``key_callback`` (keyboard devices), else ``None``
    key_callback: Optional[Callable[[int], None]] = None
    name = "device"

    def open(self) -> InputDevice:
        return self

    def close(self) -> None:  # noqa: B027 - optional hook, most devices hold nothing
        return None

    @abc.abstractmethod
    def read(self) -> DeviceState:
        """The current axes and the events since the previous call."""

    def help(self) -> str:
        """One line per control, shown in the viewer."""
        return ""

    def __enter__(self) -> InputDevice:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


# --- keyboard ---------------------------------------------------------------------------
#: GLFW key codes (what MuJoCo's viewer passes to ``key_callback``) of the named keys;
#: a printable key is its upper-case character ("A", "7").
GLFW_KEYS = {
    "SPACE": 32, "ESCAPE": 256, "ENTER": 257, "TAB": 258, "BACKSPACE": 259, "INSERT": 260,
    "DELETE": 261, "RIGHT": 262, "LEFT": 263, "DOWN": 264, "UP": 265, "PAGE_UP": 266,
    "PAGE_DOWN": 267, "HOME": 268, "END": 269, "KP_ENTER": 335,
    **{f"F{i}": 289 + i for i in range(1, 13)},
    **{f"KP_{i}": 320 + i for i in range(10)},
}

#: Default bindings, control -> key. They avoid the keys MuJoCo's viewer acts on
#: (Space pauses, Backspace resets, letters toggle visual flags, 0-5 geom groups).
#: Controls: ``<axis>_plus``/``<axis>_minus`` nudge an axis, ``lift`` toggles the
#: downward force, ``centre`` zeroes the axes, and the events.
CONTROLS = tuple(f"{a}_{s}" for a in AXES for s in ("plus", "minus")) + ("lift", "centre") + EVENTS
DEFAULT_BINDINGS = {
    "x_minus": "LEFT", "x_plus": "RIGHT", "y_minus": "DOWN", "y_plus": "UP",
    "roll_minus": "DELETE", "roll_plus": "INSERT", "pitch_minus": "END", "pitch_plus": "HOME",
    "lift": "7", "centre": "6",
    "start": "ENTER", "save": "ENTER", "discard": "8", "quit": "9",
}


def key_code(key: str | int) -> int:
    """GLFW code of a key name ("LEFT", "F5", "KP_4") or a printable character ("7")."""
    if isinstance(key, int):
        return key
    name = str(key).upper()
    if name in GLFW_KEYS:
        return GLFW_KEYS[name]
    if len(name) == 1 and 32 < ord(name) < 127:
        return ord(name)
    raise ValueError(f"key={key!r} is invalid: expected one character or one of {sorted(GLFW_KEYS)}")


class KeyboardDevice(InputDevice):
    """Keys in MuJoCo's viewer (pass :attr:`key_callback` to ``launch_passive``).

    Each press (or auto-repeat) of an axis key moves that axis by ``step`` toward ±1;
    released, the axes fall back to 0 with time constant ``return_time_s`` (``None``: they
    stay where they are, until ``centre``). ``lift`` toggles the z axis between 0 and +1
    (the constant downward force off and on); ``start``/``save``/``discard``/``quit``
    are events. ``bindings`` maps controls (:data:`CONTROLS`) to keys over
    :data:`DEFAULT_BINDINGS`; a key of ``None`` unbinds a control.
    """

    name = "keyboard"

    def __init__(self, step: float = 0.5, return_time_s: Optional[float] = 0.3,
                 bindings: Optional[Mapping[str, str]] = None, clock: Callable[[], float] = time.monotonic):
        if not 0 < step <= 1:
            raise ValueError(f"step={step!r} is invalid: expected a fraction of full scale in (0, 1]")
        if return_time_s is not None and not return_time_s > 0:
            raise ValueError(f"return_time_s={return_time_s!r} is invalid: expected > 0 s or None")
        merged = dict(DEFAULT_BINDINGS)
        for control, key in dict(bindings or {}).items():
            if control not in CONTROLS:
                raise ValueError(f"bindings[{control!r}] is invalid: expected controls among {CONTROLS}")
            merged[control] = key
        self.bindings = merged
        self._by_code: dict[int, list[str]] = {}
        for control, key in merged.items():
            if key is not None:
                self._by_code.setdefault(key_code(key), []).append(control)
        self.step, self.return_time_s, self._clock = float(step), return_time_s, clock
        self._lock = threading.Lock()
        self._axes = np.zeros(6)
        self._lift = False
        self._events: list[str] = []
        self._last = None
        self.key_callback = self.press

    def press(self, keycode: int) -> None:
        """Handle one key press (called from the viewer's thread)."""
        with self._lock:
            self._decay()
            for control in self._by_code.get(int(keycode), ()):
                if control in EVENTS:
                    self._events.append(control)
                elif control == "lift":
                    self._lift = not self._lift
                elif control == "centre":
                    self._axes[:] = 0.0
                else:
                    axis, direction = control.split("_")
                    i = AXES.index(axis)
                    sign = 1.0 if direction == "plus" else -1.0
                    self._axes[i] = float(np.clip(self._axes[i] + sign * self.step, -1.0, 1.0))

    def _decay(self) -> None:
        now = self._clock()
        if self._last is not None and self.return_time_s is not None:
            self._axes *= math.exp(-max(0.0, now - self._last) / self.return_time_s)
        self._last = now

    def read(self) -> DeviceState:
        with self._lock:
            self._decay()
            axes = self._axes.copy()
            axes[2] = 1.0 if self._lift else 0.0
            events, self._events = tuple(self._events), []
        return DeviceState(axes, events)

    def help(self) -> str:
        b = self.bindings
        return (f"lateral force {b['x_minus']}/{b['x_plus']} {b['y_minus']}/{b['y_plus']}, "
                f"tilt torque {b['roll_minus']}/{b['roll_plus']} {b['pitch_minus']}/{b['pitch_plus']}, "
                f"down force on/off {b['lift']}, centre {b['centre']}; "
                f"start/save {b['start']}, discard {b['discard']}, quit {b['quit']}")


# --- SpaceMouse -------------------------------------------------------------------------
class SpaceMouseDevice(InputDevice):
    """A 3Dconnexion SpaceMouse through ``pyspacemouse`` (``pip install 'peg-torchrl[teleop]'``).

    Axes as the library reports them, times ``axis_signs`` (flip an axis with -1).
    Button ``start_button`` starts an episode or saves the one being recorded,
    ``discard_button`` discards it; both on press. Quit by closing the viewer.
    """

    name = "spacemouse"

    def __init__(self, device: Optional[str] = None, device_index: int = 0,
                 axis_signs: Sequence[float] = (1, 1, 1, 1, 1, 1), start_button: int = 0,
                 discard_button: int = 1):
        if len(axis_signs) != 6:
            raise ValueError(f"axis_signs={list(axis_signs)!r} is invalid: expected 6 numbers")
        self.device, self.device_index = device, device_index
        self.axis_signs = np.asarray(axis_signs, dtype=np.float64)
        self.start_button, self.discard_button = start_button, discard_button
        self._handle = None
        self._pressed: list[bool] = []

    def open(self) -> SpaceMouseDevice:
        try:
            import pyspacemouse
        except ImportError:
            raise RuntimeError("device=spacemouse needs the pyspacemouse library: "
                               "pip install 'peg-torchrl[teleop]' (and the system hidapi library, "
                               "Debian/Ubuntu: apt install libhidapi-hidraw0)") from None
        try:
            self._handle = pyspacemouse.open(device=self.device, device_index=self.device_index)
        except Exception as e:  # noqa: BLE001 - the library raises RuntimeError/ValueError/OSError
            raise RuntimeError(f"no SpaceMouse could be opened ({type(e).__name__}: {e}). Check that "
                               "it is plugged in, that the hidapi library is installed (Debian/Ubuntu: "
                               "apt install libhidapi-hidraw0) and that you may read its /dev/hidraw* "
                               "node (a udev rule), or use device=keyboard") from None
        if self._handle is None:
            raise RuntimeError("no SpaceMouse found: plug one in, or use device=keyboard")
        return self

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def read(self) -> DeviceState:
        if self._handle is None:
            raise RuntimeError("SpaceMouseDevice.read() before open(): use it as a context manager")
        s = self._handle.read()
        axes = np.clip(np.array([float(getattr(s, a)) for a in AXES]) * self.axis_signs, -1.0, 1.0)
        buttons = [bool(b) for b in list(getattr(s, "buttons", []) or [])]
        events = []
        for i, down in enumerate(buttons):
            was = self._pressed[i] if i < len(self._pressed) else False
            if down and not was:
                if i == self.start_button:
                    events += ["start", "save"]
                elif i == self.discard_button:
                    events.append("discard")
        self._pressed = buttons
        return DeviceState(axes, tuple(events))

    def help(self) -> str:
        return (f"push x/y: lateral force, tilt: torque, pull up: down force off; "
                f"button {self.start_button}: start/save, button {self.discard_button}: discard; "
                "close the viewer to quit")


# --- replay -----------------------------------------------------------------------------
class ReplayDevice(InputDevice):
    """Plays back a command stream: reading ``i`` returns ``axes[i]`` and ``events[i]``.

    Args:
        axes: ``[N, 6]`` axes in [-1, 1], one row per reading.
        events: reading index -> event name(s) (``{0: "start"}``).
        start: emit ``start`` at the first reading (``events`` may add more).
        then: events emitted on the readings after the stream (default: ``save`` then
            ``quit``), with zero axes.
    """

    name = "replay"

    def __init__(self, axes, events: Optional[Mapping[int, str | Sequence[str]]] = None,
                 start: bool = True, then: Sequence[str] = ("save", "quit")):
        axes = np.asarray(axes, dtype=np.float64)
        if axes.ndim != 2 or axes.shape[1] != 6 or not np.isfinite(axes).all():
            raise ValueError(f"axes of shape {list(axes.shape)} are invalid: expected [N, 6] finite numbers")
        self.axes = np.clip(axes, -1.0, 1.0)
        self.events: dict[int, list[str]] = {}
        for i, names in dict(events or {}).items():
            names = [names] if isinstance(names, str) else list(names)
            for name in names:
                if name not in EVENTS:
                    raise ValueError(f"events[{i}]={name!r} is invalid: expected one of {EVENTS}")
            self.events[int(i)] = names
        if start:
            self.events.setdefault(0, []).insert(0, "start")
        for name in then:
            if name not in EVENTS:
                raise ValueError(f"then={list(then)!r} is invalid: expected events among {EVENTS}")
        self.then = list(then)
        self.reads = 0

    @classmethod
    def from_dataset(cls, path, episode: int = 0, mapping=None, **kwargs) -> ReplayDevice:
        """Replay the raw ``command`` stream of a recorded episode, converted back to axes
        with ``mapping`` (a :class:`~peg_torchrl.collection.teleop.CommandMapping` or its fields)."""
        from peg_torchrl.collection.teleop import CommandMapping
        from peg_torchrl.data.load import read_demos

        if not isinstance(mapping, CommandMapping):
            mapping = CommandMapping(**dict(mapping or {}))
        commands = read_demos(path).episode(episode).get("command").double().numpy()
        return cls(mapping.inverse(commands), **kwargs)

    def read(self) -> DeviceState:
        i = self.reads
        self.reads += 1
        events = tuple(self.events.get(i, ()))
        n = len(self.axes)
        if i < n:
            return DeviceState(self.axes[i].copy(), events)
        after = i - n
        if after < len(self.then):
            events += (self.then[after],)
        elif self.then:
            events += (self.then[-1],)
        return DeviceState(np.zeros(6), events)
