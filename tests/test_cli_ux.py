"""The command lines as a newcomer meets them: every preset composes with every algorithm
and env, a bad key or value is one line and status 2 before torch is imported (and leaves
no run dir), Hydra's ``+key`` hint does not get around the schemas, the schema snapshot the
commands compose with is the code's."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from peg_torchrl import conf_snapshot, config_checks
from peg_torchrl.conf_schema import SCHEMAS, register

CONF = Path(__file__).resolve().parents[1] / "conf"
PRESETS = [None] + sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))
ALGOS = sorted(p.stem for p in (CONF / "algo").glob("*.yaml"))
ENVS = sorted(p.stem for p in (CONF / "env").glob("*.yaml"))
COMMANDS = {"peg-train": "train_main", "peg-eval": "eval_main", "peg-collect": "collect_main"}


def run_command(prog, args, cwd, check_torch=False):
    """``prog args`` in a fresh interpreter in ``cwd``; with ``check_torch`` the last stdout
    line says whether torch had been imported when the command exited."""
    code = f"from peg_torchrl.cli import {COMMANDS[prog]} as main\n"
    if check_torch:
        code = ("import sys, atexit\n"
                "atexit.register(lambda: print('torch imported:', 'torch' in sys.modules))\n") + code
    code += "main()"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("env", ENVS)
def test_every_preset_composes_with_every_algo_and_env(preset, algo, env):
    register()
    overrides = [f"algo={algo}", f"env={env}"] + ([f"experiment={preset}"] if preset else [])
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    config_checks.fold_clearance(cfg)
    config_checks.check_train(cfg)
    assert cfg.algo.name == algo
    if preset == "smoke":  # its sizes reach every algorithm
        assert (cfg.algo.epochs if algo == "bc" else cfg.algo.episodes) <= 20
        assert cfg.env.task.geometry.clearance_um == 50.0


@pytest.mark.parametrize("args, expected", [
    (["algo.episdes=3"], "algo.episdes is not a setting of algo: did you mean algo.episodes?"),
    (["+algo.episdes=3"], "algo.episdes is not a setting of algo: did you mean algo.episodes?"),
    (["++algo.episdes=3"], "algo.episdes is not a setting of algo: did you mean algo.episodes?"),
    (["algo=gial"], "algo=gial is not a choice of algo: expected one of bc, gail, ppo"),
    (["algo=gail_schema"], "algo=gail_schema is not a choice of algo: expected one of bc, gail, ppo"),
    (["algo.episodes=0"], "algo.episodes=0 is invalid: expected an integer >= 1"),
    (["algo.episodes=many"], "algo.episodes: Value 'many' of type 'str' could not be converted to Integer"),
    (["env.clearance_um=-1"], "env.clearance_um=-1.0 is invalid: expected > 0"),
    (["env.workers=0"], "env.workers=0 is invalid: expected 'auto' or an int in 1..20"),
    (["env.task.episode.success_tolerance_mm=30"], "episode.success_tolerance_mm=30.0 is invalid"),
    (["seed=0,1"], "seed=0,1 sweeps seed: add -m (--multirun)"),
    (["-m", "algo=gail,bc", "algo.episodes=3"], "algo.episodes is not a setting of algo"),
    (["seed=-5"], "seed=-5 is invalid: expected an integer in [0, 4294967296)"),
    (["seed=18446744073709551616"], "seed=18446744073709551616 is invalid"),
    (["env.task.episode.time_limit_s=1e-9"], "episode.time_limit_s=1e-09 is invalid: expected >= "
                                             "episode.control_timestep_s"),
    (["env.history=-1"], "env.history=-1 is invalid: expected an integer >= 1"),
    (["env.num_envs=0"], "env.num_envs=0 is invalid"),
    (["env.num_envs=-3"], "env.num_envs=-3 is invalid"),
    (["env=hardware", "env.task.start.height_mm=500", "env.task.start.xy_range_mm=200"],
     "env.task.start.xy_range_mm=200.0 is invalid: expected <= safety.workspace_xy_mm=5 mm"),
    (["env.task.start.xy_range_mm=1e6"], "env.task.start.xy_range_mm=1000000.0 is invalid: expected in "
                                         "[0, 16.003] mm (every start holds the peg over the simulated"),
    (["env.robot.latency_periods=100000"], "env.robot.latency_periods=100000 is invalid: expected an integer "
                                           "in 0..2999 control periods (fewer than the episode's 3000"),
    (["experiment=smoke", "env.randomize.latency_periods=[0,250]"],
     "env.randomize.latency_periods=[0, 250] is invalid: expected [low, high] with high <= 249 control"),
])
def test_a_bad_key_or_value_is_one_line_before_torch_and_leaves_no_run_dir(tmp_path, args, expected):
    out = run_command("peg-train", args, tmp_path, check_torch=True)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("peg-train: ") and expected in lines[0], out.stderr
    assert out.stdout.strip().splitlines()[-1] == "torch imported: False"
    assert not (tmp_path / "outputs").exists()


@pytest.mark.parametrize("prog, args, expected", [
    ("peg-eval", ["n_episods=3"], "n_episods is not a setting of the config: did you mean n_episodes?"),
    ("peg-eval", ["algo=bc"], "algo"),  # peg-train's group, no peg-eval setting
    ("peg-eval", ["env.num_envs=0"], "env.num_envs"),
    ("peg-collect", ["demos.pth=x"], "demos.pth is not a setting of demos: did you mean demos.path?"),
    ("peg-collect", ["n_episodes=-1"], "n_episodes=-1 is invalid: expected an integer >= 0"),
    ("peg-eval", ["n_episodes=0"], "n_episodes=0 is invalid: expected an integer >= 1"),
    ("peg-eval", ["seed=-1"], "seed=-1 is invalid"),
    ("peg-collect", ["demos=scripted", "env=hardware", "n_episodes=1"], "demos=scripted records"),
])
def test_eval_and_collect_errors_are_one_line(tmp_path, prog, args, expected):
    out = run_command(prog, args, tmp_path)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: ") and expected in lines[0], out.stderr
    assert not any(p.is_dir() for p in (tmp_path / "outputs").glob("*/*"))


def test_a_user_error_found_after_start_is_one_line_and_removes_the_empty_run_dir(tmp_path):
    out = run_command("peg-train", [f"resume={tmp_path / 'nowhere'}"], tmp_path)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "nowhere" in lines[0], out.stderr
    assert not any((tmp_path / "outputs").glob("train/*"))


def test_the_snapshot_rebuilds_the_live_schemas():
    rebuilt = conf_snapshot.rebuild()
    assert set(rebuilt) == set(SCHEMAS)
    for key, live in SCHEMAS.items():
        assert OmegaConf.to_yaml(OmegaConf.structured(rebuilt[key])) == \
            OmegaConf.to_yaml(OmegaConf.structured(live)), key
    assert conf_snapshot.describe(rebuilt) == conf_snapshot.load_snapshot()


def test_the_shipped_snapshot_is_current():
    conf_snapshot.check_current()  # else: python -m peg_torchrl.conf_snapshot --write


def test_a_stale_snapshot_is_refused_naming_the_command_that_renews_it(tmp_path, monkeypatch):
    data = conf_snapshot.load_snapshot()
    stale = json.loads(json.dumps(data))
    gail = next(v for k, v in stale["classes"].items() if k.endswith("GAILAlgoConfig"))
    next(f for f in gail["fields"] if f["name"] == "episodes")["default"] = 21
    path = tmp_path / "schemas.json"
    path.write_text(json.dumps(stale))
    monkeypatch.setattr(conf_snapshot, "snapshot_path", lambda: path)
    conf_snapshot.load_snapshot.cache_clear()
    try:
        with pytest.raises(conf_snapshot.StaleSnapshotError, match="conf_snapshot --write"):
            conf_snapshot.check_current()
    finally:
        conf_snapshot.load_snapshot.cache_clear()
