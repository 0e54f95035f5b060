"""The C controller (controller/): its portable core builds with -Werror and its unit tests
and a bounded fuzz run pass under AddressSanitizer and UndefinedBehaviorSanitizer; the
golden packets it checks are the Python protocol's own."""

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_hardware_protocol import GOLDEN_RUN, GOLDEN_STATE, RUN

from peg_torchrl.robot.protocol import encode_command

CONTROLLER = Path(__file__).resolve().parents[1] / "controller"
GOLDEN = CONTROLLER / "tests" / "golden_packets.txt"


def golden() -> dict:
    out = {}
    for line in GOLDEN.read_text().splitlines():
        if line and not line.startswith("#"):
            name, hex_bytes = line.split()
            out[name] = bytes.fromhex(hex_bytes)
    return out


def test_the_golden_packets_the_c_tests_read_are_the_python_ones():
    """The spec's golden packets (checked against the Python encoders in
    test_hardware_protocol.py) and the authenticated RUN, as the C tests read them."""
    g = golden()
    assert g["run"] == GOLDEN_RUN and g["state"] == GOLDEN_STATE
    assert g["run_auth"] == encode_command(RUN, bytes(range(32)), 0x01020304)


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                    reason="no C toolchain (.ci/run installs gcc and make)")
def test_the_c_core_builds_with_werror_and_passes_its_tests_under_sanitizers(tmp_path):
    result = subprocess.run(["make", "-C", str(CONTROLLER), f"BUILD={tmp_path}", "test",
                             "FUZZ_INPUTS=100000"], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "0 failed" in result.stdout and "100000 inputs, no failure" in result.stdout


# --- the compiled controller as the robot of env=hardware (peg-robot-emulator backend=c) ---------

needs_toolchain = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                     reason="no C toolchain (.ci/run installs gcc and make)")
EMULATOR_TASK = ("clearance_um=50", "task.geometry.hole_depth_mm=3", "task.episode.time_limit_s=2.5")
LOOSE = dict(realtime=False, watchdog_periods=100, reply_timeout_s=0.5)


def task_config():
    from peg_torchrl.envs.config import TaskConfig

    return TaskConfig.from_overrides(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)


def episode(port, link=None, seed=0):
    from peg_torchrl.envs import ScriptedExpert
    from peg_torchrl.envs.hardware import make_hardware_env

    env = make_hardware_env(seed, host="127.0.0.1", port=port, task=task_config(),
                            link={**LOOSE, **(link or {})})
    try:
        return env.rollout(300, ScriptedExpert(seed=seed).as_module(), break_when_any_done=True)
    finally:
        env.close()


def recorded_episode(port, seed=0, task=None, policy=None):
    """An env=hardware episode in lock-step and every exchange of it: ``(mode, wrench sent,
    start pose sent, the State answered)``, the numbers as the packets carried them."""
    from peg_torchrl.envs import ScriptedExpert
    from peg_torchrl.envs.hardware import make_hardware_env
    from peg_torchrl.robot.protocol import ZERO6, Mode

    env = make_hardware_env(seed, host="127.0.0.1", port=port, task=task or task_config(), link=LOOSE)
    link, exchanges = env.base_env.link, []
    send = link.exchange

    def exchange(mode, wrench=ZERO6, start_pose=ZERO6):
        st = send(mode, wrench, start_pose)
        exchanges.append((Mode(mode), tuple(map(float, wrench)), tuple(map(float, start_pose)), st))
        return st

    link.exchange = exchange
    try:
        td = env.rollout(300, policy or ScriptedExpert(seed=seed).as_module(), break_when_any_done=True)
    finally:
        env.close()
    return td, exchanges


def exchange_floats(exchanges) -> np.ndarray:
    """``(n, 31)`` float64: each exchange's command wrench (N, N·m) and start pose (mm, deg),
    then its reply's pose, measured wrench, applied wrench and ``penetration_um``."""
    return np.array([[*w, *p, *st.pose, *st.wrench, *st.applied_wrench, st.penetration_um]
                     for _, w, p, st in exchanges], dtype=np.float64).reshape(-1, 31)


