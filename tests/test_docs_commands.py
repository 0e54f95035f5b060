"""Every command line in the README and docs/ is one the project accepts, and the README's
headless commands run, in the README's order, at smoke size.

"Accepts": ``peg-train`` / ``peg-eval`` / ``peg-collect`` lines pass the commands' own
preflight (composition with every override, every check a bad value gets);
``peg-robot-emulator``, ``python -m peg_torchrl...`` and ``python benchmarks/...`` lines
pass their argument parsers. "Smoke size": the README's overrides, then the toy task
(50 µm, a 3 mm hole, 1.5 s episodes) and a few episodes appended (a preset a line names is
replaced by ``experiment=smoke``; a sweep keeps the first two values of its first swept key
and the first of the others); commands that need a display, a robot or the network are left
out of the run (their lines are still checked)."""

import argparse
import os
import re
import runpy
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from peg_torchrl import cli, config_checks

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
HYDRA_COMMANDS = {"peg-train": ("config", config_checks.check_train),
                  "peg-eval": ("eval", config_checks.check_eval),
                  "peg-collect": ("collect", config_checks.check_collect)}
ENTRY = {"peg-train": "train_main", "peg-eval": "eval_main", "peg-collect": "collect_main",
         "peg-report": "report_main"}
#: What a library prints that a command must not: warnings, log records, tracebacks (a
#: multirun's "[HYDRA] Launching 2 jobs" lines are the sweep's own).
NOISE = re.compile(r"Warning|WARNING|INFO|Traceback|GLFW|absl|Exception ignored|^\[20\d\d-(?!.*\]\[HYDRA\])")
SMOKE_TASK = ["env.clearance_um=50", "env.task.geometry.hole_depth_mm=3", "env.task.episode.time_limit_s=1.5"]


def command_lines(path: Path):
    """``(file, argv)`` of every command in the bash blocks of ``path``: continued lines
    joined, comments and a trailing ``&`` dropped, ``a && b`` split, the block's
    ``NAME="..."`` variables expanded, and the seed placeholder ``S`` (``--seeds S``,
    ``docs_S``: "S = 0..4") taken as seed 0."""
    text = path.read_text()
    for block in re.findall(r"```(?:bash|sh)\n(.*?)```", text, flags=re.S):
        variables: dict[str, str] = {}
        for line in re.sub(r"\\\n\s*", " ", block).splitlines():
            line = line.split(" #")[0].strip()
            assignment = re.fullmatch(r"([A-Z][A-Z0-9_]*)=\"(.*)\"", line)
            if assignment:
                variables[assignment[1]] = assignment[2]
                continue
            if line.startswith("#") or not line:
                continue
            line = re.sub(r"\$([A-Z][A-Z0-9_]*)", lambda m, v=variables: v.get(m[1], m[0]), line)
            line = re.sub(r"(?<=[\s_])S(?=\s|$)", "0", line)
            for part in line.split("&&"):
                argv = shlex.split(part.strip().rstrip("&").strip())
                if argv and _ours(argv):
                    yield path.name, argv


def _ours(argv: list[str]) -> bool:
    """A command of this project: ``peg-*``, ``python -m peg_torchrl...``, ``python benchmarks/...``."""
    if argv[0].startswith("peg-"):
        return True
    if argv[0] != "python" or len(argv) < 2:
        return False
    return argv[1].startswith("benchmarks/") or (argv[1] == "-m" and len(argv) > 2
                                                 and argv[2].startswith("peg_torchrl"))


ALL = [c for path in DOCS for c in command_lines(path)]


class _Parsed(Exception):
    pass


def _parse_only(monkeypatch, script_argv, run):
    """Run a script's ``main`` up to its ``parse_args``: a bad flag exits 2 there."""
    original = argparse.ArgumentParser.parse_args

    def parse(self, args=None, namespace=None):
        original(self, args, namespace)
        raise _Parsed

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse)
    monkeypatch.setattr(sys, "argv", script_argv)
    with pytest.raises(_Parsed):
        run()


def test_the_docs_have_command_lines():
    files = {name for name, _ in ALL}
    assert {"README.md", "training.md", "evaluation.md", "results.md", "hardware.md"} <= files
    assert len(ALL) >= 60


def test_readme_commands_run_literally():
    """No ``<run>``-style placeholder: the README's commands name real paths."""
    readme = [argv for name, argv in ALL if name == "README.md"]
    assert all("<" not in arg for argv in readme for arg in argv), readme


