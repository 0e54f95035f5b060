"""Forward latency of the paper's policy for one observation on the CPU.

The control period is 10 ms and the paper's link round trip < 1 ms, so the policy's
p99 should stay under 1 ms. Three paths are timed under ``torch.inference_mode``:

- ``network``: the bare :class:`~peg_torchrl.modules.ConvWindowPolicy` forward (logits);
- ``actor``: the ``ProbabilisticActor`` from :func:`~peg_torchrl.modules.make_conv_actor`
  on a ``[1]`` TensorDict, sampling the action (what a collector calls);
- ``actor_mode``: the same actor taking the most likely action (evaluation).

Wall-clock time is what the control loop sees; the thread's CPU time leaves out the time
the process waited for a core, which is what a loaded machine adds to the tail.

Usage: ``python benchmarks/policy_latency.py [--threads 1] [--iters 5000]``;
``python benchmarks/policy_latency.py --figure policy_latency`` also writes the table to
``docs/figures/policy_latency.json`` (``benchmarks/speed_figures.py``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np
import torch
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.data import Composite, OneHot, Unbounded

from peg_torchrl.modules import make_conv_actor
from peg_torchrl.provenance import describe, environment

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from figures import add_figure_argument, command_line, write  # noqa: E402


def _time(fn, iters: int, warmup: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall-clock and thread CPU time of each call (µs)."""
    for _ in range(warmup):
        fn()
    wall, cpu = np.empty(iters), np.empty(iters)
    for i in range(iters):
        start, start_cpu = time.perf_counter_ns(), time.thread_time_ns()
        fn()
        cpu[i] = time.thread_time_ns() - start_cpu
        wall[i] = time.perf_counter_ns() - start
    return wall / 1e3, cpu / 1e3


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--iters", type=int, default=5000)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--window", type=int, default=16)
    parser.add_argument("--features", type=int, default=12)
    parser.add_argument("--history", type=int, default=4)
    add_figure_argument(parser)
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    spec = Composite(observation=Unbounded((args.window, args.features)),
                     action_history=Unbounded((args.history, 4)))
    actor = make_conv_actor(spec, OneHot(4)).eval()
    net = actor.module[0].module
    td = spec.rand((1,))
    obs, hist = td["observation"], td["action_history"]

    def actor_random():
        with set_interaction_type(InteractionType.RANDOM):
            actor(td)

    def actor_mode():
        with set_interaction_type(InteractionType.DETERMINISTIC):
            actor(td)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"torch {torch.__version__}, {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"threads {args.threads}, load average {load:.2f}, {args.iters} iterations, batch 1")
    parameters = sum(p.numel() for p in net.parameters())
    print(f"policy: ConvWindowPolicy window {args.window} x {args.features}, history {args.history}, "
          f"{parameters} parameters")
    print(f"{'path':<12} {'wall p50':>9} {'wall p99':>9} {'wall max':>9} {'cpu p50':>9} {'cpu p99':>9}  (µs)")
    worst_p99 = 0.0
    measured = {}
    with torch.inference_mode():
        paths = (("network", lambda: net(obs, hist)), ("actor", actor_random), ("actor_mode", actor_mode))
        for name, fn in paths:
            wall, cpu = _time(fn, args.iters, args.warmup)
            p50, p99 = np.percentile(wall, [50, 99])
            cpu50, cpu99 = np.percentile(cpu, [50, 99])
            worst_p99 = max(worst_p99, p99)
            print(f"{name:<12} {p50:9.1f} {p99:9.1f} {wall.max():9.1f} {cpu50:9.1f} {cpu99:9.1f}")
            measured[name] = {"wall_p50_us": float(p50), "wall_p99_us": float(p99),
                              "wall_max_us": float(wall.max()), "cpu_p50_us": float(cpu50),
                              "cpu_p99_us": float(cpu99)}
    verdict = "met" if worst_p99 <= 1000 else "NOT met"
    print(f"target wall-clock p99 <= 1000 µs: {verdict} (worst p99 {worst_p99:.1f} µs)")
    measured_in = environment(entries=[__file__])
    print(f"measured in: {describe(measured_in)}")
    if args.figure:
        values = {"threads": args.threads, "iters": args.iters, "warmup": args.warmup, "batch": 1,
                  "window": args.window, "features": args.features, "history": args.history,
                  "parameters": parameters, "cpus": os.cpu_count(), "load_avg_1min": load, "paths": measured,
                  "worst_wall_p99_us": float(worst_p99), "target_wall_p99_us": 1000,
                  "target_met": bool(worst_p99 <= 1000)}
        path = write(args.figure, values, command_line("policy_latency.py", argv), [measured_in])
        print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