def exchange_ints(exchanges) -> np.ndarray:
    """``(n, 6)`` int64: each exchange's mode, then what its reply says of the controller:
    state, status flags, detail, control period (µs) and time since RESET (ns). Clocks,
    sequence and session numbers are the link's, not the controller's physics: left out."""
    return np.array([[m, st.state, st.status, st.detail, st.period_us, st.time_ns]
                     for m, _, _, st in exchanges], dtype=np.int64).reshape(-1, 6)


def assert_bitwise_equal(got: np.ndarray, expected: np.ndarray, what: str) -> None:
    """``got`` and ``expected`` hold the same bits (float64: -0.0 is not 0.0, NaN is NaN);
    a failure names the first element that differs."""
    got, expected = np.ascontiguousarray(got), np.ascontiguousarray(expected)
    assert got.dtype == expected.dtype and got.shape == expected.shape, (what, got.shape, expected.shape)
    bits = f"u{got.itemsize}"  # each element as an unsigned integer of its size
    differ = np.argwhere(got.view(bits) != expected.view(bits))
    if differ.size:
        at = tuple(int(i) for i in differ[0])
        raise AssertionError(f"{what}: {len(differ)} elements differ, the first at {at}: {got[at]!r} "
                             f"instead of {expected[at]!r}")


def assert_same_rollouts(got, expected) -> None:
    """Every output of two rollouts the same bits: the reset observation and, per step, the
    observation (pose, wrench, depth, commanded wrench, penetration, physics error),
    reward, done, terminated and truncated, and the transforms' outputs."""
    keys = sorted(got.keys(True, True), key=str)
    assert keys == sorted(expected.keys(True, True), key=str) and got.shape == expected.shape
    for key in keys:
        assert_bitwise_equal(got[key].numpy(), expected[key].numpy(), str(key))


def cut_mid_episode(env, proxy):
    """Five steps of the scripted expert, then the link cut at the proxy: the PC loses it,
    and the controller's watchdog has 100 ms to hold."""
    import time

    from peg_torchrl.envs import ScriptedExpert
    from peg_torchrl.robot import LinkLost

    policy = ScriptedExpert(seed=0).as_module()
    td = env.reset()
    for _ in range(5):
        td = env.step(policy(td))["next"]
    proxy.command("cut")
    with pytest.raises(LinkLost):
        for _ in range(50):
            td = env.step(policy(td))["next"]
    time.sleep(0.1)


@needs_toolchain
def test_the_compiled_controller_gives_the_python_emulators_trajectory():
    """The same seed through env=hardware against both, bit for bit (the same model, placed
    and stepped the same way, the pose's angles converted with the same roundings): every
    packet's float64 numbers (the commands' wrenches and start poses; the replies' poses,
    measured and applied wrenches and penetration) and its state and flags, and every
    output of the env (the reset observation; each step's observation, reward and flags)."""
    from realtime_peers import counters, emulator_process

    runs = {}
    for backend in ("python", "c"):
        with emulator_process(*EMULATOR_TASK, "watchdog_periods=100", f"backend={backend}") as peer:
            runs[backend] = recorded_episode(peer.port)
        assert counters(peer.stdout)["run"] == runs[backend][0].shape[0]
    (py, py_exchanges), (c, c_exchanges) = runs["python"], runs["c"]
    assert bool(c["next", "terminated"][-1])
    assert [m.name for m, *_ in c_exchanges] == ["RESET", *["RUN"] * c.shape[0], "HOLD"]
    assert_bitwise_equal(exchange_floats(c_exchanges), exchange_floats(py_exchanges), "packet floats")
    assert_bitwise_equal(exchange_ints(c_exchanges), exchange_ints(py_exchanges), "packet states")
    assert_same_rollouts(c, py)


