"""peg-robot-emulator as a process (port=PORT, overrides, SIGTERM, no torch), and the apps on
env=hardware against it: peg-eval (a process), peg-collect teleop and peg-train (in-process)."""

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module

from peg_torchrl.cli import collect
from peg_torchrl.collection import record_scripted
from peg_torchrl.conf_schema import register
from peg_torchrl.data import read_demos
from peg_torchrl.emulator import EmulatorConfig, RobotEmulator, parse_args
from peg_torchrl.envs.config import TaskConfig

register()
BIN = Path(sys.executable).parent
TASK_ARGS = ["clearance_um=50", "task.geometry.hole_depth_mm=3", "task.episode.time_limit_s=2.5"]
ENV_ARGS = ["env=hardware", "env.clearance_um=50", "env.task.geometry.hole_depth_mm=3",
            "env.task.episode.time_limit_s=2.5"]
#: Lock-step, with a watchdog loose enough for a loaded 2-core machine (real time and the
#: 30 ms watchdog are tested in test_hardware_env.py and test_hardware_link.py).
LOOSE = ["env.link.realtime=false", "env.link.watchdog_periods=100", "env.link.reply_timeout_s=0.5"]
TASK = TaskConfig.from_overrides(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)


def start_emulator(*args, timeout_s=60.0):
    """``peg-robot-emulator port=0 ...`` as a process; returns (process, port)."""
    proc = subprocess.Popen([str(BIN / "peg-robot-emulator"), "port=0", "log_level=WARNING", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "MUJOCO_GL": "egl"})
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        if ready:
            line = proc.stdout.readline()
            if "listening on 127.0.0.1:" in line:
                return proc, int(line.split("127.0.0.1:")[1].split()[0])
            if not line and proc.poll() is not None:
                break
    proc.kill()
    raise AssertionError(f"the emulator did not start: {proc.stderr.read()}")


def stop(proc, timeout_s=10.0):
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=timeout_s)
    return proc.returncode, out, err


def test_emulator_process_peg_eval_end_to_end_and_sigterm(tmp_path):
    proc, port = start_emulator(*TASK_ARGS)
    try:
        run = subprocess.run(
            [str(BIN / "peg-eval"), *ENV_ARGS, f"env.port={port}", *LOOSE, "n_episodes=2", "policy=scripted",
             f"hydra.run.dir={tmp_path}"],
            capture_output=True, text=True, timeout=240, env={**os.environ, "MUJOCO_GL": "egl"})
        assert run.returncode == 0, run.stderr[-3000:]
        assert "scripted policy, 2 episodes: success 100.0%" in run.stdout
        result = json.loads((tmp_path / "eval.json").read_text())
        assert result["config"]["env"]["port"] == port and result["success_rate"] == 1.0
    finally:
        code, out, err = stop(proc)
    assert code == 0 and "peg-robot-emulator: stopped" in out
    assert "'run':" in out and "Traceback" not in err


