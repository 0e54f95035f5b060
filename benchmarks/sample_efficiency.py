"""The paper's experiment in simulation: GAIL, BC and PPO at 6 µm from 8 scripted demos,
several seeds, success rate and mean insertion time on fixed held-out starts vs training
episode; writes its report (``results.md``, ``results.png``) into ``--docs`` (default
``outputs/benchmarks/sample_efficiency/docs``) and, with ``--figure NAME``, the figure file
``docs/figures/NAME.json`` that docs/results.md and the README render (benchmarks/figures.py).

    python benchmarks/sample_efficiency.py --algos gail bc ppo --seeds 0 1 2 3 4 5 6 7 8 9 \
        --episodes 20 --ppo-episodes 100 --eval-every 5 --ppo-eval-every 20 --eval-episodes 20 \
        --figure headline                                     # the headline of docs/results.md

    python benchmarks/sample_efficiency.py                    # the full experiment (long)
    python benchmarks/sample_efficiency.py --seeds 0 1 --episodes 10 --ppo-episodes 10 \
        --eval-every 5 --eval-episodes 5                      # a reduced run

Each (algo, seed) is one ``peg-train`` run (``train()`` through Hydra's compose API) in
``outputs/benchmarks/sample_efficiency/<algo>_seed<k>``; the untrained policy of each seed
is evaluated on the same starts as episode 0. BC needs no env episode: its point is at 0.

A saved run (its ``bench.json``) is reused only when its settings (the env and algorithm
configs, the overrides, the simulator's releases and the demonstrations' content) and the
environment it was measured in (:data:`peg_torchrl.provenance.FIGURE_KEYS`: Python, torch,
numpy, torchrl, tensordict, MuJoCo and dm_control versions, the digest of the code this
script runs, itself included, what decides the floats and torch's threads) are this one's;
otherwise it says which differs and runs again. ``--allow-stale`` reuses a run of another
environment instead and marks each figure it enters as stale, naming what changed;
``--from-runs`` renders saved runs only, under the same check (a stale run is left out
unless ``--allow-stale``).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import math
import sys
import time
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from peg_torchrl import simulator_versions
from peg_torchrl.provenance import describe, differences, environment

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "outputs" / "benchmarks" / "sample_efficiency"
T95 = {1: 12.71, 2: 4.30, 3: 3.18, 4: 2.78, 5: 2.57, 6: 2.45, 7: 2.36, 8: 2.31, 9: 2.26}


def compose(overrides):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module

    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        return hydra_compose(config_name="config", overrides=overrides)


#: The compared methods: ``gail`` as the paper runs it (from a random policy), ``gail_bc``
#: the same after ``--bc-warm-epochs`` BC epochs on the demos (an option beyond the paper).
VARIANTS = ("gail", "gail_bc", "bc", "ppo")


def overrides(algo: str, seed: int, args) -> list[str]:
    if algo not in VARIANTS:
        raise SystemExit(f"--algos entry {algo!r} is invalid: expected some of {VARIANTS}")
    over = [f"algo={algo.split('_')[0]}", f"seed={seed}", "progress=false",
            f"eval.episodes={args.eval_episodes}", f"demos.path={args.demos}", "n_demos=8",
            "env.clearance_um=6.0", "checkpoint.keep=1"]
    if algo != "bc":
        episodes = args.ppo_episodes if algo == "ppo" else args.episodes
        every = args.ppo_eval_every if algo == "ppo" and args.ppo_eval_every else args.eval_every
        over += [f"algo.episodes={episodes}", f"eval.every={every}"]
    if algo == "gail_bc":
        over.append(f"algo.bc_warm_start_epochs={args.bc_warm_epochs}")
    if algo.startswith("gail"):
        over += args.gail_set
    return over


def untrained(cfg) -> dict:
    """The policy before its first training episode (after the BC warm start, if any) on
    the evaluation starts."""
    from peg_torchrl.trainers import build_env, evaluate
    from peg_torchrl.trainers.common import build_networks, seed_everything
    from peg_torchrl.trainers.run import _evaluation_env

    seed_everything(cfg.seed)
    env = build_env(cfg, seed=cfg.eval.seed)
    nets = build_networks(cfg, env)
    if cfg.algo.name == "gail" and cfg.algo.bc_warm_start_epochs > 0:
        from peg_torchrl.trainers.gail import GAILTrainer
        from peg_torchrl.trainers.run import prepare_demos

        demos, _ = prepare_demos(cfg, env)
        GAILTrainer(cfg.algo, env, nets, 0.01, cfg.seed, demos).warm_start()
    eval_env = _evaluation_env(cfg, env)  # the batched env peg-train evaluates on
    summary = evaluate(eval_env, nets["actor"], cfg.eval.episodes, cfg.eval.seed)
    for e in {id(env): env, id(eval_env): eval_env}.values():
        e.close()
    return {"step": 0, "success": summary.success_rate, "time": summary.insertion_time_mean_s}


def run(algo: str, seed: int, args) -> dict:
    """One (method, seed) run, or its saved result when ``bench.json`` exists in its run
    dir (so an interrupted benchmark resumes, and disjoint ``--seeds`` can run in parallel
    processes)."""
    from peg_torchrl.trainers import train

    run_dir = args.out / f"{algo}_seed{seed}"
    saved = run_dir / "bench.json"
    cfg = compose(overrides(algo, seed, args))
    env_cfg, algo_cfg, _, simulator, _ = settings = run_settings(cfg, algo, seed, args)
    if saved.exists() and not args.rerun:
        out, problem = reusable(json.loads(saved.read_text()), algo, seed, args, settings)
        if out is not None:
            return out
        print(f"{algo} seed {seed}: the saved run in {run_dir} {problem}: running it again", file=sys.stderr)
    curve = [untrained(cfg)] if algo != "bc" else []
    t0 = time.time()
    result = train(cfg, run_dir)
    wall = time.time() - t0
    for row in json.loads((run_dir / "metrics.json").read_text())["history"]:
        if "eval_success_rate" in row:
            curve.append({"step": row["step"], "success": row["eval_success_rate"],
                          "time": row["eval_insertion_time_mean_s"]})
    final = {"step": 0 if algo == "bc" else curve[-1]["step"], "success": result["eval"]["success_rate"],
             "time": result["eval"]["insertion_time_mean_s"]}
    if algo == "bc" or curve[-1]["step"] != final["step"]:
        curve.append(final)
    history = json.loads((run_dir / "metrics.json").read_text())["history"]
    loop_wall = result["train_wall_s"] + sum(row.get("eval_wall_s", 0.0) for row in history)
    out = {"algo": algo, "seed": seed, "curve": curve, "train_wall_s": loop_wall, "run_wall_s": wall,
           "overrides": overrides(algo, seed, args), "env": env_cfg, "algo_config": algo_cfg,
           "simulator_versions": simulator, "demos": demos_digest(cfg.demos.path),  # recorded by now
           "environment": measured_in()}
    tmp = saved.with_suffix(".tmp")
    tmp.write_text(json.dumps(out, indent=1))
    tmp.replace(saved)
    return out


@functools.cache
def measured_in() -> dict:
    """The environment this process measures in, read once (the code imported at the start),
    after :func:`main` sets torch's threads: the code of this script and what it imports."""
    return environment(entries=[__file__])


