"""Benchmarks' own logic: a saved sample-efficiency run is reused only where it was measured
(its environment, its demos' content, its code), and the fidelity benchmark's substep
sampling reads deeper without changing the episode. (The profile benchmark's accounting is
checked with its figure, in test_speed_figures.py.)"""

import shutil
from pathlib import Path

from conftest import import_benchmark

ROOT = Path(__file__).resolve().parents[1]


def test_a_saved_sample_efficiency_run_is_reused_only_in_its_own_environment(tmp_path):
    """Another torch (or numpy, torchrl, ...) or another code digest (one line of a trainer)
    makes the benchmark run again; --allow-stale reuses the run, marked; --from-runs applies
    the same check (it calls the same function)."""
    from omegaconf import OmegaConf

    from peg_torchrl.conf_schema import register

    register()
    bench = import_benchmark("sample_efficiency")
    args = bench.build_parser().parse_args(["--demos", str(tmp_path / "demos")])
    cfg = bench.compose(bench.overrides("gail", 0, args))
    saved = {"algo": "gail", "seed": 0, "curve": [], "env": OmegaConf.to_container(cfg.env, resolve=True),
             "algo_config": OmegaConf.to_container(cfg.algo, resolve=True),
             "overrides": bench.overrides("gail", 0, args), "simulator_versions": bench.simulator_versions(),
             "demos": None, "environment": dict(bench.measured_in())}
    run, problem = bench.reusable(saved, "gail", 0, args)
    assert problem is None and run["stale"] == []
    for key, value in (("torch", "0.0.1"), ("numpy", "0.0.1"), ("code", "0" * 16)):
        old = {**saved, "environment": {**saved["environment"], key: value}}
        run, problem = bench.reusable(old, "gail", 0, args)
        assert run is None and f"{key} {value} -> {bench.measured_in()[key]}" in problem, problem
        stale_args = bench.build_parser().parse_args(["--demos", str(tmp_path / "demos"), "--allow-stale"])
        run, problem = bench.reusable(old, "gail", 0, stale_args)
        assert problem is None and run["stale"] == [f"{key} {value} -> {bench.measured_in()[key]}"]
    # a run saved before the environment was recorded is stale too; other settings never reuse
    run, problem = bench.reusable({k: v for k, v in saved.items() if k != "environment"}, "gail", 0, args)
    assert run is None and "no environment recorded" in problem
    run, problem = bench.reusable({**saved, "overrides": ["algo=gail"]}, "gail", 0, stale_args)
    assert run is None and "other settings (overrides)" in problem
    # a stale run is marked in the table it enters
    table = bench.aggregate([{**saved, "stale": ["torch 0.0.1 -> 2"], "train_wall_s": 1.0,
                              "curve": [{"step": 20, "success": 1.0, "time": 11.0}]}])
    assert table["gail"]["stale"] == ["seed 0: torch 0.0.1 -> 2"]


def test_fidelity_substep_sampling_reads_deeper_without_changing_the_episode():
    """--substeps steps the physics one substep at a time and reads the penetration after
    each: the same episode (stepping 80 substeps at once or one at a time is the same
    physics), a maximum at least the per-step one."""
    fidelity = import_benchmark("fidelity")
    overrides = (("clearance_um", 6.0), ("time_limit_s", 3.0))
    job = fidelity.Job(("grid", 6.0, 2.0, 0.000125), overrides, 1, "expert")
    coarse = fidelity.run_job(job)
    fidelity.SUBSTEPS = True
    try:
        fine = fidelity.run_job(job)
    finally:
        fidelity.SUBSTEPS = False
    assert "penetration_substep_um" not in coarse
    assert {k: v for k, v in fine.items() if k != "penetration_substep_um"} == coarse
    assert fine["penetration_substep_um"] >= fine["penetration_um"] > 0
    assert fine["env"] == fidelity.ENV_ID


def test_a_saved_sample_efficiency_run_is_keyed_on_the_demos_content_and_the_benchmarks_code(tmp_path):
    """The demonstrations by content, not path: the same episodes recorded again are the same,
    other episodes at the same path are not; one line of the benchmark's own code (its
    untrained() evaluation) makes its runs measure again."""
    from omegaconf import OmegaConf

    from peg_torchrl import provenance
    from peg_torchrl.collection import record_scripted
    from peg_torchrl.conf_schema import register

    register()
    bench = import_benchmark("sample_efficiency")
    demos = tmp_path / "demos"
    task = dict(clearance_um=50.0, hole_depth_mm=3.0)
    record_scripted(demos, 2, seed=0, progress=False, **task)
    args = bench.build_parser().parse_args(["--demos", str(demos)])
    cfg = bench.compose(bench.overrides("gail", 0, args))
    saved = {"algo": "gail", "seed": 0, "curve": [], "env": OmegaConf.to_container(cfg.env, resolve=True),
             "algo_config": OmegaConf.to_container(cfg.algo, resolve=True),
             "overrides": bench.overrides("gail", 0, args), "simulator_versions": bench.simulator_versions(),
             "demos": bench.demos_digest(demos), "environment": dict(bench.measured_in())}
    assert saved["demos"] is not None and bench.reusable(saved, "gail", 0, args)[1] is None
    shutil.rmtree(demos)
    record_scripted(demos, 2, seed=0, progress=False, **task)  # the same episodes, written again
    assert bench.reusable(saved, "gail", 0, args)[1] is None
    shutil.rmtree(demos)
    record_scripted(demos, 2, seed=5, progress=False, **task)  # other episodes, the same path
    run, problem = bench.reusable(saved, "gail", 0, args)
    assert run is None and problem == "used other settings (demonstrations)"
    shutil.rmtree(demos)
    run, problem = bench.reusable(saved, "gail", 0, args)
    assert run is None and f"demonstrations (none at {demos} now)" in problem

    tree = tmp_path / "tree"
    for part in ("peg_torchrl", "conf", "benchmarks"):
        shutil.copytree(ROOT / part, tree / part, ignore=shutil.ignore_patterns("__pycache__"))
    script = tree / "benchmarks" / "sample_efficiency.py"
    before = provenance.environment(tree, entries=[script])
    assert before["code"] == bench.measured_in()["code"]  # the same contents: the same code
    text = script.read_text()
    line = "    seed_everything(cfg.seed)\n"
    assert line in text
    script.write_text(text.replace(line, line.rstrip() + "  # changed\n"))
    provenance._source.cache_clear()
    after = provenance.environment(tree, entries=[script])
    record_scripted(demos, 2, seed=0, progress=False, **task)
    assert bench.reusable({**saved, "environment": before}, "gail", 0, args)[1] is None
    run, problem = bench.reusable({**saved, "environment": after}, "gail", 0, args)
    assert run is None and f"code {after['code']} -> {before['code']}" in problem
