"""Multirun sweeps: a 2x2 peg-train multirun through the joblib launcher and its report
(table and learning curves over seeds), partial and broken multirun dirs, one smoke job
through submitit_local (the Slurm launcher's code path), the launcher and sweeper presets,
and seeds that fully determine a run."""

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from hydra import compose, initialize_config_module

from peg_torchrl.cli import report_main
from peg_torchrl.conf_schema import available_cores, register
from peg_torchrl.evaluation.plots import image_size
from peg_torchrl.evaluation.report import SweepError, mean_ci95, report_sweep
from peg_torchrl.evaluation.run import evaluate_config
from peg_torchrl.trainers import build_env, train
from peg_torchrl.trainers.run import prepare_demos

register()
torch.set_num_threads(1)
BIN = Path(sys.executable).parent
CONF = Path(__file__).resolve().parents[1] / "conf"
# A GAIL smoke job in seconds: 1.5 s episodes, 2 episodes, one PPO epoch, one held-out episode.
TINY = ["experiment=smoke", "env.task.episode.time_limit_s=1.5", "algo.episodes=2", "algo.ppo_epochs=1",
        "eval.episodes=1", "n_demos=2", "progress=false", "plots=false"]


def compose_train(overrides, hydra=False):
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        return compose(config_name="config", overrides=overrides, return_hydra_config=hydra)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """Demos recorded once, before any parallel job reads them."""
    path = tmp_path_factory.mktemp("demos") / "smoke"
    cfg = compose_train([*TINY, f"demos.path={path}"])
    prepare_demos(cfg, build_env(cfg))
    return path


def peg_train_multirun(tmp_path, demos, *overrides, timeout=600):
    cmd = [str(BIN / "peg-train"), "-m", *TINY, f"demos.path={demos}", *overrides,
           f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    return tmp_path / "sweep"


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, demos):
    """seed=0,1 x algo.discriminator_iters=1,2 through hydra/launcher=joblib, 2 processes."""
    tmp = tmp_path_factory.mktemp("multirun")
    return peg_train_multirun(tmp, demos, "seed=0,1", "algo.discriminator_iters=1,2", "hydra/launcher=joblib",
                              "hydra.launcher.n_jobs=2")


def test_joblib_multirun_and_its_report(sweep, tmp_path):
    assert sorted(p.name for p in sweep.iterdir() if p.name.isdigit()) == ["0", "1", "2", "3"]
    # env.workers=auto in a job of 2 parallel jobs: the cores shared between them
    job_cfg = yaml.safe_load((sweep / "0" / "config.yaml").read_text())
    assert job_cfg["env"]["workers"] == max(1, available_cores() // 2)
    report = report_sweep(sweep, out_dir=tmp_path)
    assert report.finished and len(report.runs) == 4
    cells = {c["cell"]: c for c in report.cells}
    assert set(cells) == {"algo.discriminator_iters=1", "algo.discriminator_iters=2"}
    for cell in cells.values():
        assert cell["runs"] == cell["finished"] == 2 and cell["seeds"] == [0, 1]
        rates = [r.metrics["success rate"] for r in report.runs if r.cell == cell["cell"]]
        assert cell["success rate"]["mean"] == pytest.approx(sum(rates) / 2)
        times = [r.metrics["insertion time mean (s)"] for r in report.runs if r.cell == cell["cell"]]
        mean, lo, hi = mean_ci95(times)
        assert cell["insertion time mean (s)"]["mean"] == pytest.approx(mean)
    assert "experiment=smoke" in report.common
    md = (tmp_path / "report.md").read_text()
    assert "| algo.discriminator_iters=1 | 2 / 2 | 0,1 |" in md and "Runs not finished" not in md
    width, height = image_size(tmp_path / "report.png")
    assert (width, height) == (800, 480)
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["finished"] and len(data["runs"]) == 4
    # peg-eval sweep=DIR: the same report into the eval's run dir
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        cfg = compose(config_name="eval", overrides=[f"sweep={sweep}"])
    out = evaluate_config(cfg, tmp_path / "eval")
    assert out["finished"] and (tmp_path / "eval" / "report.md").read_text() == md


def test_report_names_missing_incomplete_and_failed_runs(sweep, tmp_path, capsys):
    broken = tmp_path / "broken"
    shutil.copytree(sweep, broken)
    (broken / "1" / "metrics.json").unlink()                      # killed after training began
    shutil.rmtree(broken / "2")                                    # never launched
    for name in ("metrics.json", "metrics.jsonl"):
        (broken / "3" / name).unlink()
    shutil.rmtree(broken / "3" / "checkpoints")
    (broken / "3" / "cli.log").write_text("Error executing job with overrides: [...]\nTraceback (most recent "
                                          "call last):\nRuntimeError: physics exploded\n")
    report = report_sweep(broken, out_dir=tmp_path / "out")
    status = {r.job: r.status for r in report.runs}
    assert status == {0: "finished", 1: "incomplete", 2: "missing", 3: "failed"}
    reasons = {r.job: r.reason for r in report.runs}
    assert "after 2 training episodes" in reasons[1] and "RuntimeError: physics exploded" in reasons[3]
    assert not report.finished
    md = (tmp_path / "out" / "report.md").read_text()
    assert "## Runs not finished (3 of 4)" in md
    assert "- job 2 (algo.discriminator_iters=1, seed 1): **missing**" in md  # from multirun.yaml
    # the command: same report, exit status 1 while runs are not finished
    assert report_main([str(broken), "--out", str(tmp_path / "cmd")]) == 1
    assert "**failed**" in capsys.readouterr().out


def test_mean_ci95_hand_computed():
    # 1, 2, 3: mean 2, s = 1, t(0.975, 2) = 4.302653 -> 2 +- 4.302653 / sqrt(3)
    mean, lo, hi = mean_ci95([1.0, 2.0, 3.0])
    assert mean == 2.0 and hi - mean == pytest.approx(4.302653 / math.sqrt(3), rel=1e-6)
    assert mean_ci95([5.0]) == (5.0, None, None) and math.isnan(mean_ci95([])[0])


def test_empty_and_wrong_dirs(tmp_path, capsys):
    with pytest.raises(SweepError, match="is not a directory"):
        report_sweep(tmp_path / "nowhere")
    (tmp_path / "plain").mkdir()
    with pytest.raises(SweepError, match="is not a multirun dir: expected multirun.yaml"):
        report_sweep(tmp_path / "plain")
    assert report_main([str(tmp_path / "plain")]) == 2
    assert capsys.readouterr().err.startswith("peg-report: sweep=")
    # a multirun that launched nothing yet: every job missing, no plot, no crash
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "multirun.yaml").write_text(yaml.safe_dump({"hydra": {
        "sweeper": {"_target_": "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"},
        "overrides": {"task": ["seed=0,1,2", "algo=gail,bc"]}}}))
    report = report_sweep(empty)
    assert [r.status for r in report.runs] == ["missing"] * 6 and report.plot_path is None
    assert report.runs[1].overrides == ["seed=0", "algo=bc"]


