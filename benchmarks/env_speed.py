"""Speed of the simulated task on one core: raw ``mj_step``, the dm_control env, the TorchRL
env with its transforms (unbatched and batched), and torchrl's ``DMControlWrapper`` for
comparison. All loops replay the same recorded action sequence of the scripted expert on
the default 6 µm task, so every loop simulates the same contacts.

    python benchmarks/env_speed.py [--steps 3000] [--batch 1 8 32] [--repeats 3]
    python benchmarks/env_speed.py --mj-options     # raw mj_step under other MuJoCo options
    python benchmarks/env_speed.py --transforms --batch 1 20   # what each transform costs per call
    python benchmarks/env_speed.py --steps 1000 --batch 1 8 16 --repeats 3 --figure env_speed

``--figure NAME`` also writes the env loops' rates to ``docs/figures/NAME.json``
(``benchmarks/speed_figures.py`` renders the README's rows from it).

``--mj-options`` times only the physics, with one MuJoCo option changed per loop: what the
solver settings could buy towards a faster simulation. Every variant but the default
simulates different physics, and none of them has been through ``benchmarks/fidelity.py``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from torchrl.envs import DMControlWrapper  # noqa: E402

from peg_torchrl.envs import ScriptedExpert, SimTaskConfig, load, make_env  # noqa: E402
from peg_torchrl.provenance import describe, environment  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from figures import add_figure_argument, command_line, write  # noqa: E402


def record_actions(seed: int, steps: int) -> list[int]:
    """The expert's actions on one long episode (time limit lifted), repeated to ``steps``."""
    env = load(seed=seed, time_limit_s=1e6)
    expert = ScriptedExpert()
    ts = env.reset()
    actions = []
    while len(actions) < steps:
        a = expert.act(ts)
        actions.append(a)
        ts = env.step(a)
        if env.task.success:
            ts = env.reset()
            expert.reset()
    return actions


def time_loop(fn, steps: int) -> float:
    t0 = time.perf_counter()
    fn()
    return steps / (time.perf_counter() - t0)


def bench_mj_step(actions, seed, tweak=None, **overrides) -> float:
    """Raw ``mj_step`` rate; ``tweak(model.opt)`` changes solver options after compiling,
    ``overrides`` are task settings (e.g. ``timestep_s``)."""
    env = load(seed=seed, time_limit_s=1e6, **overrides)
    env.reset()
    physics, task = env.physics, env.task
    model, data = physics.model.ptr, physics.data.ptr
    if tweak is not None:
        tweak(model.opt)
    n_sub = int(round(0.01 / model.opt.timestep))
    # The wrench is mapped inside the loop, from the task's RNG as dm_control's step does:
    # precomputed wrenches would consume the RNG ahead of the resets, so the episodes after
    # the first success would start elsewhere and simulate other contacts than the other
    # loops. The mapping is a few microseconds of the 10 ms step.
    success_depth = task.config.geometry.hole_depth_mm - task.config.episode.success_tolerance_mm

    def run():
        for a in actions:
            physics.set_wrench_command(task.wrench_mapping(a, task.random))
            mujoco.mj_step(model, data, n_sub)
            if physics.insertion_depth_mm() >= success_depth:
                env.reset()
    return time_loop(run, len(actions))


def bench_dm_control(actions, seed) -> float:
    env = load(seed=seed, time_limit_s=1e6)
    env.reset()

    def run():
        for a in actions:
            env.step(a)
            if env.task.success:
                env.reset()
    return time_loop(run, len(actions))


def bench_torchrl(actions, seed, batch, transforms=True, wrapper=False, workers=1) -> float:
    if wrapper:
        env = DMControlWrapper(load(seed=seed, time_limit_s=1e6))
        from torchrl.envs import TransformedEnv

        from peg_torchrl.envs import make_transforms

        if transforms:
            env = TransformedEnv(env, make_transforms())
    else:
        env = make_env(seed=seed, num_envs=None if batch == 1 else batch, time_limit_s=1e6,
                       transforms=transforms, workers=workers)
        # Every simulation of the batch replays the same start and wiggle stream as the
        # dm_control loop, so all loops simulate the same contacts.
        base = env.base_env if transforms else env
        base.simulations.rngs = [np.random.RandomState(seed) for _ in range(batch)]
    td = env.reset()
    eye = torch.eye(4, dtype=torch.int64)
    shape = env.action_spec.shape
    one_hots = [eye[a].expand(shape).clone() for a in actions]  # every sim replays all steps

    def run():
        nonlocal td
        for a in one_hots:
            td["action"] = a
            td, td_next = env.step_and_maybe_reset(td)
            td = td_next
    return time_loop(run, len(one_hots)) * batch


