"""The speed and latency benchmarks write their figure files (``--figure NAME``) with the
numbers they print and the environment they ran in, and ``benchmarks/speed_figures.py``
renders the README's rows from those files. Each benchmark runs at its tiniest size, its
file written into a temporary tree; train_profile (a whole peg-train run) is tested through
its main with the run replaced by a report of the same shape, and its rows and those of a
two-policy eval_scaling figure from hand-made files. No wall-clock threshold is asserted."""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path

import pytest
from conftest import import_benchmark

from peg_torchrl.provenance import changed_code, environment, file_digest

figures = import_benchmark("figures")
speed_figures = import_benchmark("speed_figures")
ROOT = Path(__file__).resolve().parents[1]
ROWS = dict(speed_figures.ROWS)


def run_with_figure(monkeypatch, tmp_path, name: str, argv: list[str]) -> dict:
    """Run benchmark ``name``'s main with ``--figure name`` (first, then ``argv``) into ``tmp_path``;
    its figure file."""
    bench = import_benchmark(name)
    monkeypatch.setattr(bench, "write", functools.partial(bench.write, root=tmp_path))
    assert bench.main(["--figure", name, *argv]) in (0, None)
    fig = figures.load(name, tmp_path)
    assert fig is not None and fig["name"] == name
    return fig


def check_provenance(fig: dict, script: str, argv: list[str]) -> None:
    assert fig["command"] == f"python benchmarks/{script} " + " ".join(argv)
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d", fig["written_utc"])
    env, now = fig["environments"][0], environment()
    for key in ("python", "torch", "mujoco", "commit", "floats", "cpu", "cores"):
        assert env[key] == now[key], key
    # the benchmark's own code and what it imports, all of it this tree's
    assert changed_code(env) is None and env["code"] != now["code"]
    assert file_digest(ROOT / "benchmarks" / script) in env["code_files"]
    json.dumps(fig["values"], allow_nan=False)  # plain JSON


def rows_text(name: str, fig: dict) -> str:
    rows = ROWS[name](fig)
    assert rows and all(what and value for what, value in rows)
    assert all(value.startswith(fig["written_utc"][:10]) for _, value in rows[:1])
    return "\n".join(f"{what} | {value}" for what, value in rows)


def test_the_readme_lists_the_speed_figures_in_order():
    names = [name for name, _ in figures.readme_rows()]
    order = ["env_speed", "train_profile", "eval_scaling", "cli_latency", "policy_latency", "link"]
    assert [n for n in names if n in order] == order


def test_env_speed_writes_the_rates_it_prints(monkeypatch, tmp_path, capsys):
    argv = ["--steps", "30", "--batch", "1", "2", "--repeats", "1"]
    fig = run_with_figure(monkeypatch, tmp_path, "env_speed", argv)
    out = capsys.readouterr().out
    check_provenance(fig, "env_speed.py", ["--figure", "env_speed", *argv])
    v = fig["values"]
    assert v["steps"] == 30 and v["batches"] == [1, 2] and len(v["load_average"]) == 3
    names = [loop["loop"] for loop in v["loops"]]
    assert names[:2] == [f"raw mj_step x {v['substeps']} substeps", v["reference"]] and len(names) == 8
    for loop in v["loops"]:  # the line it printed, from the file's numbers
        span = f"[{loop['steps_per_s_min']:.0f}-{loop['steps_per_s_max']:.0f}]"
        assert (f"{loop['loop']:48s} {loop['steps_per_s']:9.0f} {span:>13s} {loop['x_real_time']:12.1f} "
                f"{loop['vs_dm_control']:14.2f}") in out.splitlines(), loop["loop"]
    text = rows_text("env_speed", fig)
    loops = {loop["loop"]: loop for loop in v["loops"]}
    for name in ("PegInHoleEnv num_envs=2 + transforms", "PegInHoleEnv num_envs=1 + transforms",
                 "torchrl DMControlWrapper + transforms"):
        assert f"{loops[name]['vs_dm_control']:.2f}×" in text
    assert f"{v['loops'][0]['x_real_time']:.1f}× ({v['loops'][0]['steps_per_s']:.0f} steps/s)" in text
    assert "30 steps" in text


