"""Teleoperation: a person (or a replayed stream) drives the simulated peg at 100 Hz.

As in the paper, a constant downward force is applied and the device's axes command the
lateral force and the tilt torque; the wrist force/torque and the peg pose are shown on
screen (MuJoCo's viewer), as the paper showed them to its expert. Each step's raw wrench
command is stored beside its label (:class:`~peg_torchrl.collection.labels.WrenchLabeller`).

:class:`TeleopSession` runs the loop: wait for ``start``; reset the task and step it once
per tick with the device's command, paced to real time by :class:`RatePacer`; the episode
ends on success or at the time limit, or by ``save``/``discard``. Only successful
episodes are saved unless ``save_failures``.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

from peg_torchrl.collection.devices import InputDevice
from peg_torchrl.collection.labels import WrenchLabeller
from peg_torchrl.collection.record import EpisodeSummary, _progress, demo_steps, episode_cell
from peg_torchrl.data.store import DemoStore, recording


@dataclass
class CommandMapping:
    """Device axes [-1, 1] -> wrench command [Fx, Fy, Fz (N), Mx, My, Mz (N·m)].

    ``Fz = -down_force_n + lift_force_n * max(z, 0)`` (the constant downward force; pull
    up, or the keyboard's ``lift`` toggle, to take it off), ``Fx, Fy = lateral_force_n *
    (x, y)``, ``Mx, My = tilt_torque_nm * (roll, pitch)``, ``Mz = yaw_torque_nm * yaw``
    (0 by default: the paper's experts never used it). Axes within ``deadzone`` of 0 are 0.
    """

    down_force_n: float = 10.0
    lift_force_n: float = 13.0
    lateral_force_n: float = 5.0
    tilt_torque_nm: float = 0.05
    yaw_torque_nm: float = 0.0
    deadzone: float = 0.05

    def __post_init__(self):
        for name in ("down_force_n", "lift_force_n", "lateral_force_n", "tilt_torque_nm", "yaw_torque_nm"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}={getattr(self, name)!r} is invalid: expected >= 0")
        if not 0 <= self.deadzone < 1:
            raise ValueError(f"deadzone={self.deadzone!r} is invalid: expected in [0, 1)")

    def _scales(self) -> np.ndarray:
        return np.array([self.lateral_force_n, self.lateral_force_n, self.lift_force_n,
                         self.tilt_torque_nm, self.tilt_torque_nm, self.yaw_torque_nm])

    def __call__(self, axes) -> np.ndarray:
        a = np.clip(np.asarray(axes, dtype=np.float64), -1.0, 1.0)
        dz = self.deadzone
        a = np.where(np.abs(a) <= dz, 0.0, np.sign(a) * (np.abs(a) - dz) / (1.0 - dz))
        a[..., 2] = np.maximum(a[..., 2], 0.0)
        wrench = a * self._scales()
        wrench[..., 2] -= self.down_force_n
        return wrench

    def inverse(self, wrench) -> np.ndarray:
        """Axes that give ``wrench`` (``[..., 6]``); components a scale of 0 cannot make,
        or beyond full scale, are clipped."""
        w = np.asarray(wrench, dtype=np.float64).copy()
        w[..., 2] += self.down_force_n
        scales = self._scales()
        a = np.divide(w, scales, out=np.zeros_like(w), where=scales > 0)
        a = np.clip(a, -1.0, 1.0)
        dz = self.deadzone
        return np.where(a == 0, 0.0, np.sign(a) * (np.abs(a) * (1.0 - dz) + dz))


class RatePacer:
    """Paces a loop to ``rate_hz`` in real time: :meth:`wait` sleeps until the next tick.

    A tick late by more than one period restarts the schedule (no burst of catch-up
    ticks) and counts in :attr:`overruns`.
    """

    def __init__(self, rate_hz: float = 100.0, clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep):
        if not rate_hz > 0:
            raise ValueError(f"rate_hz={rate_hz!r} is invalid: expected > 0 Hz")
        self.period = 1.0 / rate_hz
        self._clock, self._sleep = clock, sleep
        self._next: Optional[float] = None
        self.overruns = 0
        self.ticks = 0

    def reset(self) -> None:
        """Start the schedule now: the first :meth:`wait` returns one period from now."""
        self._next = self._clock()

    def wait(self) -> None:
        now = self._clock()
        if self._next is None:
            self._next = now
        self._next += self.period
        self.ticks += 1
        delay = self._next - now
        if delay > 0:
            self._sleep(delay)
        elif delay < -self.period:
            self.overruns += 1
            self._next = now


class MujocoViewer:
    """MuJoCo's passive viewer on the task's physics, with a text overlay (needs a display).

    The teleop loop steps the physics under :meth:`lock` and calls :meth:`show` each
    tick. The overlay is a column of text labels (``mjGEOM_LABEL`` geoms in the viewer's
    ``user_scn``) kept at the upper left of the free camera's view, written under the
    viewer's lock: unlike ``Handle.set_texts``, which waits for the render thread to take
    each text (one rendered frame, and with the GIL held), it never stalls the 100 Hz loop.
    """

    def __init__(self, physics, key_callback: Optional[Callable[[int], None]] = None,
                 show_ui: bool = False):
        try:
            import mujoco
            import mujoco.viewer
        except ImportError as e:  # pragma: no cover - mujoco is a dependency
            raise RuntimeError(f"MuJoCo's viewer is unavailable ({e})") from None
        from peg_torchrl.headless import NO_DISPLAY, has_display

        if not has_display():  # before GLFW fails (and MuJoCo writes MUJOCO_LOG.TXT)
            raise RuntimeError(NO_DISPLAY)
        self._mujoco = mujoco
        before = set(threading.enumerate())
        try:
            self.handle = mujoco.viewer.launch_passive(physics.model.ptr, physics.data.ptr,
                                                       key_callback=key_callback,
                                                       show_left_ui=show_ui, show_right_ui=show_ui)
        except Exception as e:  # noqa: BLE001 - GLFW/display errors come in many types
            raise RuntimeError(f"MuJoCo's viewer could not open a window ({type(e).__name__}: {e}): "
                               "teleoperation needs a display (or run under Xvfb)") from None
        #: the viewer's render threads, joined by close()
        self._threads = [t for t in threading.enumerate() if t not in before]
        with self.handle.lock():  # look at the hole from above and aside
            cam = self.handle.cam
            cam.lookat[:] = (0.0, 0.0, 0.005)
            cam.distance, cam.azimuth, cam.elevation = 0.12, 135.0, -25.0
        self._eye = np.eye(3).reshape(-1)
        self._rgba = np.array([1.0, 1.0, 1.0, 1.0], dtype=np.float32)

    def is_running(self) -> bool:
        return self.handle.is_running()

    def lock(self):
        return self.handle.lock()

    def _anchor(self, row: int) -> np.ndarray:
        """World position of overlay row ``row``: upper left of the free camera's view."""
        cam = self.handle.cam
        az, el = np.radians(cam.azimuth), np.radians(cam.elevation)
        forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= max(np.linalg.norm(right), 1e-9)
        up = np.cross(right, forward)
        d = cam.distance
        return np.asarray(cam.lookat) + d * (-0.5 * right + (0.36 - 0.045 * row) * up)

    def show(self, left: str, right: str) -> None:
        """Show rows ``left[i]: right[i]`` (newline-separated columns)."""
        m = self._mujoco
        rows = [f"{a}: {b}" for a, b in zip(left.split("\n"), right.split("\n"))]
        with self.handle.lock():
            scn = self.handle.user_scn
            n = min(len(rows), scn.maxgeom)
            for i in range(n):
                geom = scn.geoms[i]
                m.mjv_initGeom(geom, m.mjtGeom.mjGEOM_LABEL, np.zeros(3), self._anchor(i), self._eye,
                               self._rgba)
                geom.label = rows[i][:99]
            scn.ngeom = n
        self.handle.sync()

    def close(self) -> None:
        """Close the window and wait for the viewer's threads to end (a process that
        exits while they still draw crashes in GLFW's teardown)."""
        self.handle.close()
        for thread in self._threads:
            thread.join(timeout=30.0)


@dataclass
class TeleopStatus:
    """What the overlay shows: the loop state and the last step's readings."""

    phase: str = "idle"
    saved: int = 0
    target: int = 0
    t_s: float = 0.0
    pose: Optional[np.ndarray] = None
    wrench: Optional[np.ndarray] = None
    command: Optional[np.ndarray] = None
    label: Optional[int] = None
    last: str = ""

    def text(self, help_line: str = "") -> tuple[str, str]:
        rows = [("state", f"{self.phase}  t = {self.t_s:5.2f} s  saved {self.saved}/{self.target}")]
        if self.pose is not None:
            p = self.pose
            rows.append(("pose x y z (mm)", f"{p[0]:+7.3f} {p[1]:+7.3f} {p[2]:+7.3f}"))
            rows.append(("roll pitch yaw (deg)", f"{p[3]:+6.2f} {p[4]:+6.2f} {p[5]:+6.2f}"))
        if self.wrench is not None:
            w = self.wrench
            rows.append(("F x y z (N)", f"{w[0]:+6.2f} {w[1]:+6.2f} {w[2]:+6.2f}"))
            rows.append(("M x y z (N m)", f"{w[3]:+6.3f} {w[4]:+6.3f} {w[5]:+6.3f}"))
        if self.command is not None:
            c = self.command
            rows.append(("command F (N)", f"{c[0]:+6.2f} {c[1]:+6.2f} {c[2]:+6.2f}"))
            rows.append(("command M (N m)", f"{c[3]:+6.3f} {c[4]:+6.3f} {c[5]:+6.3f}"))
        if self.label is not None:
            rows.append(("label", str(self.label)))
        if self.last:
            rows.append(("last", self.last))
        if help_line:
            rows.append(("keys", help_line))
        return "\n".join(r[0] for r in rows), "\n".join(r[1] for r in rows)


class TeleopSession:
    """The teleoperation loop (see the module docstring).

    Args:
        env: the task's bare TorchRL env in wrench mode
            (``make_env(transforms=False, mode="wrench")``), unbatched.
        device: an :class:`~peg_torchrl.collection.devices.InputDevice` (opened by :meth:`run`).
        store: where episodes are saved (``DemoStore`` with ``source="teleop"``).
        mapping: axes -> wrench; labeller: wrench -> action label.
        n_episodes: stop after saving this many; seed: attempt ``a`` seeds the task with
            ``seed + a``.
        save_failures: also save episodes that did not succeed.
        realtime: pace to the control rate (100 Hz); ``False`` runs as fast as possible.
        viewer: ``True`` opens MuJoCo's viewer (:class:`MujocoViewer`), ``False`` runs
            headless, or a viewer-like object with ``lock()``, ``show()``, ``is_running()``.
        progress: ``True`` for a tqdm bar and a line per episode, or a callable.
        max_ticks: stop after this many ticks (a safety bound for headless runs).
    """

    def __init__(self, env, device: InputDevice, store: DemoStore, *,
                 mapping: Optional[CommandMapping] = None, labeller: Optional[WrenchLabeller] = None,
                 n_episodes: int = 8, seed: int = 0, save_failures: bool = False, realtime: bool = True,
                 viewer=False, progress: bool | Callable = True, max_ticks: Optional[int] = None,
                 clock: Callable[[], float] = time.perf_counter, sleep: Callable[[float], None] = time.sleep):
        base = env.base_env if hasattr(env, "base_env") else env
        config = base.config
        if config.actions.mode != "wrench":
            raise ValueError("env is invalid: teleoperation commands wrenches, expected an env built with "
                             "mode='wrench'")
        if env.batch_size:
            raise ValueError(f"env of batch size {list(env.batch_size)} is invalid: "
                             "expected an unbatched env")
        self.env, self.device, self.store = env, device, store
        self.dt = config.episode.control_timestep_s
        self.mapping = mapping or CommandMapping()
        self.labeller = labeller or WrenchLabeller(control_timestep_s=self.dt)
        self.n_episodes, self.seed, self.save_failures = n_episodes, seed, save_failures
        self.realtime, self.viewer_option, self.progress = realtime, viewer, progress
        self.max_ticks = max_ticks
        self.pacer = RatePacer(1.0 / self.dt, clock=clock, sleep=sleep)
        self.status = TeleopStatus(target=n_episodes)
        self.ticks = 0

    def _refresh_view(self) -> None:
        """The simulated env's ``physics`` is a snapshot of its simulation, one object
        refreshed in place on every access: reading it brings the state the viewer shows
        (it holds that object's data) to this step."""
        getattr(self.env, "physics", None)

    def _open_viewer(self):
        if self.viewer_option is True:
            return MujocoViewer(self.env.physics, key_callback=self.device.key_callback)
        return self.viewer_option or None

    def run(self) -> list[EpisodeSummary]:
        """Run until ``n_episodes`` are saved, the device quits or the viewer closes."""
        self.results: list[EpisodeSummary] = []
        attempt = max((ep.get("attempt", -1) for ep in self.store.episodes()), default=-1) + 1
        self._bar, self._report = _progress(self.progress, self.n_episodes,
                                            f"peg-collect teleop ({self.device.name})")
        viewer = None
        td, steps, commands = None, [], []
        try:
            with self.device:
                viewer = self._open_viewer()
                lock = viewer.lock if viewer is not None else contextlib.nullcontext
                self.pacer.reset()
                while self.status.saved < self.n_episodes:
                    if viewer is not None and not viewer.is_running():
                        break
                    if self.max_ticks is not None and self.ticks >= self.max_ticks:
                        break
                    self.ticks += 1
                    state = self.device.read()
                    events = set(state.events)
                    if td is None:  # idle: wait for start
                        if "quit" in events:
                            break
                        if "start" in events:
                            self.env.set_seed(self.seed + attempt)
                            with lock():
                                td = self.env.reset()
                            steps, commands = [], []
                            self.labeller.reset()
                            self.status.phase = f"recording attempt {attempt}"
                    elif "quit" in events or "discard" in events:
                        self._end(self._summary(attempt, steps, saved_as=None),
                                  f"discarded attempt {attempt}")
                        attempt, td = attempt + 1, None
                        if "quit" in events:
                            break
                    elif "save" in events:
                        self._end(self._finish(attempt, steps, commands, stopped=True))
                        attempt, td = attempt + 1, None
                    if td is not None:  # recording: one control step with this reading's command
                        command = self.mapping(state.axes)
                        td.set("action", torch.as_tensor(command, dtype=torch.float32))
                        with lock():
                            td = self.env.step(td)
                            if viewer is not None:
                                self._refresh_view()
                        steps.append(td.clone())
                        commands.append(command)
                        self._show_step(td.get("next"), command, len(steps))
                        if bool(td.get(("next", "done"))):
                            self._end(self._finish(attempt, steps, commands, stopped=False))
                            attempt, td = attempt + 1, None
                        else:
                            td = step_mdp(td)
                    if viewer is not None:
                        viewer.show(*self.status.text(self.device.help()))
                    if self.realtime:
                        self.pacer.wait()
        finally:
            if viewer is not None and self.viewer_option is True:
                viewer.close()
            if self._bar is not None:
                self._bar.close()
        return self.results

    def _show_step(self, nxt: TensorDict, command: np.ndarray, n_steps: int) -> None:
        self.status.t_s = n_steps * self.dt
        self.status.pose = nxt.get("pose").numpy()
        self.status.wrench = nxt.get("wrench").numpy()
        self.status.command = command
        self.status.label = self.labeller(command)

    def _end(self, summary: EpisodeSummary, last: Optional[str] = None) -> None:
        self.results.append(summary)
        self.status.last = last or summary.line()
        self.status.phase = "idle"
        if summary.saved_as is not None:
            self.status.saved += 1
            if self._bar is not None:
                self._bar.update(1)
        self._report(summary)

    def _summary(self, attempt: int, steps: list, saved_as: Optional[int],
                 success: bool = False) -> EpisodeSummary:
        return EpisodeSummary(attempt=attempt, seed=self.seed + attempt, success=success, steps=len(steps),
                              duration_s=len(steps) * self.dt, saved_as=saved_as, source="teleop")

    def _finish(self, attempt: int, steps: list, commands: list, stopped: bool) -> EpisodeSummary:
        """End an episode: label it; save it if it succeeded (or ``save_failures``)."""
        trajectory = torch.stack(steps)
        if stopped:  # ended by the person before the task ended it: truncated there
            truncated = trajectory.get(("next", "truncated")).clone()
            truncated[-1] = True
            trajectory.set(("next", "truncated"), truncated)
            trajectory.set(("next", "done"), trajectory.get(("next", "terminated")) | truncated)
        commands = np.stack(commands)
        labels = self.labeller.one_hot(commands)
        episode = demo_steps(trajectory, command=torch.as_tensor(commands, dtype=torch.float32),
                             action=labels)
        success = bool(episode.get(("next", "terminated"))[-1])
        saved_as = None
        if success or self.save_failures:
            counts = np.bincount(labels.argmax(-1).numpy(), minlength=4).tolist()
            saved_as = self.store.append(episode, seed=self.seed + attempt, info={
                "attempt": attempt, "source": "teleop", "device": self.device.name,
                "stopped_by_user": stopped, "label_counts": counts, **episode_cell(trajectory)})
        return self._summary(attempt, steps, saved_as, success)


def teleop_recorder_info(mapping: CommandMapping, labeller: WrenchLabeller, device: InputDevice) -> dict:
    """What ``meta.json`` records about a teleop recording."""
    return {"device": device.name, "mapping": asdict(mapping), "labeller": labeller.settings()}


def run_teleop(path, device: InputDevice, n_episodes: int = 8, *, seed: int = 0,
               clearance_um: Optional[float] = None, task=None, mapping: Optional[CommandMapping] = None,
               labeller: Optional[WrenchLabeller] = None, save_failures: bool = False,
               realtime: bool = True, viewer=True, progress: bool | Callable = True,
               max_ticks: Optional[int] = None, env=None, **overrides) -> list[EpisodeSummary]:
    """Record teleoperated episodes into the dataset at ``path`` (created or appended to).

    Builds the task in wrench mode (``clearance_um``, ``task``, ``**overrides`` as for
    :func:`peg_torchrl.envs.make_env`) and runs a :class:`TeleopSession`. ``env``: drive
    this bare wrench-mode env instead (e.g. the robot: ``make_hardware_env(...,
    transforms=False, mode="wrench")``); it has no simulation to show, so ``viewer`` must
    then be ``False`` (or a viewer-like object). A second recorder into the same dataset at
    once is refused (:func:`~peg_torchrl.data.store.recording`).
    """
    from peg_torchrl.envs import make_env

    if env is None:
        env = make_env(seed, clearance_um=clearance_um, task=task, transforms=False,
                       **{**overrides, "mode": "wrench"})
    elif viewer is True and not hasattr(env, "physics"):
        raise ValueError("viewer=True is invalid for an env without a simulation (env=hardware): expected "
                         "viewer=False (demos.viewer=false), with a SpaceMouse or a replay as the device")
    config = env.config
    mapping = mapping or CommandMapping()
    labeller = labeller or WrenchLabeller(control_timestep_s=config.episode.control_timestep_s)
    # the next attempt (its seed) is chosen and every episode appended under the writer lock
    with recording(path, "a teleop recording"):
        store = DemoStore.create(path, clearance_um=config.geometry.clearance_um, source="teleop",
                                 control_timestep_s=config.episode.control_timestep_s, task=config.to_dict(),
                                 seed=seed, recorder=teleop_recorder_info(mapping, labeller, device))
        session = TeleopSession(env, device, store, mapping=mapping, labeller=labeller,
                                n_episodes=n_episodes, seed=seed, save_failures=save_failures,
                                realtime=realtime, viewer=viewer, progress=progress, max_ticks=max_ticks)
        return session.run()