def test_emulator_process_stops_on_sigint_and_rejects_bad_overrides():
    proc, _ = start_emulator()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0 and "stopped" in out and "Traceback" not in err
    bad = subprocess.run([str(BIN / "peg-robot-emulator"), "port=abc"], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "port" in bad.stderr and "abc" in bad.stderr
    bad = subprocess.run([str(BIN / "peg-robot-emulator"), "10040"], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode == 2 and "expected key=value" in bad.stderr


def test_emulator_parses_hydra_style_overrides_and_does_not_import_torch():
    task, emu, app = parse_args(["port=12345", "clearance_um=25", "task.contact.friction=0.1",
                                 "watchdog_periods=5", "peer_host=null"])
    assert emu.port == 12345 and emu.watchdog_periods == 5 and emu.peer_host is None
    assert task.geometry.clearance_um == 25.0 and task.contact.friction == 0.1
    with pytest.raises(ValueError, match="task.nope"):
        parse_args(["task.nope=1"])
    code = ("import sys; from peg_torchrl.emulator import RobotEmulator, EmulatorConfig; "
            "e = RobotEmulator(config=EmulatorConfig(port=0)); "
            "assert 'torch' not in sys.modules, 'torch imported'; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "MUJOCO_GL": "egl"})
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]
    code = ("import sys; import peg_torchrl.robot.link, peg_torchrl.robot.safety, "
            "peg_torchrl.robot.proxy; "
            "bad = [m for m in ('torch', 'mujoco', 'dm_control') if m in sys.modules]; "
            "assert not bad, bad; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]


def _compose(name, overrides):
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        return compose(config_name=name, overrides=overrides)


def test_peg_collect_teleop_on_the_hardware_env(tmp_path):
    demos = tmp_path / "scripted"
    task = {"geometry": {"hole_depth_mm": 3.0}, "episode": {"time_limit_s": 2.5}}
    record_scripted(demos, 1, seed=0, clearance_um=50.0, task=task, progress=False)
    with RobotEmulator(TASK, EmulatorConfig(port=0, watchdog_periods=100)) as emu:
        teleop = tmp_path / "teleop"
        cfg = _compose("collect", [*ENV_ARGS, *LOOSE, f"env.port={emu.address[1]}", "demos=teleop",
                                   "device=replay", f"device.path={demos}", "demos.viewer=false",
                                   "demos.realtime=false", "demos.save_failures=true", "n_episodes=1",
                                   f"demos.path={teleop}"])
        summary = collect(cfg, tmp_path / "run")
        assert emu.counts["run"] >= 50 and emu.counts["stop_link"] == 1
    assert summary["saved"] == 1 and summary["attempts"][0]["source"] == "teleop"
    recorded = read_demos(teleop)
    assert recorded.n_episodes == 1 and recorded.meta["recorder"]["device"] == "replay"
    assert recorded.episode(0).shape[0] >= 50
    cfg = _compose("collect", [*ENV_ARGS, "demos=teleop", "device=replay", f"device.path={demos}",
                               "demos.viewer=true", "n_episodes=1", f"demos.path={tmp_path / 'x'}"])
    with pytest.raises(ValueError, match="viewer=True is invalid for an env without a simulation"):
        collect(cfg, tmp_path / "run2")
    cfg = _compose("collect", [*ENV_ARGS, "demos=scripted", "n_episodes=1", f"demos.path={tmp_path / 'y'}"])
    with pytest.raises(ValueError, match="with env=hardware use demos=teleop"):
        collect(cfg, tmp_path / "run3")


def test_peg_train_gail_smoke_on_the_emulator(tmp_path):
    from peg_torchrl.trainers import train

    with RobotEmulator(TASK, EmulatorConfig(port=0, watchdog_periods=100)) as emu:
        cfg = _compose("config", ["experiment=smoke", "env=hardware", f"env.port={emu.address[1]}", *LOOSE,
                                  "algo.episodes=1", "eval.episodes=1",
                                  f"demos.path={tmp_path / 'demos'}", "n_demos=2", "progress=false",
                                  "plots=false"])
        result = train(cfg, tmp_path / "run")
        assert emu.counts["reset"] >= 2 and emu.counts["run"] >= 2
    assert (tmp_path / "run" / "policy.pt").is_file()
    assert result["eval"]["n_episodes"] == 1


def _silent_port() -> int:
    """A loopback UDP port with nothing bound to it (bound once, then released)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.parametrize("prog", ["peg-eval", "peg-collect", "peg-train"])
def test_a_robot_that_does_not_answer_is_one_line_and_status_2(tmp_path, prog):
    """Each command that opens the link, against a port where nothing listens: the
    ControllerUnreachable message alone on stderr, exit status 2, no traceback."""
    port = _silent_port()
    link = [f"env.port={port}", "env.link.connect_timeout_s=0.2"]
    if prog == "peg-eval":
        args = [*ENV_ARGS, *link, "policy=scripted", "n_episodes=1"]
    elif prog == "peg-collect":
        demos = tmp_path / "scripted"
        task = {"geometry": {"hole_depth_mm": 3.0}, "episode": {"time_limit_s": 2.5}}
        record_scripted(demos, 1, seed=0, clearance_um=50.0, task=task, progress=False)
        args = [*ENV_ARGS, *link, "demos=teleop", "device=replay", f"device.path={demos}",
                "demos.viewer=false", "demos.realtime=false", "n_episodes=1",
                f"demos.path={tmp_path / 'teleop'}"]
    else:
        args = ["experiment=smoke", "env=hardware", *link, "algo.episodes=1", "eval.episodes=1",
                f"demos.path={tmp_path / 'demos'}", "n_demos=2", "progress=false", "plots=false"]
    run = subprocess.run([str(BIN / prog), *args, f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True,
                         text=True, timeout=240, cwd=tmp_path, env={**os.environ, "MUJOCO_GL": "egl"})
    assert run.returncode == 2, run.stdout[-2000:] + run.stderr[-3000:]
    assert "Traceback" not in run.stdout + run.stderr
    line = (rf"{prog}: the controller 127\.0\.0\.1:{port} did not answer within 0\.2 s \(START_LINK sent "
            rf"\d+ times from 127\.0\.0\.1:\d+\): is the controller program \(or peg-robot-emulator "
            rf"port={port}\) running, and are env\.host/env\.port right\?\n")
    assert re.fullmatch(line, run.stderr), run.stderr