def test_env_speed_figure_only_for_the_env_loops():
    bench = import_benchmark("env_speed")
    with pytest.raises(SystemExit):
        bench.main(["--transforms", "--figure", "env_speed"])


def _report(overrides: list[str], workers, wall: float) -> dict:
    """A report of the shape train_profile.profile returns."""
    seconds = {c: 1.0 for c in import_benchmark("train_profile").CATEGORIES}
    seconds["physics"] = wall / 3
    prov = {**environment(entries=[ROOT / "benchmarks" / "train_profile.py"]), "date_utc": "2026-12-17 10:00",
            "host": "h", "load_avg_1min": 1.04}
    return {"overrides": overrides, "wall_s": wall, "seconds": seconds, "control_steps": 60000,
            "physics_calls": 3000, "wall_over_physics": 3.0, "train_wall_s": wall - 30,
            "eval_success_rate": 0.95, "eval_insertion_time_mean_s": 12.14, "eval_episodes": 20,
            "workers": workers, "provenance": prov}


def test_train_profile_writes_each_runs_times(monkeypatch, tmp_path, capsys):
    bench = import_benchmark("train_profile")
    monkeypatch.setattr(bench, "profile", lambda overrides, run_dir: _report(overrides, "auto", 150.0))
    fig = run_with_figure(monkeypatch, tmp_path, "train_profile", [])
    out = capsys.readouterr().out
    check_provenance(fig, "train_profile.py", ["--figure", "train_profile"])
    (run,) = fig["values"]["runs"]
    assert run["wall_s"] == 150.0 and run["physics_s"] == 50.0 and run["wall_over_physics"] == 3.0
    assert run["train_wall_s"] == 120.0 and run["control_steps_per_physics_s"] == 1200.0
    assert "wall / physics = 3.00" in out and "physics-only time of these steps: 50.0 s" in out
    text = rows_text("train_profile", fig)
    assert "150 s; 120 s; 50 s; 3.00" in text and "19/20, 12.1 s" in text and "default" in text

    # --workers: one run per value, each in a process of its own, back to back
    runs = iter([_report(["env.workers=1"], 1, 160.0), _report(["env.workers=auto"], "auto", 144.0)])
    monkeypatch.setattr(bench, "run_alone", lambda args, overrides, k: next(runs))
    fig = run_with_figure(monkeypatch, tmp_path, "train_profile", ["--workers", "1", "auto"])
    assert [r["workers"] for r in fig["values"]["runs"]] == [1, "auto"]
    text = rows_text("train_profile", fig)
    assert "`env.workers=1` / `env.workers=auto`; 2 runs back to back" in text
    assert "160 / 144 s; 130 / 114 s; 53 / 48 s; 3.00 / 3.00" in text


def test_train_profile_writes_a_real_runs_times(monkeypatch, tmp_path, capfd):
    """A smoke run, profiled in a process of its own (--workers), its figures as printed; its
    report accounts for the whole run (every category reached, little left unattributed: a
    renamed function the benchmark patches would fall through to "other")."""
    monkeypatch.chdir(tmp_path)
    argv = ["--quick", "--workers", "1", "--json", str(tmp_path / "profile.json"), "--", "algo.episodes=1",
            "eval.episodes=1", "n_demos=2", f"demos.path={tmp_path / 'demos'}", "plots=false"]
    fig = run_with_figure(monkeypatch, tmp_path, "train_profile", argv)
    out = capfd.readouterr().out
    (report,) = json.loads((tmp_path / "profile.json").read_text())
    for category in ("physics", "task Python", "TorchRL env, transforms, rollout", "policy inference",
                     "PPO update", "discriminator", "held-out evaluation", "checkpoint and log I/O", "setup"):
        assert report["seconds"][category] > 0, category
    assert report["seconds"]["other"] < 0.1 * report["wall_s"]
    assert "physics" in out and "wall / physics" in out
    (run,) = fig["values"]["runs"]
    assert run["overrides"][0] == "experiment=smoke" and run["overrides"][-1] == "env.workers=1"
    assert run["workers"] == 1 and run["eval_episodes"] == 1 and run["control_steps"] >= 2 * 250
    assert f"wall {run['wall_s']:.1f} s" in out
    assert (f"physics-only time of these steps: {run['physics_s']:.1f} s "
            f"({run['control_steps_per_physics_s']:.0f} control steps/s); wall / physics = "
            f"{run['wall_over_physics']:.2f}") in out
    assert (f"held-out: success {run['eval_success_rate']:.0%}, insertion time mean "
            f"{run['eval_insertion_time_mean_s']:.2f} s") in out
    script = ROOT / "benchmarks" / "train_profile.py"
    assert fig["environments"][0]["code"] == environment(entries=[script])["code"]
    text = rows_text("train_profile", fig)
    assert f"{run['wall_s']:.0f} s; {run['train_wall_s']:.0f} s; {run['physics_s']:.0f} s; " \
           f"{run['wall_over_physics']:.2f}" in text