def demos_digest(path) -> Optional[str]:
    """SHA-256 (16 hex digits) of a demonstration dataset's content: the checksums of its step
    fields that each append writes into ``meta.json`` (``steps_sha256``, computed again for a
    dataset written before them), not its path; ``None`` when ``path`` holds none yet (the
    run records it)."""
    from peg_torchrl.data.store import field_checksums

    meta_file = Path(path) / "meta.json"
    if not meta_file.exists():
        return None
    meta = json.loads(meta_file.read_text())
    checksums = meta.get("steps_sha256") or field_checksums(Path(path) / meta["steps_dir"])
    return hashlib.sha256(json.dumps(checksums, sort_keys=True).encode()).hexdigest()[:16]


def run_settings(cfg, algo: str, seed: int, args) -> tuple:
    """What a saved run must share with this command: the env and algorithm configs, the
    overrides, the simulator's versions and the demonstrations' content."""
    from omegaconf import OmegaConf

    return (OmegaConf.to_container(cfg.env, resolve=True), OmegaConf.to_container(cfg.algo, resolve=True),
            overrides(algo, seed, args), simulator_versions(), demos_digest(cfg.demos.path))


SETTINGS = ("env config", "algorithm config", "overrides", "simulator releases", "demonstrations")


def reusable(out: dict, algo: str, seed: int, args, settings: Optional[tuple] = None) -> tuple:
    """``(run, None)`` when the saved ``out`` may stand for (``algo``, ``seed``) here, else
    ``(None, why)``: its settings must be this command's and its environment this one
    (:func:`~peg_torchrl.provenance.differences`); with ``--allow-stale`` a run of another
    environment is reused with ``stale`` naming what changed."""
    if settings is None:
        settings = run_settings(compose(overrides(algo, seed, args)), algo, seed, args)
    recorded = (out.get("env"), out.get("algo_config"), out.get("overrides"), out.get("simulator_versions"),
                out.get("demos", "not recorded"))
    if recorded != settings:
        differ = [name for name, a, b in zip(SETTINGS, recorded, settings) if a != b]
        if settings[-1] is None and "demonstrations" in differ:
            differ[differ.index("demonstrations")] = f"demonstrations (none at {args.demos} now)"
        return None, f"used other settings ({', '.join(differ)})"
    changed = differences(out.get("environment"), measured_in())
    if not changed:
        return {**out, "stale": []}, None
    if args.allow_stale:
        print(f"{algo} seed {seed}: reusing a run measured in another environment ({'; '.join(changed)}): "
              "its figures are marked stale", file=sys.stderr)
        return {**out, "stale": changed}, None
    return None, f"was measured in another environment ({'; '.join(changed)})"


