"""Where trained policies lose time against the scripted expert: insertion time per held-out
start.

Reads the final evaluation of each run directory (``metrics.json``, ``eval.episodes``: one
episode per held-out start, a failure counted at the time limit), runs ``ScriptedExpert``
on the same starts (the first run's env and ``eval`` settings), and prints per start each
run's time, the runs' mean, the expert's time and the difference, then how much of the gap
between the mean insertion times comes from the starts where the runs are slowest.

    python benchmarks/per_start.py outputs/benchmarks/sample_efficiency/gail_seed{0,1,2,3,4}
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf


def run_times(run_dir: Path) -> tuple[list[float], dict]:
    """Per-start durations (s) of a run's final evaluation, and the run's config."""
    path = run_dir / "metrics.json"
    if not path.exists():
        raise SystemExit(f"{run_dir}: no metrics.json (not a finished peg-train run directory)")
    metrics = json.loads(path.read_text())
    episodes = (metrics.get("eval") or {}).get("episodes")
    if not episodes:
        raise SystemExit(f"{run_dir}: its final evaluation has no episodes (eval.episodes=0?)")
    return [e["duration_s"] for e in episodes], metrics["config"]


def expert_on_starts(cfg, n: int, epsilon: float = 0.0, seed: int = 0):
    """``ScriptedExpert`` on the ``n`` held-out starts of a ``peg-train`` config ``cfg``
    (its env and ``eval.seed``, as its evaluations run them): the summary and the episodes.
    ``epsilon``: its action noise (the demonstrator: the demos' ``demos.expert.epsilon``),
    drawn from ``seed``."""
    from peg_torchrl.envs import ScriptedExpert
    from peg_torchrl.evaluation.metrics import evaluate_policy
    from peg_torchrl.trainers import build_env

    env = build_env(cfg, seed=cfg.eval.seed, num_envs=min(cfg.eval.batch, n) or None)
    expert = ScriptedExpert(epsilon=epsilon, seed=seed).as_module()
    summary, episodes = evaluate_policy(env, expert, n, cfg.eval.seed)[:2]
    env.close()
    return summary, episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="peg-train run directories")
    parser.add_argument("--worst", type=int, default=3,
                        help="how many of the slowest starts (against the expert) to total")
    args = parser.parse_args()
    torch.set_num_threads(1)
    loaded = [run_times(r) for r in args.runs]
    times = np.array([t for t, _ in loaded])
    n = times.shape[1]
    if any(len(t) != n for t, _ in loaded):
        raise SystemExit("the runs were evaluated on different numbers of starts")
    _, episodes = expert_on_starts(OmegaConf.create(loaded[0][1]), n)
    expert = np.array([e.duration_s for e in episodes])
    mean = times.mean(0)
    print("start | " + " | ".join(r.name for r in args.runs) + " | mean | expert | mean - expert (s)")
    for j in range(n):
        row = " | ".join(f"{t:5.1f}" for t in times[:, j])
        print(f"{j:5d} | {row} | {mean[j]:5.1f} | {expert[j]:5.1f} | {mean[j] - expert[j]:+5.1f}")
    gap = mean.mean() - expert.mean()
    worst = np.argsort(expert - mean)[:args.worst]
    from_worst = (mean[worst] - expert[worst]).sum() / n
    print(f"mean insertion time: runs {mean.mean():.2f} s, expert {expert.mean():.2f} s, gap {gap:+.2f} s")
    print(f"the {args.worst} slowest starts {sorted(worst.tolist())} account for {from_worst:+.2f} s of it; "
          f"the other {n - args.worst} for {gap - from_worst:+.2f} s")


if __name__ == "__main__":
    main()
