"""peg-eval on trained policies: checkpoint=PATH (exported policy, run dir, half-finished run,
checkpoint file), the JSON/Markdown summary, Fig. 7/8/9, and the bad inputs (missing or
foreign checkpoint, mismatched observation spec) with one clear message each."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module

from peg_torchrl.conf_schema import register
from peg_torchrl.evaluation.plots import image_size, plot_training
from peg_torchrl.evaluation.plots import main as plots_main
from peg_torchrl.evaluation.policies import PolicyEnvMismatchError, PolicyLoadError, load_eval_policy
from peg_torchrl.evaluation.run import EvalConfigError, evaluate_config, objective_value
from peg_torchrl.trainers import train

register()
torch.set_num_threads(1)

SMOKE_TASK = ["env.clearance_um=50", "env.task.geometry.hole_depth_mm=3", "env.task.episode.time_limit_s=1.5"]
QUIET = ["progress=false"]


def compose_cfg(name, overrides):
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        return compose(config_name=name, overrides=overrides)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A finished 3-episode GAIL smoke run (CSV logs, checkpoints, policy.pt)."""
    root = tmp_path_factory.mktemp("gail")
    cfg = compose_cfg("config", ["experiment=smoke", f"demos.path={root / 'demos'}", "n_demos=2",
                                 "algo.episodes=3", "algo.discriminator_iters=2", "algo.ppo_epochs=1",
                                 "eval.episodes=0", "plots=false", *QUIET])
    train(cfg, root / "run")
    return root / "run"


def eval_cfg(*overrides):
    return compose_cfg("eval", [*SMOKE_TASK, *QUIET, *overrides])


def test_eval_of_a_run_dir_writes_summary_and_figures(run_dir, tmp_path):
    cfg = eval_cfg(f"checkpoint={run_dir}", "n_episodes=3", "env.num_envs=3", "compare_untrained=true",
                   "traces=3")
    out = evaluate_config(cfg, tmp_path)
    data = json.loads((tmp_path / "eval.json").read_text())
    assert data["policy"] == "checkpoint" and data["policy_source"] == str(run_dir / "policy.pt")
    assert data["n_episodes"] == 3 and len(data["episodes"]) == 3 and data["untrained"]["n_episodes"] == 3
    for key in ("success_rate", "success_ci95", "insertion_time_mean_s", "insertion_time_median_s",
                "insertion_time_p90_s", "jam_rate", "max_contact_force_n", "max_penetration_um"):
        assert key in data, key
    # failures count at the 1.5 s limit
    assert all(e["duration_s"] == 1.5 for e in data["episodes"] if not e["success"])
    md = (tmp_path / "eval.md").read_text()
    assert "| success rate (Wilson 95 % CI) |" in md and "untrained" in md
    names = ("fig7_traces", "fig8_training", "fig9_actions")
    sizes = {name: image_size(tmp_path / f"{name}.png") for name in names}
    assert sizes == {"fig7_traces": (800, 750), "fig8_training": (750, 780), "fig9_actions": (1000, 700)}
    assert set(out["figures"]) == {"fig7", "fig8", "fig9"}


def test_a_policy_that_always_succeeds_gets_its_fig9(tmp_path):
    # every episode a success: the Wilson interval's upper end is the rate, the plot draws
    from peg_torchrl.evaluation.metrics import EpisodeResult
    from peg_torchrl.evaluation.plots import plot_untrained_vs_trained

    def episodes(success):
        trace = {"action": np.ones(50, dtype=int)}
        return [EpisodeResult(success=success, duration_s=0.5 if success else 1.5, max_penetration_um=0.0,
                              physics_error=False, final_depth_mm=3.0, steps=50, outcome="success" if success
                              else "slow", trace=trace if i == 0 else None) for i in range(4)]

    out = plot_untrained_vs_trained(episodes(False), episodes(True), tmp_path / "fig9.png")
    assert image_size(out) == (1000, 700)


def test_a_failing_figure_never_loses_the_evaluation(tmp_path, monkeypatch):
    from peg_torchrl.evaluation import plots

    def broken(*args, **kwargs):
        raise RuntimeError("no figure today")

    monkeypatch.setattr(plots, "plot_traces", broken)
    with pytest.warns(UserWarning, match="figures failed .RuntimeError: no figure today.; the results are"):
        out = evaluate_config(eval_cfg("policy=push", "n_episodes=1", "traces=1"), tmp_path)
    data = json.loads((tmp_path / "eval.json").read_text())
    assert data["n_episodes"] == 1 and data["figures_error"] == "RuntimeError: no figure today"
    assert out["n_episodes"] == 1 and (tmp_path / "eval.md").is_file()


def test_fig8_reads_the_csv_logs_of_the_run(run_dir, tmp_path, capsys):
    out = plot_training(run_dir, tmp_path / "fig8.png")
    assert image_size(out) == (750, 780) and out.stat().st_size > 10_000
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no training metrics"):
        plot_training(tmp_path / "empty")
    assert plots_main([str(run_dir), "--out", str(tmp_path / "cli.png")]) == 0
    assert image_size(tmp_path / "cli.png") == (750, 780)
    assert plots_main([str(tmp_path / "empty")]) == 2 and "no training metrics" in capsys.readouterr().err