def mean_ci(values) -> tuple[float, float]:
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        return float(values.mean()), float("nan")
    half = T95.get(len(values) - 1, 1.96) * float(values.std(ddof=1)) / math.sqrt(len(values))
    return float(values.mean()), half


def aggregate(runs: list[dict]) -> dict:
    table = {}
    for algo in sorted({r["algo"] for r in runs}):
        mine = [r for r in runs if r["algo"] == algo]
        steps = sorted({p["step"] for r in mine for p in r["curve"]})
        rows = []
        for step in steps:
            pts = [p for r in mine for p in r["curve"] if p["step"] == step]
            rows.append({"step": step, "n": len(pts), "success": mean_ci([p["success"] for p in pts]),
                         "time": mean_ci([p["time"] for p in pts]),
                         "per_seed": [(p["success"], p["time"]) for p in pts],
                         "seeds": [r["seed"] for r in mine for p in r["curve"] if p["step"] == step]})
        stale = sorted({f"seed {r['seed']}: {'; '.join(r['stale'])}" for r in mine if r.get("stale")})
        table[algo] = {"rows": rows, "train_wall_s": mean_ci([r["train_wall_s"] for r in mine]),
                       "stale": stale}
    return table


def plot(table: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for algo, data in table.items():
        rows = data["rows"]
        x = [r["step"] for r in rows]
        # bands: the 95 % t-interval, clipped to what the quantity can be (0-100 %, 0-30 s)
        for ax, key, scale, top in ((axes[0], "success", 100, 100.0), (axes[1], "time", 1, 30.0)):
            m = np.array([r[key][0] for r in rows]) * scale
            h = np.nan_to_num(np.array([r[key][1] for r in rows])) * scale
            style = "s" if algo == "bc" else "-o"
            ax.plot(x, m, style, label=algo, ms=4)
            ax.fill_between(x, np.clip(m - h, 0.0, top), np.clip(m + h, 0.0, top), alpha=0.2)
    axes[0].set_ylabel("success rate (%)")
    axes[1].set_ylabel("mean insertion time (s, failures at 30 s)")
    for ax in axes:
        ax.set_xlabel("training episode")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _shown(path) -> str:
    """``path`` relative to the repository when it lies inside it."""
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)


