"""The teleop loop end to end: driven headless by a replay device at 100 Hz real time,
start/discard/save, replay of a recorded episode, and MuJoCo's viewer under Xvfb."""

import os
import shutil
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import torch

from peg_torchrl.collection import (
    CommandMapping,
    ReplayDevice,
    TeleopSession,
    WrenchLabeller,
    run_teleop,
)
from peg_torchrl.data import DemoStore, read_demos
from peg_torchrl.envs import make_env

TASK = dict(clearance_um=50.0, hole_depth_mm=3.0)


def wiggle_axes(n: int, start: int = 0) -> np.ndarray:
    """A person's command stream: a 2 Hz roll swing and a short lift of the down force."""
    t = (np.arange(n) + start) * 0.01
    axes = np.zeros((n, 6))
    axes[:, 3] = 0.2 * np.sin(2 * np.pi * 2 * t)
    axes[:, 0] = 0.3 * np.sin(2 * np.pi * 1.3 * t)
    axes[40:60, 2] = 1.0
    return axes


@pytest.fixture(scope="module")
def teleop_run(tmp_path_factory):
    """Attempt 0 is discarded after 30 steps; attempt 1 runs to success, at 100 Hz."""
    path = tmp_path_factory.mktemp("teleop") / "demos"
    axes = wiggle_axes(700)
    device = ReplayDevice(axes, events={30: "discard", 31: "start"})
    env = make_env(5, transforms=False, mode="wrench", **TASK)
    store = DemoStore.create(path, clearance_um=50.0, source="teleop")
    session = TeleopSession(env, device, store, n_episodes=1, seed=5, realtime=True, progress=False,
                            max_ticks=3000)
    t0 = time.perf_counter()
    results = session.run()
    elapsed = time.perf_counter() - t0
    return path, axes, session, results, elapsed


def test_replay_device_drives_the_teleop_loop_at_100_hz(teleop_run):
    path, axes, session, results, elapsed = teleop_run
    assert [(r.attempt, r.saved_as, r.success) for r in results] == [(0, None, False), (1, 0, True)]
    assert results[0].steps == 30
    demos = read_demos(path)
    assert demos.n_episodes == 1 and demos.meta["source"] == "teleop"
    ep = demos.meta["episodes"][0]
    assert ep["attempt"] == 1 and ep["seed"] == 6 and ep["device"] == "replay"
    assert ep["success"] and not ep["stopped_by_user"]
    steps = demos.episode(0)
    n = steps.shape[0]
    assert n == results[1].steps and session.ticks == 31 + n
    # Raw commands are stored beside labels computed from them.
    expected = CommandMapping()(axes[31:31 + n])
    torch.testing.assert_close(steps["command"], torch.as_tensor(expected, dtype=torch.float32))
    assert torch.equal(steps["action"], WrenchLabeller().one_hot(steps["command"].double().numpy()))
    assert steps["action"].argmax(-1).unique().numel() >= 2  # the lift gives "wiggle" without push
    assert sum(ep["label_counts"]) == n
    # The env applied the commands: commanded_wrench after each step is the command (clipped).
    torch.testing.assert_close(steps["next", "commanded_wrench"], steps["command"])
    assert steps["next", "terminated"][-1] and steps["next", "depth"][-1] >= 2.5
    # Paced to real time: no faster than 100 Hz (loose upper bound: the machine is shared).
    assert elapsed >= 0.9 * session.ticks * 0.01
    assert elapsed < session.ticks * 0.01 + 60


def test_a_recorded_episode_replays_exactly(teleop_run, tmp_path):
    path = teleop_run[0]
    original = read_demos(path).episode(0)
    results = run_teleop(tmp_path / "again", ReplayDevice.from_dataset(path, 0), n_episodes=1, seed=6,
                         viewer=False, realtime=False, progress=False, max_ticks=3000, **TASK)
    assert results[0].saved_as == 0
    replay = read_demos(tmp_path / "again").episode(0)
    for key in ["pose", ("next", "pose"), ("next", "wrench"), "command", "action"]:
        assert torch.equal(replay[key], original[key]), key


def test_the_viewer_sees_every_step(tmp_path, monkeypatch):
    # the viewer holds the env's physics object: it must follow the simulation
    import contextlib

    import peg_torchrl.collection.teleop as teleop

    seen = []

    class Viewer:
        def __init__(self, physics, key_callback=None):
            self.physics = physics

        def is_running(self):
            return True

        def lock(self):
            return contextlib.nullcontext()

        def show(self, left, right):
            seen.append(self.physics.data.time)

        def close(self):
            pass

    monkeypatch.setattr(teleop, "MujocoViewer", Viewer)
    device = ReplayDevice(np.zeros((10, 6)), then=["quit"])
    run_teleop(tmp_path / "v", device, n_episodes=1, viewer=True, realtime=False, progress=False,
               max_ticks=100, **TASK)
    stepped = [t for t in seen if t > 0]
    assert len(stepped) >= 10 and stepped[:10] == pytest.approx([0.01 * k for k in range(1, 11)])