@needs_toolchain
@pytest.mark.realtime
def test_a_cut_link_makes_the_compiled_controller_hold_within_its_watchdog_time():
    from realtime_peers import counters, emulator_process, proxy_process, watchdog_trips_ms

    from peg_torchrl.envs.hardware import make_hardware_env

    with emulator_process(*EMULATOR_TASK, "backend=c") as emu, proxy_process(emu.port) as proxy:
        env = make_hardware_env(0, host="127.0.0.1", port=proxy.port, task=task_config(),
                                link={"realtime": True})
        try:
            cut_mid_episode(env, proxy)
        finally:
            env.close()
    trips = watchdog_trips_ms(emu.stderr)
    assert len(trips) == 1 and 30.0 <= trips[0] <= 60.0, emu.stderr  # never early; 3 periods + slack
    assert counters(emu.stdout)["watchdog_trips"] == 1


@needs_toolchain
def test_the_compiled_controller_clamps_a_pc_without_its_safety_filter_and_ignores_a_second_sender():
    """A PC that commands 10x the controller's limit straight through the link (no safety
    filter): each RUN moves the reference at most 50 N per period and never past the limit,
    with LIMIT_HIT; a second sender's START_LINK is REFUSED and its RUN dropped."""
    import socket

    from realtime_peers import counters, emulator_process

    from peg_torchrl.robot import ControllerLink, LinkConfig
    from peg_torchrl.robot.protocol import Command, ControllerState, Mode, Status, decode, encode_command

    with emulator_process(*EMULATOR_TASK, "watchdog_periods=100", "robot_max_force_n=40", "backend=c") as emu:
        with ControllerLink("127.0.0.1", emu.port, 0.01, LinkConfig(**LOOSE)) as link:
            link.start()
            link.exchange(Mode.RESET, start_pose=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
            applied = []
            for _ in range(3):
                st = link.exchange(Mode.RUN, (0.0, 0.0, -400.0, 0.0, 0.0, 0.0))
                applied.append(st.applied_wrench[2])
                assert st.status & Status.LIMIT_HIT
            assert applied == [-40.0, -40.0, -40.0]  # 50 N per period allowed, 40 N the limit
            other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            other.bind(("127.0.0.1", 0))
            other.settimeout(2.0)
            try:
                other.sendto(encode_command(Command(seq=1, mode=Mode.START_LINK)), ("127.0.0.1", emu.port))
                assert decode(other.recv(4096)).status & Status.REFUSED
                other.sendto(encode_command(Command(seq=2, mode=Mode.RUN, wrench=(0, 0, 40.0, 0, 0, 0))),
                             ("127.0.0.1", emu.port))
            finally:
                other.close()
            st = link.exchange(Mode.RUN, (0.0, 0.0, -10.0, 0.0, 0.0, 0.0))
            assert st.state == ControllerState.RUNNING and st.applied_wrench[2] == -10.0
    c = counters(emu.stdout)
    assert c["start_link_refused"] == 1 and c["foreign"] >= 1 and c["limit_hit"] == 3


@needs_toolchain
def test_an_authenticated_episode_against_the_compiled_controller(tmp_path):
    import os

    from realtime_peers import counters, emulator_process

    from peg_torchrl.robot import ControllerRefused

    key = tmp_path / "link.key"
    key.write_text(bytes(range(32)).hex() + "\n")
    os.chmod(key, 0o600)
    with emulator_process(*EMULATOR_TASK, "watchdog_periods=100", f"auth_key_file={key}", "backend=c") as emu:
        td = episode(emu.port, link={"auth_key_file": str(key)})
        assert bool(td["next", "terminated"][-1])
        with pytest.raises(ControllerRefused, match="takes only authenticated commands"):
            episode(emu.port)
    assert counters(emu.stdout)["auth_failed"] >= 1


@needs_toolchain
def test_junk_to_the_compiled_controller_is_dropped_and_counted():
    import os
    import random
    import socket

    from realtime_peers import counters, emulator_process

    rng = random.Random(0)
    with emulator_process(*EMULATOR_TASK, "watchdog_periods=100", "backend=c") as emu:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for _ in range(2000):
                sock.sendto(os.urandom(rng.randrange(1, 300)), ("127.0.0.1", emu.port))
        finally:
            sock.close()
        td = episode(emu.port)  # still serving
        assert bool(td["next", "terminated"][-1])
    c = counters(emu.stdout)
    malformed = sum(v for k, v in c.items() if k.startswith("malformed_"))
    # every datagram that reached it (the kernel may drop some of a burst) is either junk,
    # dropped and counted, or one of the episode's commands, answered
    assert emu.returncode == 0 and malformed > 0 and malformed + c["replies"] == c["received"]


@needs_toolchain
def test_peg_eval_peg_collect_and_a_gail_smoke_run_against_the_compiled_controller(tmp_path):
    """The commands a user runs against the robot, with the compiled controller as the robot:
    peg-eval (a process), peg-collect teleop (a replayed device) and peg-train GAIL at
    smoke size, all through env=hardware on loopback."""
    import json
    import os
    import sys

    from realtime_peers import counters, emulator_process
    from test_hardware_cli import ENV_ARGS, LOOSE, _compose

    from peg_torchrl.cli import collect
    from peg_torchrl.collection import record_scripted
    from peg_torchrl.data import read_demos
    from peg_torchrl.trainers import train

    bin_dir = Path(sys.executable).parent
    demos = tmp_path / "scripted"
    task = {"geometry": {"hole_depth_mm": 3.0}, "episode": {"time_limit_s": 2.5}}
    record_scripted(demos, 1, seed=0, clearance_um=50.0, task=task, progress=False)
    with emulator_process(*EMULATOR_TASK, "watchdog_periods=100", "backend=c") as emu:
        run = subprocess.run([str(bin_dir / "peg-eval"), *ENV_ARGS, f"env.port={emu.port}", *LOOSE,
                              "n_episodes=2", "policy=scripted", f"hydra.run.dir={tmp_path / 'eval'}"],
                             capture_output=True, text=True, timeout=240,
                             env={**os.environ, "MUJOCO_GL": "egl"})
        assert run.returncode == 0, run.stderr[-3000:]
        assert json.loads((tmp_path / "eval" / "eval.json").read_text())["success_rate"] == 1.0
        cfg = _compose("collect", [*ENV_ARGS, *LOOSE, f"env.port={emu.port}", "demos=teleop", "device=replay",
                                   f"device.path={demos}", "demos.viewer=false", "demos.realtime=false",
                                   "demos.save_failures=true", "n_episodes=1",
                                   f"demos.path={tmp_path / 'teleop'}"])
        assert collect(cfg, tmp_path / "collect")["saved"] == 1
        assert read_demos(tmp_path / "teleop").episode(0).shape[0] >= 50
        cfg = _compose("config", ["experiment=smoke", "env=hardware", f"env.port={emu.port}", *LOOSE,
                                  "algo.episodes=1", "eval.episodes=1", f"demos.path={tmp_path / 'demos'}",
                                  "n_demos=2", "progress=false", "plots=false"])
        result = train(cfg, tmp_path / "train")
        assert (tmp_path / "train" / "policy.pt").is_file() and result["eval"]["n_episodes"] == 1
    c = counters(emu.stdout)
    assert emu.returncode == 0 and c["run"] >= 100 and c["reset"] >= 4


@needs_toolchain
def test_a_controller_without_a_force_scale_refuses_force_control_and_the_pc_says_so_in_one_line(
        tmp_path, capsys):
    """The compiled controller started without a force scale (--counts-per-n 0, a robot
    before commissioning): the env's reset raises ControllerRefused naming the setting, which
    a command (``cli.reported``, what peg-eval, peg-collect and peg-train run in) prints as
    one line with exit status 2; no RUN is taken, nothing is applied."""
    from realtime_peers import compiled_controller_process

    from peg_torchrl import cli
    from peg_torchrl.emulator import EmulatorConfig
    from peg_torchrl.envs.config import SimTaskConfig
    from peg_torchrl.envs.hardware import make_hardware_env

    task = SimTaskConfig.from_overrides(base=task_config())
    with compiled_controller_process(task, EmulatorConfig(port=0, watchdog_periods=100),
                                     "--counts-per-n", "0") as ctl:
        env = make_hardware_env(0, host="127.0.0.1", port=ctl.port, task=task_config(), link=LOOSE)
        try:
            with pytest.raises(SystemExit) as exit_info, cli.reported("peg-eval", tmp_path / "run"):
                env.reset()
        finally:
            env.close()
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    line = r"peg-eval: .*force scale is not set.*counts_per_n.*PEG_FCS_COUNTS_PER_N.*\n"
    assert re.fullmatch(line, err), err
    assert "'run':" not in ctl.stdout and "max applied norms 0 N" in ctl.stdout  # no RUN, nothing applied


# --- the YRC1000 application itself, on the fake MotoPlus library (backend=motoplus) -------------


@needs_toolchain
@pytest.mark.realtime
def test_the_motoplus_application_runs_episodes_on_the_fake_motoplus_and_holds_on_a_cut():
    """motoplus/peg_motoplus.c, unchanged, on a fake MotoPlus whose robot is the MuJoCo
    model in real time: RESET as a move then impedance control, RUN answered after two
    interpolation ticks, and its own watchdog (3 periods) when the link is cut."""
    from realtime_peers import counters, emulator_process, proxy_process

    from peg_torchrl.envs import ScriptedExpert
    from peg_torchrl.envs.hardware import make_hardware_env

    with emulator_process(*EMULATOR_TASK, "backend=motoplus") as emu, proxy_process(emu.port) as proxy:
        # lock-step with a loose PC watchdog: the application runs in real time on its own
        # ticks (a RUN acts two ticks, 8 ms); what is timed here is its watchdog, not the PC's
        env = make_hardware_env(0, host="127.0.0.1", port=proxy.port, task=task_config(), link=LOOSE)
        try:
            policy = ScriptedExpert(seed=0).as_module()
            td = env.rollout(300, policy, break_when_any_done=True)
            assert bool(td["next", "terminated"][-1])  # inserted
            cut_mid_episode(env, proxy)
        finally:
            env.close()
    c = counters(emu.stdout)
    assert c["watchdog_trips"] == 1 and c["reset"] >= 2 and c["run"] >= 50


@needs_toolchain
def test_backend_motoplus_refuses_settings_it_fixes_at_compile_time():
    import os
    import sys

    emulator = str(Path(sys.executable).parent / "peg-robot-emulator")
    run = subprocess.run([emulator, "port=0", "backend=motoplus", "watchdog_periods=100"],
                         capture_output=True, text=True, timeout=300,
                         env={**os.environ, "MUJOCO_GL": "egl"})
    assert run.returncode == 1
    assert "watchdog_periods=100 is invalid with backend=motoplus" in run.stderr


# --- the build cache: keyed on the sources, the linked libmujoco and the compiler ----------------

FAKE_CC = """#!/bin/sh
# A C compiler for the cache test: the "binary" it writes prints the library it was given.
if [ "$1" = --version ]; then echo "fake-cc {version}"; exit 0; fi
out=; lib=
while [ $# -gt 0 ]; do
  case "$1" in
    -o) out=$2; shift ;;
    */libmujoco.so.*) lib=$1 ;;
  esac
  shift
done
echo "$0 $out" >> {log}
printf '#!/bin/sh\\necho linked %s %s\\n' "$(basename "$lib")" "$(cksum < "$lib")" > "$out"
chmod +x "$out"
"""


def fake_compiler(path: Path, log: Path, version: str = "1.0") -> Path:
    path.write_text(FAKE_CC.format(version=version, log=log))
    path.chmod(0o755)
    return path


@pytest.mark.skipif(shutil.which("make") is None, reason="no make (.ci/run installs gcc and make)")
def test_a_build_is_reused_only_with_the_same_libmujoco_and_compiler(tmp_path, monkeypatch):
    """The cache key follows the linked library's name and contents and the compiler: the
    same venv moved from MuJoCo 4.2.0 to 4.0.1 (the old library gone, the new one beside it)
    gets a new build linked against the new file, not the old binary."""
    from peg_torchrl import compiled_controller as cc

    mujoco_dir = tmp_path / "mujoco"
    mujoco_dir.mkdir()
    (mujoco_dir / "libmujoco.so.4.2.0").write_bytes(b"mujoco 4.2.0")
    log = tmp_path / "compiles.log"
    log.touch()
    monkeypatch.setattr(cc, "_mujoco_dir", lambda: mujoco_dir)
    monkeypatch.setenv("PEG_TORCHRL_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(fake_compiler(tmp_path / "cc-a", log)))

    def built():
        binary = cc.build("c")
        ran = subprocess.run([str(binary)], capture_output=True, text=True, timeout=10, check=True)
        return binary, ran.stdout.split()[1], len(log.read_text().splitlines())

    first, linked, compiles = built()
    assert linked == "libmujoco.so.4.2.0" and compiles == 2  # make sim motoplus-sim
    assert built() == (first, linked, 2)  # reused: nothing compiled

    (mujoco_dir / "libmujoco.so.4.2.0").unlink()  # pip install mujoco==4.0.1 in the same venv
    (mujoco_dir / "libmujoco.so.4.0.1").write_bytes(b"mujoco 4.0.1")
    second, linked, compiles = built()
    assert second != first and linked == "libmujoco.so.4.0.1" and compiles == 4

    (mujoco_dir / "libmujoco.so.4.0.1").write_bytes(b"mujoco 4.0.1, rebuilt")  # same name, new contents
    third, _, compiles = built()
    assert third not in (first, second) and compiles == 6

    monkeypatch.setenv("CC", str(fake_compiler(tmp_path / "cc-b", log)))  # another compiler
    fourth, _, compiles = built()
    assert fourth not in (first, second, third) and compiles == 8
    fake_compiler(tmp_path / "cc-b", log, version="2.0")  # the same path, upgraded
    fifth, _, compiles = built()
    assert fifth not in (first, second, third, fourth) and compiles == 10
    assert {p.name for p in (tmp_path / "cache" / "controller").iterdir()} == {
        p.parent.name for p in (first, second, third, fourth, fifth)}


def test_the_library_to_link_and_the_compiler_must_be_found(tmp_path, monkeypatch):
    import mujoco

    from peg_torchrl import compiled_controller as cc

    with pytest.raises(cc.ControllerBuildError, match=r"holds \[\]: expected one libmujoco.so.\*"):
        cc.mujoco_library(tmp_path)
    for name in ("libmujoco.so.3.9.0", f"libmujoco.so.{mujoco.__version__}"):
        (tmp_path / name).write_bytes(b"")
    assert cc.mujoco_library(tmp_path).name == f"libmujoco.so.{mujoco.__version__}"  # the installed one
    (tmp_path / f"libmujoco.so.{mujoco.__version__}").unlink()
    (tmp_path / "libmujoco.so.3.8.0").write_bytes(b"")
    both = r"holds \['libmujoco.so.3.8.0', 'libmujoco.so.3.9.0'\]: expected one"
    with pytest.raises(cc.ControllerBuildError, match=both):
        cc.mujoco_library(tmp_path)
    monkeypatch.setenv("CC", "no-such-cc -O2")
    assert cc.compiler() == ["no-such-cc", "-O2"]
    with pytest.raises(cc.ControllerBuildError, match="the C compiler 'no-such-cc' .* is not on PATH"):
        cc.build_key([], tmp_path / "libmujoco.so.3.8.0", cc.compiler())


@needs_toolchain
def test_the_compiled_controller_links_the_library_its_cache_key_names():
    from peg_torchrl import compiled_controller as cc

    library = cc.mujoco_library(cc._mujoco_dir())
    dynamic = subprocess.run(["readelf", "-d", str(cc.build("c"))], capture_output=True, text=True,
                             timeout=30, check=True).stdout
    needed = [line.split("[")[1].rstrip("]") for line in dynamic.splitlines() if "(NEEDED)" in line]
    assert [n for n in needed if n.startswith("libmujoco")] == [library.name]
    assert f"[{library.parent}]" in dynamic  # the rpath: its directory