def _simulators(runs: list[dict]) -> str:
    """The runs' MuJoCo / dm_control releases, e.g. ``"mujoco 4.0.1, dm-control 1.0.52"``
    (several when the runs mix releases: their figures are then not comparable)."""
    seen = sorted({", ".join(f"{k} {v}" for k, v in sorted(r["simulator_versions"].items()))
                   if r.get("simulator_versions") else "not recorded" for r in runs})
    return " / ".join(seen) + (" (**runs of different releases**)" if len(seen) > 1 else "")


def write_markdown(table: dict, runs: list[dict], args, expert: dict, out: Path) -> None:
    def fmt(pair, scale=1.0, unit=""):
        m, h = pair
        return f"{m * scale:.1f}{unit}" + ("" if math.isnan(h) else f" ± {h * scale:.1f}")

    cmd = " ".join(["python", "benchmarks/sample_efficiency.py", *sys.argv[1:]])
    demo_set = [o for o in args.gail_set if o.startswith(("demos.", "n_demos"))]
    lines = ["# Results: sample efficiency at 6 µm (simulation)", "",
             f"Measured with `{cmd}`, CPU only (torch 1 thread), on a shared 2-core machine.",
             "", f"Setup: 6 µm clearance, 8 scripted demos (`{_shown(args.demos)}`"
             + "".join(f"; GAIL runs: {', '.join(f'`{o}`' for o in demo_set)}" if demo_set else "")
             + f"), seeds {args.seeds}, "
             f"GAIL {args.episodes} and PPO {args.ppo_episodes} training episodes (gail_bc: GAIL after "
             f"{args.bc_warm_epochs} BC epochs on the demos), evaluation every "
             f"{args.eval_every} episodes"
             + (f" (PPO every {args.ppo_eval_every})" if args.ppo_eval_every else "")
             + f" on the same {args.eval_episodes} held-out starts (sampled "
             "actions; a failure counts its full 30 s). Mean ± 95 % t-interval over seeds "
             "(no interval with one seed). Simulator: " + _simulators(runs) + ".", ""]
    full = len(args.seeds) >= 5 and args.episodes >= 20 and args.eval_every == 1 and args.eval_episodes >= 20
    if not full:
        lines += ["**This is a reduced run** (fewer seeds, episodes or evaluation starts than the issue's "
                  "5 seeds × 20 episodes × 20 starts every episode), sized to the machine's time; the full "
                  "experiment is `python benchmarks/sample_efficiency.py --seeds 0 1 2 3 4 --episodes 20 "
                  "--ppo-episodes 100 --eval-every 1 --eval-episodes 20`.", ""]
    lines += [f"Scripted expert on the same starts: success {expert['success'] * 100:.0f} %, mean insertion "
              f"time {expert['time']:.2f} s (median {expert['median']:.2f} s).", "",
              "| algo | training episode | seeds | success (%) | mean insertion time (s) | per seed (%, s) |",
              "| --- | --- | --- | --- | --- | --- |"]
    for algo, data in table.items():
        mark = " (stale†)" if data["stale"] else ""
        for r in data["rows"]:
            seeds = ", ".join(f"{100 * a:.0f} / {t:.1f}" for a, t in r["per_seed"])
            lines.append(f"| {algo}{mark} | {r['step']} | {r['n']} | {fmt(r['success'], 100)} | "
                         f"{fmt(r['time'])} | {seeds} |")
    stale = [f"{algo} {why}" for algo, data in table.items() for why in data["stale"]]
    if stale:
        lines += ["", "† **Stale** (reused with `--allow-stale`: measured in another environment than this "
                  "command's, so not a figure of this one): " + "; ".join(stale) + "."]
    lines += ["", "Measured in: " + " / ".join(sorted({describe(r["environment"]) if r.get("environment")
                                                        else "not recorded" for r in runs})) + "."]
    lines += ["", "Training episodes themselves (the paper's measure: each robot episode's insertion time "
              "and its 5-episode moving average), mean over seeds:", "",
              "| algo | training episode | success of that episode (share of seeds) | insertion time (s) | "
              "5-episode moving average (s) |", "| --- | --- | --- | --- | --- |"]
    for algo in table:
        curves = [training_curve(r["algo"], r["seed"], args.out) for r in runs if r["algo"] == algo]
        if not curves or not curves[0]:
            continue
        for i in range(min(len(c) for c in curves)):
            rows = [c[i] for c in curves]
            lines.append(f"| {algo} | {rows[0]['step']} | {np.mean([r['success'] for r in rows]):.2f} | "
                         f"{np.mean([r['insertion_time_s'] for r in rows]):.1f} | "
                         f"{np.mean([r['insertion_time_ma5_s'] for r in rows]):.1f} |")
    lines += ["", "| algo | wall time of the training loop per run, in-loop evaluations included (s) |",
              "| --- | --- |"]
    for algo, data in table.items():
        lines.append(f"| {algo} | {fmt(data['train_wall_s'])} |")
    disc = {algo: [r for run in runs if run["algo"] == algo
                   for r in training_curve(run["algo"], run["seed"], args.out) if "expert_accuracy" in r]
            for algo in table}
    disc = {algo: rows for algo, rows in disc.items() if rows}
    if disc:
        keys = ("expert_accuracy", "policy_accuracy", "d_expert", "d_policy")
        lines += ["", "Discriminator, mean over its iterations, the training episodes and the seeds:", "",
                  "| algo | " + " | ".join(keys) + " |", "| --- |" + " --- |" * len(keys)]
        for algo, rows in disc.items():
            means = [f"{np.mean([r[k] for r in rows]):.2f}" for k in keys]
            lines.append(f"| {algo} | " + " | ".join(means) + " |")
    lines += ["", "![success and insertion time vs training episode](results.png)", "",
              "Paper (robot, 6 µm): about 20 episodes; mean insertion time (5-episode moving average) "
              "from > 20 s to < 15 s. Inoue et al. (Q-learning, 10 µm): at least 100 episodes.", ""]
    out.write_text("\n".join(lines) + "\n")