def test_eval_scaling_writes_the_speed_ups_it_prints(monkeypatch, tmp_path, capsys):
    argv = ["--episodes", "2", "--repeats", "1"]
    fig = run_with_figure(monkeypatch, tmp_path, "eval_scaling", argv)
    out = capsys.readouterr().out
    check_provenance(fig, "eval_scaling.py", ["--figure", "eval_scaling", *argv])
    v = fig["values"]
    (policy,) = v["policies"]
    assert policy["policy"] == "scripted expert" and v["workers"] == [1, 2] and v["cores"] >= 1
    lines = out.splitlines()
    for r in policy["by_workers"]:  # the line it printed, from the file's numbers
        span = f"[{r['wall_s_min']:.2f}-{r['wall_s_max']:.2f}]"
        assert (f"{r['workers']:7d} {r['wall_s']:8.2f} {span:>13s} {r['steps_per_s']:9.0f} "
                f"{r['speed_up']:9.2f} {r['physics_s']:10.2f} {r['physics_speed_up']:17.2f}") in lines
    two = v["batch_alone"][1]
    assert f"2 workers {two['steps_per_s']:.0f} steps/s ({two['speed_up']:.2f}x)" in out
    text = rows_text("eval_scaling", fig)
    assert f"{policy['by_workers'][1]['speed_up']:.2f}×" in text
    assert f"the physics in it {policy['by_workers'][1]['physics_speed_up']:.2f}×" in text
    assert f"the batch alone {two['speed_up']:.2f}×" in text and "2 workers vs 1" in text


def test_eval_scaling_rows_of_two_policies():
    def policy(name, speed, physics):
        return {"policy": name, "success_rate": 1.0, "insertion_time_mean_s": 11.0,
                "by_workers": [{"workers": 1, "speed_up": 1.0, "physics_speed_up": 1.0},
                               {"workers": 2, "speed_up": speed, "physics_speed_up": physics}]}

    fig = {"written_utc": "2026-12-17 10:00", "values": {
        "episodes": 20, "repeats": 3, "workers": [1, 2], "cores": 2, "load_average": [1.04, 1.0, 0.9],
        "policies": [policy("scripted expert", 1.31, 1.55),
                     policy("policy outputs/train/latest", 1.38, 1.61)],
        "batch_alone": [{"workers": 1, "speed_up": 1.0}, {"workers": 2, "speed_up": 1.876}]}}
    ((what, value),) = speed_figures.eval_scaling_rows(fig)
    assert "20-start batched evaluation, 2 workers vs 1 (median of 3, load 1.0, 2 cores)" in what
    assert "scripted expert / policy outputs/train/latest" in what
    assert value == ("2026-12-17: 1.31× / 1.38× (the physics in it 1.55× / 1.61×; the machine gives the "
                     "batch alone 1.88×)")