def test_submitit_local_runs_a_smoke_job(tmp_path, demos):
    sweep = peg_train_multirun(tmp_path, demos, "seed=3", "hydra/launcher=submitit_local",
                               "hydra.launcher.timeout_min=10")
    metrics = json.loads((sweep / "0" / "metrics.json").read_text())
    assert metrics["config"]["seed"] == 3 and metrics["eval"]["n_episodes"] == 1
    assert list((sweep / ".submitit").glob("*/*_result.pkl"))  # ran as a submitit job
    assert report_sweep(sweep, out_dir=tmp_path / "r").finished


def test_slurm_and_local_launcher_presets_compose():
    cfg = compose_train(["hydra/launcher=slurm", "hydra.launcher.partition=cpu"], hydra=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher") and launcher.partition == "cpu"
    assert launcher.timeout_min == 120 and launcher.cpus_per_task == 2 and launcher.mem_gb == 8
    cfg = compose_train(["hydra/launcher=local"], hydra=True)
    assert cfg.hydra.launcher._target_.endswith("JoblibLauncher")
    assert cfg.hydra.launcher.n_jobs == available_cores()  # one job per core this process may use


def test_optuna_preset_searches_existing_settings():
    preset = yaml.safe_load((CONF / "hydra" / "sweeper" / "optuna_gail.yaml").read_text())
    assert preset["defaults"][0] == "optuna" and preset["direction"] == "maximize"
    # every searched key exists in the GAIL config with its first candidate value
    first = re.compile(r"(?:choice|interval)\(([^,)]+)")
    overrides = [f"{key}={first.search(space).group(1).strip()}" for key, space in preset["params"].items()]
    cfg = compose_train(overrides + ["objective=eval.success_rate"])
    assert cfg.algo.discriminator_iters == 50 and cfg.objective == "eval.success_rate"


def test_seeds_fully_determine_a_run(demos, tmp_path):
    cfg = compose_train([*TINY, f"demos.path={demos}", "seed=5"])
    a, b = train(cfg, tmp_path / "a"), train(cfg, tmp_path / "b")
    ha, hb = (json.loads((tmp_path / d / "metrics.json").read_text())["history"] for d in "ab")
    for row in (*ha, *hb):
        row.pop("wall_s")
    assert ha == hb and a["eval"] == b["eval"]
    assert all(math.isfinite(r["loss_discriminator"]) for r in ha)
    other = train(compose_train([*TINY, f"demos.path={demos}", "seed=6"]), tmp_path / "c")
    hc = json.loads((tmp_path / "c" / "metrics.json").read_text())["history"]
    assert [r["loss_discriminator"] for r in hc] != [r["loss_discriminator"] for r in ha]
    assert other["run_dir"] != a["run_dir"]