def training_curve(algo: str, seed: int, out_dir: Path) -> list[dict]:
    """Per training episode: success, insertion time and its 5-episode moving average."""
    path = out_dir / f"{algo}_seed{seed}" / "metrics.jsonl"
    rows = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
    return [r for r in rows if "insertion_time_ma5_s" in r]


def expert_on_starts(args) -> dict:
    from per_start import expert_on_starts as run_expert

    cfg = compose(["env.clearance_um=6.0", f"eval.episodes={args.eval_episodes}"])
    summary, _ = run_expert(cfg, cfg.eval.episodes)
    return {"success": summary.success_rate, "time": summary.insertion_time_mean_s,
            "median": summary.insertion_time_median_s}


def demonstrator_on_starts(args) -> dict:
    """The demonstrator (the scripted expert with the demos' action noise, ``demos.expert.epsilon``)
    on the same starts, its noise drawn from each of ``args.seeds``: mean, interval and range
    over those seeds."""
    from per_start import expert_on_starts as run_expert

    cfg = compose(["env.clearance_um=6.0", f"eval.episodes={args.eval_episodes}"])
    epsilon = float(cfg.demos.expert.epsilon)
    runs = [run_expert(cfg, cfg.eval.episodes, epsilon=epsilon, seed=seed)[0] for seed in args.seeds]
    success = [s.success_rate for s in runs]
    times = [s.insertion_time_mean_s for s in runs]
    return {"epsilon": epsilon, "n": len(runs), "success": list(mean_ci(success)),
            "success_range": [min(success), max(success)], "time": list(mean_ci(times)),
            "time_range": [min(times), max(times)]}