def test_cli_latency_times_the_typo_to_its_exit(monkeypatch, tmp_path, capsys):
    fig = run_with_figure(monkeypatch, tmp_path, "cli_latency", ["--repeats", "2"])
    out = capsys.readouterr().out
    check_provenance(fig, "cli_latency.py", ["--figure", "cli_latency", "--repeats", "2"])
    v = fig["values"]
    assert [c["command"] for c in v["commands"]] == ["peg-train algo.episdes=3", "peg-eval n_episods=3"]
    assert len(v["load_average"]) == 3 and v["repeats"] == 2
    text = rows_text("cli_latency", fig)
    for c in v["commands"]:
        assert c["exit_codes"] == [2, 2] and len(c["wall_s"]) == 2
        assert "did you mean" in c["stderr_first_line"] and c["stderr_first_line"] in out
        assert (f"{c['command']}: median {c['wall_s_median']:.2f} s (min {c['wall_s_min']:.2f}, max "
                f"{c['wall_s_max']:.2f}); exit codes [2, 2]") in out
        assert f"{c['wall_s_median']:.2f} s ({c['wall_s_min']:.2f}–{c['wall_s_max']:.2f})" in text
    assert "exit 2;" in text and "`peg-train algo.episdes=3`" in text


def test_cli_latency_fails_on_another_exit_code(monkeypatch, tmp_path):
    bench = import_benchmark("cli_latency")
    monkeypatch.setattr(bench, "EXPECTED_EXIT", 3)
    monkeypatch.setattr(bench, "write", functools.partial(bench.write, root=tmp_path))
    assert bench.main(["--repeats", "1", "--figure", "cli_latency"]) == 1
    assert figures.load("cli_latency", tmp_path) is None


def test_policy_latency_writes_the_percentiles_it_prints(monkeypatch, tmp_path, capsys):
    argv = ["--iters", "50", "--warmup", "5"]
    fig = run_with_figure(monkeypatch, tmp_path, "policy_latency", argv)
    out = capsys.readouterr().out
    check_provenance(fig, "policy_latency.py", ["--figure", "policy_latency", *argv])
    v = fig["values"]
    assert v["iters"] == 50 and v["threads"] == 1 and set(v["paths"]) == {"network", "actor", "actor_mode"}
    for name, p in v["paths"].items():
        assert (f"{name:<12} {p['wall_p50_us']:9.1f} {p['wall_p99_us']:9.1f} {p['wall_max_us']:9.1f} "
                f"{p['cpu_p50_us']:9.1f} {p['cpu_p99_us']:9.1f}") in out
    text = rows_text("policy_latency", fig)
    for name in ("network", "actor"):
        p = v["paths"][name]
        assert f"{p['wall_p50_us'] / 1e3:.2f} / {p['wall_p99_us'] / 1e3:.2f} ms" in text


@pytest.mark.realtime
def test_link_writes_the_round_trip_and_cut_it_prints(monkeypatch, tmp_path, capsys):
    argv = ["--only", "rtt", "cut", "--rtt", "20", "--cuts", "2"]
    fig = run_with_figure(monkeypatch, tmp_path, "link", argv)
    out = capsys.readouterr().out
    check_provenance(fig, "link.py", ["--figure", "link", *argv])
    v = fig["values"]
    assert v["round_trip_replies"] == "polling" and v["reply_spin_s"] > 0 and len(v["load_average"]) == 3
    hold, run, cut = v["round_trip"]["HOLD"], v["round_trip"]["RUN"], v["cut"]
    assert hold["n"] == 20 and cut["cuts"] == 2
    assert (f"round trip HOLD (20 at 100 Hz, python emulator): p50 {hold['rtt_us_p50']:.0f} us, p99 "
            f"{hold['rtt_us_p99']:.0f} us") in out
    assert f"loop {run['loop_rate_hz']:.2f} Hz" in out
    assert f"max {cut['cut_to_safe_stop_ms_max']:.1f} ms" in out
    text = rows_text("link", fig)
    assert (f"{hold['rtt_us_p50'] / 1e3:.2f} / {hold['rtt_us_p99'] / 1e3:.2f} ms, "
            f"{run['loop_rate_hz']:.1f} Hz, {cut['cut_to_safe_stop_ms_max']:.1f} ms") in text
    assert "polling for replies" in text and f"{cut['stopped']} of 2 cuts" in text


def test_link_figure_needs_the_round_trip_and_the_cut():
    bench = import_benchmark("link")
    with pytest.raises(SystemExit):
        bench.main(["--only", "rtt", "--figure", "link"])