def test_half_finished_run_and_checkpoint_file_load_the_same_weights(run_dir, tmp_path):
    exported = load_eval_policy(run_dir / "policy.pt")
    half = tmp_path / "half"
    (half / "checkpoints").mkdir(parents=True)
    ckpt = sorted((run_dir / "checkpoints").glob("ckpt_*.pt"))[-1]
    (half / "checkpoints" / ckpt.name).write_bytes(ckpt.read_bytes())
    from_dir = load_eval_policy(half)             # no policy.pt: its newest checkpoint
    from_file = load_eval_policy(half / "checkpoints" / ckpt.name)
    for loaded in (from_dir, from_file):
        assert loaded.kind == "checkpoint" and loaded.iteration == 3
        assert loaded.input_shapes == exported.input_shapes
        for key, value in exported.actor.state_dict().items():
            assert torch.equal(loaded.actor.state_dict()[key], value), key
    evaluate_config(eval_cfg(f"checkpoint={half}", "n_episodes=1", "plots=false"), tmp_path / "eval")
    assert json.loads((tmp_path / "eval" / "eval.json").read_text())["n_episodes"] == 1


def test_missing_or_foreign_checkpoint_is_one_clear_error(tmp_path):
    with pytest.raises(PolicyLoadError, match=r"checkpoint='.*nowhere' does not exist: expected an exported"):
        load_eval_policy(tmp_path / "nowhere")
    (tmp_path / "notes.txt").write_text("not a policy")
    with pytest.raises(PolicyLoadError, match=r"notes.txt' cannot be read as a policy or checkpoint"):
        load_eval_policy(tmp_path / "notes.txt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(PolicyLoadError, match=r"other.pt' holds dict, not a peg-torchrl policy"):
        load_eval_policy(tmp_path / "other.pt")
    (tmp_path / "emptyrun").mkdir()
    with pytest.raises(PolicyLoadError, match="is a directory without policy.pt or checkpoints"):
        load_eval_policy(tmp_path / "emptyrun")


@pytest.mark.parametrize("override, match", [
    ("env.window=8", r"observation: the policy expects shape \[16, 12\], the env gives \[8, 12\]; "
                     r"env.window: the policy was trained with 16, the eval env uses 8"),
    ("env.history=2", r"action_history: the policy expects shape \[4, 4\], the env gives \[2, 4\]"),
    ("env.obs_keys=[pose,commanded_wrench]",
     r"env.obs_keys: the policy was trained with \['pose', 'wrench'\]"),
])
def test_mismatched_observation_spec_is_one_clear_error(run_dir, tmp_path, override, match):
    cfg = eval_cfg(f"checkpoint={run_dir}", "n_episodes=1", override)
    with pytest.raises(PolicyEnvMismatchError, match=match) as info:
        evaluate_config(cfg, tmp_path, explicit={override.split("=")[0]})
    assert "Evaluate with the policy's settings: env.window=16 env.eps=0.1 env.history=4" in str(info.value)
    assert not (tmp_path / "eval.json").exists()


def test_policy_settings_are_adopted_when_not_set(run_dir, tmp_path):
    # env.window=8 given but not marked as set by the user (e.g. from a config file default):
    # the policy's window wins and the run goes through
    cfg = eval_cfg(f"checkpoint={run_dir}", "n_episodes=1", "plots=false", "env.window=8")
    evaluate_config(cfg, tmp_path)
    assert json.loads((tmp_path / "eval.json").read_text())["n_episodes"] == 1


@pytest.mark.parametrize("overrides, match", [
    (["policy=clever"], "policy='clever' is invalid"),
    (["policy=push", "checkpoint=x"], "give one of them"),
    (["policy=checkpoint"], "policy=checkpoint needs checkpoint=PATH"),
    (["compare_untrained=true"], "compare_untrained=true needs checkpoint=PATH"),
    (["n_episodes=0"], "n_episodes=0 is invalid"),
    (["env.workers=0"], r"env.workers=0 is invalid: expected 'auto' or an int in 1\.\.1"),
    (["env.num_envs=4", "env.workers=5"], r"env.workers=5 is invalid: expected 'auto' or an int in 1\.\.4"),
])
def test_bad_eval_values_fail_naming_the_setting(tmp_path, overrides, match):
    with pytest.raises(EvalConfigError, match=match):
        evaluate_config(eval_cfg(*overrides), tmp_path)


def test_peg_eval_command_reports_a_missing_checkpoint(tmp_path):
    # a process of its own: Hydra's job logging would keep handlers on this process's streams
    cmd = [str(Path(sys.executable).parent / "peg-eval"), f"checkpoint={tmp_path / 'missing'}",
           f"hydra.run.dir={tmp_path / 'out'}"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 2
    assert out.stderr.strip().startswith(f"peg-eval: checkpoint='{tmp_path / 'missing'}' does not exist")
    assert "Traceback" not in out.stderr


def test_objective_value_for_sweepers():
    result = {"eval": {"success_rate": 0.75, "n_episodes": 4}, "train_wall_s": 12}
    assert objective_value(result, "eval.success_rate") == 0.75
    assert objective_value(result, "train_wall_s") == 12.0
    with pytest.raises(KeyError, match="'success' is not in the result"):
        objective_value(result, "eval.success")