@pytest.mark.parametrize("name, argv", ALL, ids=[f"{n}:{' '.join(a)[:60]}" for n, a in ALL])
def test_every_documented_command_line_is_accepted(name, argv, monkeypatch, capsys):
    monkeypatch.setenv("DISPLAY", os.environ.get("DISPLAY", ":0"))  # teleop lines: as on a desktop
    prog = argv[0]
    if any(a.startswith("hydra/sweeper=optuna") for a in argv):
        pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="the [optuna] extra (its own env)")
    if prog in HYDRA_COMMANDS:
        config_name, check = HYDRA_COMMANDS[prog]
        try:
            cli.preflight(prog, config_name, check, argv[1:])
        except SystemExit:
            pytest.fail(f"{name}: {' '.join(argv)}: {capsys.readouterr().err.strip()}")
    elif prog == "peg-report":
        assert len([a for a in argv[1:] if not a.startswith("-")]) == 1
    elif prog == "peg-robot-emulator":
        from peg_torchrl.emulator import parse_args

        parse_args(argv[1:])
    elif argv[:2] == ["python", "-m"]:
        module = argv[2]
        _parse_only(monkeypatch, [module, *argv[3:]], lambda: runpy.run_module(module, run_name="__main__"))
    else:
        script = str(ROOT / argv[1])
        monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
        _parse_only(monkeypatch, [script, *argv[2:]], lambda: runpy.run_path(script, run_name="__main__"))


def smoke_size(argv: list[str]):
    """The smoke-size version of a README command, or ``None`` when it cannot run here
    (a display, a robot, the network)."""
    prog, args = argv[0], list(argv[1:])
    if prog == "pip" or "demos=teleop" in args or any(a.startswith("env=hardware") for a in args):
        return None
    swept = False
    for i, a in enumerate(args):
        key, _, value = a.partition("=")
        if "," in value and not value.startswith("["):
            values = value.split(",")
            args[i] = f"{key}={','.join(values[:1 if swept else 2])}"
            swept = True
    if prog == "peg-train":
        if any(a.startswith("resume=") for a in args):
            return [prog, *args]
        args = [a for a in args if not a.startswith("experiment=")]
        size = ["algo.epochs=2"] if "algo=bc" in args else ["algo.episodes=1"]
        if any(a.startswith("algo=") and "," in a for a in args):
            size = []  # a sweep over algorithms: experiment=smoke sizes each
        return [prog, *args, "experiment=smoke", "env.task.episode.time_limit_s=1.5", "n_demos=2",
                "eval.episodes=1", *size]
    if prog == "peg-eval":
        extra = ["video_opts.episodes=1"] if "video=true" in args else []
        if any(a.startswith("env.num_envs=") for a in args):
            extra.append("env.num_envs=2")
        return [prog, *args, *SMOKE_TASK, "n_episodes=2", "traces=1", *extra]
    if prog == "peg-collect":
        return [prog, *args, *SMOKE_TASK, "n_episodes=1"]
    return [prog, *args]


def _run(argv, cwd):
    prog = argv[0]
    if prog in ENTRY:
        entry = ENTRY[prog]
        cmd = [sys.executable, "-c", f"import sys\nfrom peg_torchrl.cli import {entry}\nsys.exit({entry}())",
               *argv[1:]]
    else:  # python -m ...
        cmd = [sys.executable, *argv[1:]]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("DISPLAY", None)  # headless, as in CI
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


def test_readme_headless_commands_run_at_smoke_size(tmp_path):
    readme = [argv for name, argv in ALL if name == "README.md"]
    quick_start = ROOT / "README.md"
    assert "peg-train resume=outputs/train/latest" in quick_start.read_text()
    ran, smokes = [], []
    for argv in readme:
        smoke = smoke_size(argv)
        if smoke is None or smoke == ["peg-train"] or smoke[0] == "peg-robot-emulator":
            continue  # the quick start's full-size run is the main job itself, not a test
        if smoke in smokes:
            continue  # two commands of the README at one smoke size: run once
        smokes.append(smoke)
        out = _run(smoke, tmp_path)
        assert out.returncode == 0, f"{' '.join(smoke)}\n{out.stdout[-1500:]}\n{out.stderr[-3000:]}"
        noise = [line for line in (out.stdout + out.stderr).splitlines() if NOISE.search(line)]
        assert not noise, f"{' '.join(smoke)} printed more than its own lines: {noise[:5]}"
        ran.append(smoke[:2])
    assert len(ran) >= 10, ran
    assert (tmp_path / "outputs" / "train" / "latest" / "policy.pt").is_file()
    assert (tmp_path / "outputs" / "multirun" / "train" / "latest" / "report.md").is_file()
    videos = list((tmp_path / "outputs" / "eval").glob("*/video.*"))
    assert videos, "peg-eval video=true wrote no video"