def _set(**fields):
    def tweak(opt):
        for name, value in fields.items():
            if name == "disable":
                opt.disableflags |= value
            else:
                setattr(opt, name, value)
    return tweak


def mj_option_loops(actions, seed) -> list:
    """(name, loop) pairs of raw ``mj_step`` under MuJoCo option variants."""
    import mujoco

    variants = [
        ("default (Newton, elliptic, tolerance 1e-8)", None, {}),
        ("solver CG", _set(solver=mujoco.mjtSolver.mjSOL_CG), {}),
        ("solver PGS", _set(solver=mujoco.mjtSolver.mjSOL_PGS), {}),
        ("tolerance 1e-6", _set(tolerance=1e-6), {}),
        ("no warm start", _set(disable=mujoco.mjtDisableBit.mjDSBL_WARMSTART), {}),
        ("pyramidal cones", _set(cone=mujoco.mjtCone.mjCONE_PYRAMIDAL), {}),
        ("sensors off", _set(disable=mujoco.mjtDisableBit.mjDSBL_SENSOR), {}),
        ("timestep 0.25 ms (40 substeps)", None, {"timestep_s": 0.00025}),
    ]
    return [(name, lambda t=tweak, o=over: bench_mj_step(actions, seed, t, **o))
            for name, tweak, over in variants]


def env_loops(actions, seed, n_substeps: int, batches) -> list:
    """(name, loop) pairs: raw physics, the dm_control env, torchrl's wrapper, our env."""
    loops = [(f"raw mj_step x {n_substeps} substeps", lambda: bench_mj_step(actions, seed)),
             ("dm_control Environment.step", lambda: bench_dm_control(actions, seed)),
             ("torchrl DMControlWrapper, no transforms",
              lambda: bench_torchrl(actions, seed, 1, False, True)),
             ("torchrl DMControlWrapper + transforms", lambda: bench_torchrl(actions, seed, 1, True, True))]
    for b in batches:
        loops.append((f"PegInHoleEnv num_envs={b}, no transforms",
                      lambda b=b: bench_torchrl(actions, seed, b, False)))
        loops.append((f"PegInHoleEnv num_envs={b} + transforms",
                      lambda b=b: bench_torchrl(actions, seed, b, True)))
    return loops