def figure_values(table: dict, expert: dict, demonstrator: Optional[dict]) -> dict:
    """The values of ``docs/figures/<name>.json``: per method and training episode the mean,
    95 % half-width and range over seeds of success and insertion time."""
    algos = {}
    for algo, data in table.items():
        algos[algo] = [{"step": r["step"], "n": r["n"], "success": list(r["success"]),
                        "success_range": [min(a for a, _ in r["per_seed"]), max(a for a, _ in r["per_seed"])],
                        "time": list(r["time"]),
                        "time_range": [min(t for _, t in r["per_seed"]), max(t for _, t in r["per_seed"])],
                        "per_seed": [list(p) for p in r["per_seed"]], "seeds": r["seeds"]}
                       for r in data["rows"]]
    out = {"algos": algos, "expert": {"success": [expert["success"], None], "time": [expert["time"], None],
                                      "median_s": expert["median"], "n": 1},
           "stale": {algo: data["stale"] for algo, data in table.items() if data["stale"]}}
    if demonstrator is not None:
        out["demonstrator"] = demonstrator
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--episodes", type=int, default=20, help="GAIL training episodes")
    parser.add_argument("--ppo-episodes", type=int, default=100)
    parser.add_argument("--eval-every", type=int, default=1)
    parser.add_argument("--ppo-eval-every", type=int, default=None,
                        help="evaluation period of the longer PPO runs (default: --eval-every)")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--algos", nargs="+", default=["gail", "gail_bc", "bc", "ppo"],
                        help=f"some of {VARIANTS}")
    parser.add_argument("--bc-warm-epochs", type=int, default=50,
                        help="BC epochs before the first episode in gail_bc")
    parser.add_argument("--gail-set", nargs="+", default=[], metavar="KEY=VALUE",
                        help="peg-train overrides of the gail and gail_bc runs, e.g. algo.loss.lmbda=0.95")
    parser.add_argument("--rerun", action="store_true", help="ignore saved per-run results")
    parser.add_argument("--demos", default=str(ROOT / "data" / "demos" / "scripted"))
    parser.add_argument("--docs", default=str(OUT / "docs"),
                        help="where this run's report (results.md, results.png) is written")
    parser.add_argument("--out", default=str(OUT),
                        help="directory of the per-run results (<algo>_seed<k>/), reused when their "
                             "settings match")
    parser.add_argument("--from-runs", action="store_true",
                        help="only re-render docs/results.md from the saved per-run results (checked as a "
                             "reused run is)")
    parser.add_argument("--figure", default=None, metavar="NAME",
                        help="also write docs/figures/NAME.json (the README's and docs' figures are "
                             "rendered from it by benchmarks/figures.py), with the demonstrator's figures")
    parser.add_argument("--allow-stale", action="store_true",
                        help="reuse saved runs measured in another environment or with other code, each "
                             "figure they enter marked stale")
    return parser


def main() -> None:
    args = build_parser().parse_args()
    torch.set_num_threads(1)  # before the environment is read: it records the threads
    measured_in()
    from peg_torchrl.conf_schema import register

    register()
    args.out = Path(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    runs = []
    for seed in args.seeds:
        for algo in args.algos:
            if args.from_runs:
                saved = args.out / f"{algo}_seed{seed}" / "bench.json"
                if not saved.exists():
                    print(f"{algo} seed {seed}: no saved result ({saved}), left out", flush=True)
                    continue
                r, problem = reusable(json.loads(saved.read_text()), algo, seed, args)
                if r is None:
                    print(f"{algo} seed {seed}: the saved run {problem}, left out (--allow-stale reuses "
                          "a run of another environment, marked)", flush=True)
                    continue
            else:
                r = run(algo, seed, args)
            runs.append(r)
            print(json.dumps({k: r[k] for k in ("algo", "seed", "train_wall_s")}), flush=True)
    (args.out / "runs.json").write_text(json.dumps(runs, indent=1))
    args.seeds = sorted({r["seed"] for r in runs})
    expert = expert_on_starts(args)
    table = aggregate(runs)
    if args.figure:
        from figures import command_line
        from figures import write as write_figure

        demonstrator = demonstrator_on_starts(args)
        # the runs' environments, and this process's: it measured the expert and the demonstrator
        path = write_figure(args.figure, figure_values(table, expert, demonstrator),
                            command_line("sample_efficiency.py"),
                            [r["environment"] for r in runs if r.get("environment")] + [measured_in()])
        plot(table, path.with_suffix(".png"))
        print(f"wrote {path} and {path.with_suffix('.png')}", file=sys.stderr)
    docs = Path(args.docs)
    docs.mkdir(parents=True, exist_ok=True)
    plot(table, docs / "results.png")
    write_markdown(table, runs, args, expert, docs / "results.md")
    print((docs / "results.md").read_text())


if __name__ == "__main__":
    main()
