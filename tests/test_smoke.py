"""Import and smoke tests: that the package installs, imports and runs end to end, with no
figure asserted. CI runs them (``python -m pytest -m smoke``) a second time in an
environment of the newest releases the dependency ranges of pyproject.toml allow, so that
a break in a new MuJoCo, dm_control, TorchRL or torch release shows up as a failure that
names the release (every assertion message carries the versions)."""

import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from peg_torchrl.provenance import describe, environment

pytestmark = pytest.mark.smoke
ROOT = Path(__file__).resolve().parents[1]
VERSIONS = describe(environment())

MODULES = ("peg_torchrl.envs", "peg_torchrl.envs.task", "peg_torchrl.envs.simulations",
           "peg_torchrl.envs.cell", "peg_torchrl.envs.torchrl_env", "peg_torchrl.envs.hardware",
           "peg_torchrl.modules",
           "peg_torchrl.objectives", "peg_torchrl.data", "peg_torchrl.collection", "peg_torchrl.artifacts",
           "peg_torchrl.evaluation", "peg_torchrl.trainers", "peg_torchrl.robot", "peg_torchrl.emulator",
           "peg_torchrl.cli", "peg_torchrl.conf_schema", "peg_torchrl.provenance")


@pytest.mark.parametrize("name", MODULES)
def test_every_public_module_imports(name):
    try:
        importlib.import_module(name)
    except Exception as exc:  # the message names the releases it broke under
        pytest.fail(f"import {name} failed under {VERSIONS}: {type(exc).__name__}: {exc}")


def test_the_simulated_env_passes_torchrl_spec_checks_and_steps():
    import torch
    from torchrl.envs.utils import check_env_specs

    from peg_torchrl.envs import ScriptedExpert, make_env

    for num_envs in (None, 2):
        env = make_env(seed=0, num_envs=num_envs, workers=1, clearance_um=50.0)
        try:
            check_env_specs(env)
        except Exception as exc:
            pytest.fail(f"check_env_specs (num_envs={num_envs}) failed under {VERSIONS}: {exc}")
        policy = ScriptedExpert(seed=0).as_module()
        with torch.no_grad():
            rollout = env.rollout(50, policy)
        assert rollout["next", "observation"].isfinite().all(), VERSIONS
        env.close()


def test_the_dm_control_task_runs_an_expert_episode():
    from peg_torchrl.envs import ScriptedExpert, load

    env = load(seed=0, clearance_um=50.0, time_limit_s=20.0)
    expert, ts = ScriptedExpert(), env.reset()
    while not ts.last():
        ts = env.step(expert.act(ts))
    assert env.task.success and not env.task.physics_error, f"the 50 µm expert episode failed: {VERSIONS}"


def _entry(name: str) -> list[str]:
    """A console script of the package, run by this Python."""
    return [sys.executable, "-c", f"import sys\nfrom peg_torchrl.cli import {name}\nsys.exit({name}())"]


def test_peg_train_and_peg_eval_run_end_to_end(tmp_path):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("DISPLAY", None)
    train = [*_entry("train_main"), "experiment=smoke", "algo.episodes=1", "n_demos=2", "eval.episodes=1",
             "plots=false", f"demos.path={tmp_path / 'demos'}", f"hydra.run.dir={tmp_path / 'run'}"]
    out = subprocess.run(train, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
    assert out.returncode == 0, f"peg-train under {VERSIONS}:\n{out.stderr[-3000:]}"
    assert (tmp_path / "run" / "policy.pt").is_file()
    evaluate = [*_entry("eval_main"), f"checkpoint={tmp_path / 'run'}", "n_episodes=1", "env.clearance_um=50",
                "env.task.episode.time_limit_s=2", f"hydra.run.dir={tmp_path / 'eval'}"]
    out = subprocess.run(evaluate, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
    assert out.returncode == 0, f"peg-eval under {VERSIONS}:\n{out.stderr[-3000:]}"