def test_save_before_success_keeps_the_episode_only_with_save_failures(tmp_path):
    def session(path, save_failures):
        device = ReplayDevice(np.zeros((20, 6)), then=["save", "quit"])
        return run_teleop(path, device, n_episodes=1, viewer=False, realtime=False, progress=False,
                          save_failures=save_failures, max_ticks=100, **TASK)

    dropped = session(tmp_path / "a", False)
    assert [(r.steps, r.success, r.saved_as) for r in dropped] == [(20, False, None)]
    assert DemoStore(tmp_path / "a").episodes() == []
    kept = session(tmp_path / "b", True)
    assert kept[0].saved_as == 0
    steps = read_demos(tmp_path / "b").episode(0)
    assert steps["next", "truncated"][-1] and steps["next", "done"][-1]
    assert not steps["next", "done"][:-1].any()
    record = read_demos(tmp_path / "b").meta["episodes"][0]
    assert record["stopped_by_user"] and not record["success"] and record["insertion_time_s"] is None
    assert read_demos(tmp_path / "b").meta["recorder"]["labeller"]["push_threshold_n"] == 2.0


def test_teleop_needs_an_unbatched_wrench_env(tmp_path):
    store = DemoStore.create(tmp_path / "d", clearance_um=50.0, source="teleop")
    with pytest.raises(ValueError, match="mode='wrench'"):
        TeleopSession(make_env(0, transforms=False, **TASK), ReplayDevice(np.zeros((1, 6))), store)
    with pytest.raises(ValueError, match="unbatched"):
        TeleopSession(make_env(0, transforms=False, num_envs=2, mode="wrench", **TASK),
                      ReplayDevice(np.zeros((1, 6))), store)


VIEWER_CHILD = textwrap.dedent("""
    import sys
    import numpy as np
    from peg_torchrl.collection import KeyboardDevice, ReplayDevice, run_teleop
    from peg_torchrl.data import read_demos

    path, kind = sys.argv[1], sys.argv[2]
    if kind == "replay":
        device = ReplayDevice(np.zeros((40, 6)))
        kwargs = dict(save_failures=True, realtime=False)
    else:  # keys come from xdotool: Enter starts, the episode runs to success
        device = KeyboardDevice()
        kwargs = dict(realtime=True, max_ticks=12000)
    results = run_teleop(path, device, n_episodes=1, viewer=True, progress=False,
                         clearance_um=50.0, hole_depth_mm=3.0, **kwargs)
    print("RESULT", results[-1].line(), read_demos(path).n_episodes)
""")


@pytest.fixture
def xvfb():
    """A virtual X display on a free display number (Xvfb picks it: -displayfd)."""
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (Debian: apt install xvfb)")
    read, write = os.pipe()
    cmd = ["Xvfb", "-displayfd", str(write), "-screen", "0", "1024x768x24", "-nolisten", "tcp"]
    proc = subprocess.Popen(cmd, pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    with os.fdopen(read) as f:
        number = f.readline().strip()
    if proc.poll() is not None or not number:
        pytest.skip("Xvfb did not start")
    yield f":{number}"
    proc.terminate()
    proc.wait(timeout=10)


@pytest.fixture
def child(tmp_path):
    """Starts the viewer script under a display; kills it if a test leaves it running."""
    procs = []

    def start(display, kind):
        script = tmp_path / "viewer_child.py"
        script.write_text(VIEWER_CHILD)
        env = dict(os.environ, DISPLAY=display)
        env.pop("MUJOCO_GL", None)
        proc = subprocess.Popen([sys.executable, str(script), str(tmp_path / "demos"), kind], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(proc)
        return proc

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)


def test_viewer_overlay_loop_under_xvfb(xvfb, child):
    proc = child(xvfb, "replay")
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err[-3000:]
    assert "RESULT teleop attempt 0" in out and "saved as episode 0" in out and out.strip().endswith("1")


def test_keyboard_in_the_viewer_through_x_key_events(xvfb, child):
    if shutil.which("xdotool") is None:
        pytest.skip("xdotool is not installed (Debian: apt install xdotool)")
    proc = child(xvfb, "keyboard")
    env = dict(os.environ, DISPLAY=xvfb)
    deadline = time.monotonic() + 120
    window = ""
    while not window and time.monotonic() < deadline and proc.poll() is None:
        found = subprocess.run(["xdotool", "search", "--name", "MuJoCo"], env=env, capture_output=True,
                               text=True)
        window = found.stdout.split()[0] if found.stdout.split() else ""
        time.sleep(0.5)
    if not window:
        proc.kill()
        proc.wait(timeout=30)
        pytest.fail(f"no viewer window appeared: {proc.communicate()[1][-3000:]}")
    time.sleep(2.0)
    # No window manager runs: focus the viewer directly, then type (XTEST events).
    subprocess.run(["xdotool", "windowfocus", "--sync", window], env=env, capture_output=True, timeout=20)
    for key in ["Right", "Right"]:  # a lateral force
        subprocess.run(["xdotool", "key", key], env=env, capture_output=True, timeout=20)
        time.sleep(0.2)
    # Enter starts the episode; an episode here lasts a few seconds, so Enter is pressed
    # again only if the viewer was not ready for the first one.
    presses = 0
    while proc.poll() is None and presses < 4:
        subprocess.run(["xdotool", "key", "Return"], env=env, capture_output=True, timeout=20)
        presses += 1
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            pass
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err[-3000:]
    assert "RESULT teleop attempt" in out and "success" in out and "saved as episode 0" in out
