"""Scaling of the batched held-out evaluation with the number of worker threads: the
20-start evaluation ``peg-train`` and ``peg-eval`` run (one env stepping 20 simulations),
timed at 1, 2, ... workers, round robin, with the results checked identical.

    python benchmarks/eval_scaling.py                       # scripted expert, 1 and 2 workers
    python benchmarks/eval_scaling.py --workers 1 2 4 8 --repeats 3
    python benchmarks/eval_scaling.py --checkpoint outputs/train/<run>   # a trained policy
    python benchmarks/eval_scaling.py --alternatives   # MuJoCo's batch vs TorchRL's ParallelEnv
    python benchmarks/eval_scaling.py --repeats 3 --checkpoint outputs/train/latest --with-expert \
        --figure eval_scaling   # both policies, written to docs/figures/eval_scaling.json

The policy is the scripted expert by default (its episodes take ~10 s of simulated time,
like a trained GAIL policy's) or a trained policy (``--checkpoint``: a ``policy.pt`` or a
``peg-train`` run dir). Prints, per worker count, the median wall time (min–max), the
simulated control steps per second and the speed-up over one worker measured in the same
run, the same for the time inside MuJoCo's batch steps alone (the parallel part), then the
machine and commit it was measured on. ``--with-expert`` times the scripted expert first and
then ``--checkpoint``'s policy; ``--figure NAME`` also writes what it printed to
``docs/figures/NAME.json`` (``benchmarks/speed_figures.py``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from peg_torchrl.envs import ScriptedExpert, make_env  # noqa: E402
from peg_torchrl.envs.simulations import available_cores  # noqa: E402
from peg_torchrl.evaluation.metrics import evaluate_policy  # noqa: E402
from peg_torchrl.provenance import describe, environment  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from figures import add_figure_argument, command_line, write  # noqa: E402


def policy_for(checkpoint):
    """The scripted expert's TensorDict module, or the trained actor at ``checkpoint``
    (sampling, as peg-train's evaluation does)."""
    if checkpoint is None:
        return ScriptedExpert().as_module()
    from peg_torchrl.evaluation.policies import load_eval_policy

    return load_eval_policy(checkpoint).actor


def run_once(workers: int, episodes: int, seed: int, checkpoint) -> tuple[float, float, int, dict]:
    """``(wall s, physics s, simulated control steps, summary)`` of one evaluation; physics
    is the time inside MuJoCo's batch steps."""
    env = make_env(seed, num_envs=episodes, workers=workers)
    policy = policy_for(checkpoint)
    sims = env.base_env.simulations
    count = {"steps": 0, "physics": 0.0}
    step, batch_step = sims.step, sims.batch.step

    def counted(actions, ids=None):
        count["steps"] += len(actions)
        return step(actions, ids)

    def timed(*args, **kwargs):
        t = time.perf_counter()
        try:
            return batch_step(*args, **kwargs)
        finally:
            count["physics"] += time.perf_counter() - t

    sims.step, sims.batch.step = counted, timed
    t0 = time.perf_counter()
    summary, _ = evaluate_policy(env, policy, episodes, seed=seed)
    wall = time.perf_counter() - t0
    env.close()
    return wall, count["physics"], count["steps"], summary.to_dict()


def machine_scaling(workers: list[int], n: int, steps: int = 300, repeats: int = 3) -> dict[int, float]:
    """Control steps/s of MuJoCo's batch alone (``n`` simulations of the task from their
    reset states, pushing down, all active, no task or TorchRL work; median of ``repeats``
    round-robin runs after a warm-up): how this machine's cores scale the physics."""
    from mujoco import batch as mj_batch

    from peg_torchrl.envs import SimTaskConfig
    from peg_torchrl.envs.simulations import PegInHoleSimulations

    sims = PegInHoleSimulations(SimTaskConfig(), n, 1)
    sims.reset()
    push = sims.model.actuator("wrench_slide_z").id
    batches = {}
    for w in workers:
        batches[w] = mj_batch.Batch(sims.model, n, w, persistent=True)
        batches[w].step(None, sims.n_substeps)  # warm-up: first-call allocations
    rates: dict[int, list[float]] = {w: [] for w in workers}
    for _ in range(repeats):
        for w, batch in batches.items():
            batch.state[:] = sims.batch.state  # the same reset states (and controls) every time
            batch.bind("ctrl")[:, push] = -sims.config.actions.push_force_n
            t0 = time.perf_counter()
            for _ in range(steps):
                batch.step(None, sims.n_substeps)
            rates[w].append(n * steps / (time.perf_counter() - t0))
    return {w: float(np.median(r)) for w, r in rates.items()}


class _EnvFactory:
    """A picklable ``make_env`` for ParallelEnv's worker processes."""

    def __init__(self, seed: int, num_envs: int):
        self.seed, self.num_envs = seed, num_envs

    def __call__(self):
        torch.set_num_threads(1)
        return make_env(self.seed, num_envs=self.num_envs, workers=1)


def alternatives(n: int, seed: int, steps: int = 300, repeats: int = 3) -> dict[str, float]:
    """Control steps/s of ``n`` simulations stepped together by the scripted expert, all
    active (no tail), through: one env on 1 worker, one env on 2 workers (MuJoCo's batch),
    and TorchRL's ``ParallelEnv`` of 2 processes of ``n // 2`` simulations each (the
    transforms then run in the processes too). Median of ``repeats`` round-robin runs."""
    from torchrl.envs import ParallelEnv
    from torchrl.envs.utils import step_mdp

    envs = {"one env, 1 worker": make_env(seed, num_envs=n, workers=1),
            "one env, 2 workers": make_env(seed, num_envs=n, workers=2),
            f"ParallelEnv, 2 processes x {n // 2}": ParallelEnv(2, _EnvFactory(seed, n // 2),
                                                                 mp_start_method="spawn")}
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for _ in range(repeats):
        for name, env in envs.items():
            policy = ScriptedExpert().as_module()
            td = env.reset()
            t0 = time.perf_counter()
            with torch.no_grad():
                for _ in range(steps):
                    td = step_mdp(env.step(policy(td)), keep_other=True)
            rates[name].append(n * steps / (time.perf_counter() - t0))
    for env in envs.values():
        env.close()
    return {name: float(np.median(r)) for name, r in rates.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--episodes", type=int, default=20, help="starts, all in one batch")
    parser.add_argument("--seed", type=int, default=1_000_000, help="peg-train's eval.seed")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--with-expert", action="store_true",
                        help="with --checkpoint: time the scripted expert too, first, in the same run")
    add_figure_argument(parser)
    parser.add_argument("--alternatives", action="store_true",
                        help="only compare MuJoCo's batch with TorchRL's ParallelEnv, all simulations active")
    args = parser.parse_args(argv)
    if args.figure and args.alternatives:
        parser.error("--figure records the evaluation's scaling: not with --alternatives")
    if args.alternatives:
        rates = alternatives(args.episodes, args.seed, repeats=args.repeats)
        one = next(iter(rates.values()))
        print(f"{args.episodes} simulations, scripted expert, all active (300 steps), "
              f"median of {args.repeats}:")
        for name, rate in rates.items():
            print(f"  {name:32s} {rate:7.0f} steps/s  {rate / one:5.2f}x")
        return 0
    if args.with_expert and args.checkpoint is None:
        parser.error("--with-expert goes with --checkpoint (the scripted expert is the default)")
    torch.set_num_threads(1)
    load_average = os.getloadavg()
    policies = [None, args.checkpoint] if args.with_expert else [args.checkpoint]
    measured = [scaling(args, checkpoint) for checkpoint in policies]
    import subprocess

    import mujoco

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip()
    rates = machine_scaling(args.workers, args.episodes)
    one = rates[args.workers[0]]
    print(f"this machine, MuJoCo's batch alone ({args.episodes} simulations, all active): "
          + ", ".join(f"{w} workers {r:.0f} steps/s ({r / one:.2f}x)" for w, r in rates.items()))
    load_after = os.getloadavg()[0]
    print(f"measured {time.strftime('%Y-%m-%d %H:%M', time.gmtime())} UTC, {available_cores()} cores, "
          f"load {load_after:.2f}, commit {commit}, mujoco {mujoco.__version__}")
    print(f"load average before the runs: {' / '.join(f'{x:.2f}' for x in load_average)} (1 / 5 / 15 min)")
    measured_in = environment(entries=[__file__])
    print(f"measured in: {describe(measured_in)}")
    if args.figure:
        values = {"episodes": args.episodes, "seed": args.seed, "repeats": args.repeats,
                  "workers": args.workers, "cores": available_cores(), "load_average": list(load_average),
                  "load_avg_1min_after": load_after, "policies": measured,
                  "batch_alone": [{"workers": w, "steps_per_s": r, "speed_up": r / one}
                                  for w, r in rates.items()]}
        path = write(args.figure, values, command_line("eval_scaling.py", argv), [measured_in])
        print(f"wrote {path}", file=sys.stderr)
    return 0


def scaling(args, checkpoint) -> dict:
    """Time the evaluation of one policy at each worker count, round robin; print its table
    and return the figures printed."""
    walls: dict[int, list[float]] = {w: [] for w in args.workers}
    physics: dict[int, list[float]] = {w: [] for w in args.workers}
    steps, summaries = {}, {}
    for _ in range(args.repeats):
        for w in args.workers:
            wall, phys, n, summary = run_once(w, args.episodes, args.seed, checkpoint)
            walls[w].append(wall)
            physics[w].append(phys)
            steps[w] = n
            summaries.setdefault(w, summary)
            if summary != summaries[w]:
                raise SystemExit(f"workers={w}: the results differ between repeats")
    reference = summaries[args.workers[0]]
    for w, summary in summaries.items():
        if summary != reference:
            raise SystemExit(f"workers={w}: the results differ from workers={args.workers[0]}")
    what = "scripted expert" if checkpoint is None else f"policy {checkpoint}"
    print(f"{args.episodes}-start batched evaluation ({what}), seed {args.seed}, median of {args.repeats} "
          f"round-robin repeats; success {reference['success_rate']:.0%}, insertion time mean "
          f"{reference['insertion_time_mean_s']:.2f} s (identical at every worker count)")
    base = float(np.median(walls[args.workers[0]]))
    base_physics = float(np.median(physics[args.workers[0]]))
    print(f"{'workers':>7s} {'wall s':>8s} {'[min-max]':>13s} {'steps/s':>9s} {'speed-up':>9s} "
          f"{'physics s':>10s} {'physics speed-up':>17s}")
    rows = []
    for w in args.workers:
        med, phys = float(np.median(walls[w])), float(np.median(physics[w]))
        print(f"{w:7d} {med:8.2f} {f'[{min(walls[w]):.2f}-{max(walls[w]):.2f}]':>13s} "
              f"{steps[w] / med:9.0f} {base / med:9.2f} {phys:10.2f} {base_physics / phys:17.2f}")
        rows.append({"workers": w, "wall_s": med, "wall_s_min": min(walls[w]), "wall_s_max": max(walls[w]),
                     "steps_per_s": steps[w] / med, "speed_up": base / med, "physics_s": phys,
                     "physics_speed_up": base_physics / phys, "control_steps": steps[w]})
    lengths = np.array([e["steps"] for e in reference["episodes"]])
    active = np.array([(lengths > t).sum() for t in range(int(lengths.max()))])
    bound = {w: float(active.sum() / np.ceil(active / w).sum()) for w in args.workers}
    print(f"bound from the episodes' lengths ({lengths.min()}-{lengths.max()} steps; the last ones run "
          "alone), simulations of equal cost: "
          + ", ".join(f"{w} workers {b:.2f}x" for w, b in bound.items()))
    return {"policy": what, "success_rate": reference["success_rate"],
            "insertion_time_mean_s": reference["insertion_time_mean_s"], "by_workers": rows,
            "episode_steps_min": int(lengths.min()), "episode_steps_max": int(lengths.max()),
            "bound_equal_cost": [{"workers": w, "speed_up": b} for w, b in bound.items()]}

if __name__ == "__main__":
    sys.exit(main())