def transform_costs(actions, seed, batch: int) -> tuple[list[tuple[str, float]], float, float]:
    """Per-call cost (µs) of each transform of ``make_env``'s chain, on ``batch``
    simulations (``None``-batched for 1) replaying ``actions``: the time inside each
    transform's ``_step`` and ``_reset``, the whole env step and the simulations' own
    Python (actions → wrenches, rules, observations), physics excluded from both."""
    env = make_env(seed=seed, num_envs=None if batch == 1 else batch, time_limit_s=1e6, workers=1)
    sims = env.base_env.simulations
    physics = {"s": 0.0}
    batch_step = sims.batch.step

    def timed_physics(*args, **kwargs):
        t = time.perf_counter()
        try:
            return batch_step(*args, **kwargs)
        finally:
            physics["s"] += time.perf_counter() - t

    sims.batch.step = timed_physics
    task = {"s": 0.0}
    sims_step = sims.step

    def timed_task(*args, **kwargs):
        t = time.perf_counter()
        try:
            return sims_step(*args, **kwargs)
        finally:
            task["s"] += time.perf_counter() - t

    sims.step = timed_task
    spent: dict[int, float] = {}
    for k, transform in enumerate(env.transform):
        for name in ("_step", "_reset"):
            fn = getattr(transform, name)

            def timed(*args, _fn=fn, _k=k, **kwargs):
                t = time.perf_counter()
                try:
                    return _fn(*args, **kwargs)
                finally:
                    spent[_k] = spent.get(_k, 0.0) + time.perf_counter() - t

            setattr(transform, name, timed)
    td = env.reset()
    eye = torch.eye(4, dtype=torch.int64)
    one_hots = [eye[a].expand(env.action_spec.shape).clone() for a in actions]
    t0 = time.perf_counter()
    for a in one_hots:
        td["action"] = a
        td, td_next = env.step_and_maybe_reset(td)
        td = td_next
    wall = time.perf_counter() - t0 - physics["s"]
    n = len(one_hots)
    rows = [(repr(t).split("(")[0] + f" {list(getattr(t, 'in_keys', []))[:2]}", 1e6 * spent.get(k, 0.0) / n)
            for k, t in enumerate(env.transform)]
    return rows, 1e6 * wall / n, 1e6 * (task["s"] - physics["s"]) / n


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 8, 32])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="round-robin repeats of every loop")
    parser.add_argument("--transforms", action="store_true",
                        help="only the per-call cost of each transform (and of the env step without physics)")
    parser.add_argument("--mj-options", action="store_true",
                        help="only raw mj_step, under MuJoCo option variants (ratios to the default)")
    add_figure_argument(parser)
    args = parser.parse_args(argv)
    if args.figure and (args.transforms or args.mj_options):
        parser.error("--figure records the env loops: not with --transforms or --mj-options")
    torch.set_num_threads(1)
    cfg = SimTaskConfig()
    actions = record_actions(args.seed, args.steps)
    seed = args.seed
    if args.transforms:
        for b in args.batch:
            rows, total, task = transform_costs(actions, seed, b)
            print(f"batch {b}: env step without physics {total:.0f} us per call; the simulations' own "
                  f"Python {task:.0f} us; the transforms:")
            for name, us in rows:
                print(f"  {name:60s} {us:6.0f} us")
            print(f"  {'(all transforms)':60s} {sum(us for _, us in rows):6.0f} us")
        return 0
    if args.mj_options:
        loops = mj_option_loops(actions, seed)
    else:
        loops = env_loops(actions, seed, cfg.n_substeps, args.batch)
    # Round robin, median per loop: a shared machine's speed drifts over minutes, and the
    # ratios to the dm_control loop should compare loops run at the same time.
    load_average = os.getloadavg()
    rates: dict = {name: [] for name, _ in loops}
    for _ in range(args.repeats):
        for name, fn in loops:
            rates[name].append(fn())
    rows = [(name, float(np.median(r)), min(r), max(r)) for name, r in rates.items()]
    dm = rows[0 if args.mj_options else 1][1]
    print(f"timestep {cfg.contact.timestep_s * 1e3:.3f} ms ({cfg.n_substeps} substeps per 10 ms step), "
          f"{args.steps} steps of the scripted expert on the 6 um task, one thread, "
          f"median of {args.repeats} round-robin repeats (min-max in brackets)")
    ref = "vs default" if args.mj_options else "vs dm_control"
    print(f"{'loop':48s} {'steps/s':>9s} {'[min-max]':>13s} {'x real time':>12s} {ref:>14s}")
    for name, rate, lo, hi in rows:
        print(f"{name:48s} {rate:9.0f} {f'[{lo:.0f}-{hi:.0f}]':>13s} {rate * 0.01:12.1f} {rate / dm:14.2f}")
    print(f"load average before the loops: {' / '.join(f'{x:.2f}' for x in load_average)} (1 / 5 / 15 min)")
    measured_in = environment(entries=[__file__])
    print(f"measured in: {describe(measured_in)}")
    if args.figure:
        values = {"steps": args.steps, "batches": args.batch, "repeats": args.repeats, "seed": args.seed,
                  "timestep_ms": cfg.contact.timestep_s * 1e3, "substeps": cfg.n_substeps,
                  "load_average": list(load_average), "reference": rows[1][0],
                  "loops": [{"loop": name, "steps_per_s": rate, "steps_per_s_min": lo, "steps_per_s_max": hi,
                             "x_real_time": rate * 0.01, "vs_dm_control": rate / dm}
                            for name, rate, lo, hi in rows]}
        path = write(args.figure, values, command_line("env_speed.py", argv), [measured_in])
        print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
