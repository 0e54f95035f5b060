"""Where the wall time of ``peg-train`` goes: physics, the task's Python, TorchRL's env and
transforms, policy inference, the PPO update, the discriminator, the held-out evaluation,
checkpoint and log I/O. A table of seconds and fractions that sums to the wall time.

    python benchmarks/train_profile.py                 # the default peg-train (GAIL, 20 episodes)
    python benchmarks/train_profile.py --quick         # experiment=smoke
    python benchmarks/train_profile.py -- env.workers=1 algo.episodes=5   # any peg-train overrides
    python benchmarks/train_profile.py --workers 1 auto --figure train_profile   # two runs, back to back

Each category is charged the time spent in its functions, minus the time of any category
called inside them (an exclusive attribution: the physics inside an evaluation counts as
physics, the policy inside the PPO loss as PPO). ``physics`` is the time inside MuJoCo's
batch calls (``mj_step`` of every simulation and the resets' forward passes): the
physics-only time of the steps the run simulated, measured in this run. With more than one
worker it is the wall time of the parallel calls. The categories:

- ``physics``: ``mujoco.batch.Batch.step/forward/reset``;
- ``task Python``: :class:`~peg_torchrl.envs.simulations.PegInHoleSimulations` around them
  (actions → wrenches, episode rules, observations);
- ``TorchRL env, transforms, rollout``: ``EnvBase.step/reset/rollout`` and the transforms;
- ``policy inference``: the actor called by a rollout or an evaluation;
- ``PPO update``: GAE and the PPO epochs; ``discriminator``: its training and the reward it
  gives the rollout;
- ``held-out evaluation``: the evaluation's own loop (episode statistics);
- ``checkpoint and log I/O``: checkpoints, metrics, the logger, the exported policy, plots;
- ``setup``: demonstrations (recorded when missing), envs, networks;
- ``other``: the rest (the training loop itself, imports after the start).

``--workers W [W ...]`` profiles one run per value (``env.workers=W`` after the overrides),
back to back; ``--figure NAME`` also writes each run's wall, training and physics-only time
and its held-out result to ``docs/figures/NAME.json`` (``benchmarks/speed_figures.py``).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Optional

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parent.parent

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from figures import add_figure_argument, command_line, write  # noqa: E402

CATEGORIES = ("physics", "task Python", "TorchRL env, transforms, rollout", "policy inference",
              "PPO update", "discriminator", "held-out evaluation", "checkpoint and log I/O", "setup",
              "other")


class CategoryClock:
    """Exclusive wall time per category: a stack of the active categories; the time between
    two events is charged to the category on top (``other`` when none)."""

    def __init__(self):
        self.seconds: dict[str, float] = defaultdict(float)
        self.stack: list[str] = []
        self._t = time.perf_counter()
        self.control_steps = 0
        self.physics_calls = 0

    def _charge(self) -> None:
        now = time.perf_counter()
        self.seconds[self.stack[-1] if self.stack else "other"] += now - self._t
        self._t = now

    def wrap(self, fn: Callable, category: str, within: Optional[tuple] = None) -> Callable:
        """``fn`` charging its time to ``category`` (only when called inside one of the
        categories ``within``, if given)."""

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            if within is not None and (not self.stack or self.stack[-1] not in within):
                return fn(*args, **kwargs)
            self._charge()
            self.stack.append(category)
            try:
                return fn(*args, **kwargs)
            finally:
                self._charge()
                self.stack.pop()

        timed.__wrapped_by_clock__ = True
        return timed

    def patch(self, owner, name: str, category: str, within: Optional[tuple] = None) -> None:
        fn = getattr(owner, name)
        if getattr(fn, "__wrapped_by_clock__", False):
            return
        setattr(owner, name, self.wrap(fn, category, within))


def instrument(clock: CategoryClock) -> None:
    """Patch the functions of each category (classes and the trainer's module namespace)."""
    from mujoco import batch as mj_batch
    from torchrl.envs import EnvBase
    from torchrl.record.loggers.csv import CSVLogger

    import peg_torchrl.trainers.common as common
    import peg_torchrl.trainers.run as run
    from peg_torchrl.objectives.ppo import PPO
    from peg_torchrl.objectives.reward import DiscriminatorReward
    from peg_torchrl.trainers.gail import GAILTrainer
    from peg_torchrl.trainers.ppo import PPOTrainer

    try:
        from peg_torchrl.envs.simulations import PegInHoleSimulations
    except ImportError:  # a tree before the batched simulations: one dm_control env per simulation
        PegInHoleSimulations = None
    if PegInHoleSimulations is not None:
        step = mj_batch.Batch.step

        @functools.wraps(step)
        def counted_step(self, ids=None, nstep=1, *args, **kwargs):
            clock.control_steps += self.nsim if ids is None else len(ids)
            clock.physics_calls += 1
            return step(self, ids, nstep, *args, **kwargs)

        mj_batch.Batch.step = counted_step
        for name in ("step", "forward", "reset"):
            clock.patch(mj_batch.Batch, name, "physics")
        for name in ("step", "reset"):
            clock.patch(PegInHoleSimulations, name, "task Python")
    else:
        import mujoco
        from dm_control.rl import control

        mj_step = mujoco.mj_step

        def counted_mj_step(model, data, nstep=1):
            clock.control_steps += 1
            clock.physics_calls += 1
            return mj_step(model, data, nstep)

        mujoco.mj_step = counted_mj_step  # dm_control's Physics.step looks it up per call
        for name in ("mj_step", "mj_forward", "mj_resetData"):
            clock.patch(mujoco, name, "physics")
        for name in ("step", "reset"):
            clock.patch(control.Environment, name, "task Python")
    for name in ("step", "reset", "rollout", "step_and_maybe_reset", "maybe_reset"):
        clock.patch(EnvBase, name, "TorchRL env, transforms, rollout")
    clock.patch(PPOTrainer, "ppo_update", "PPO update")
    clock.patch(PPO, "relabel", "PPO update")
    clock.patch(GAILTrainer, "pre_update", "discriminator")
    clock.patch(DiscriminatorReward, "forward", "discriminator")
    clock.patch(run, "evaluate", "held-out evaluation")
    for name in ("save_checkpoint", "write_history", "export_policy", "plot_learning_curves", "make_logger"):
        clock.patch(run, name, "checkpoint and log I/O")
    clock.patch(CSVLogger, "log_scalar", "checkpoint and log I/O")
    for name in ("prepare_demos", "build_env", "_evaluation_env", "_make_algorithm"):
        clock.patch(run, name, "setup")

    build_networks = run.build_networks

    def build_and_time_the_actor(cfg, env):
        nets = build_networks(cfg, env)
        actor = nets["actor"]
        # the actor inside a rollout or an evaluation is inference; inside a loss it is PPO's
        actor.forward = clock.wrap(actor.forward, "policy inference",
                                   within=("TorchRL env, transforms, rollout", "held-out evaluation"))
        return nets

    run.build_networks = clock.wrap(build_and_time_the_actor, "setup")
    common.build_networks = run.build_networks


def provenance() -> dict:
    """The environment measured in (:func:`peg_torchrl.provenance.environment`: versions,
    commit, code digest, CPU, cores, threads), with the date, host and load."""
    from peg_torchrl.provenance import environment

    return {**environment(entries=[__file__]), "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
            "host": platform.node(), "load_avg_1min": os.getloadavg()[0]}


def profile(overrides: list[str], run_dir: Path) -> dict:
    """Run ``peg-train`` with ``overrides`` into ``run_dir`` under the clock."""
    from hydra import compose, initialize_config_module

    from peg_torchrl.conf_schema import register
    from peg_torchrl.trainers.run import train

    register()
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=["progress=false", *overrides])
    clock = CategoryClock()
    instrument(clock)
    t0 = time.perf_counter()
    clock._t = t0
    result = train(cfg, run_dir, user_overrides=overrides, base_dir=ROOT)
    clock._charge()
    wall = clock._t - t0  # the charges tile [t0, the last charge]: they sum to it
    seconds = {c: clock.seconds.get(c, 0.0) for c in CATEGORIES}
    physics = seconds["physics"]
    ev = result.get("eval") or {}
    return {"overrides": overrides, "wall_s": wall, "seconds": seconds, "control_steps": clock.control_steps,
            "physics_calls": clock.physics_calls, "wall_over_physics": wall / physics if physics else None,
            "train_wall_s": result.get("train_wall_s"), "eval_success_rate": ev.get("success_rate"),
            "eval_insertion_time_mean_s": ev.get("insertion_time_mean_s"),
            "eval_episodes": ev.get("n_episodes"),
            "workers": cfg.env.get("workers"), "provenance": provenance()}


def print_table(report: dict) -> None:
    wall = report["wall_s"]
    print(f"peg-train {' '.join(report['overrides']) or '(default)'}: wall {wall:.1f} s, "
          f"{report['control_steps']} simulated control steps in {report['physics_calls']} batch calls, "
          f"env.workers={report['workers']}")
    print(f"{'category':36s} {'s':>8s} {'fraction':>9s}")
    for category, s in report["seconds"].items():
        print(f"{category:36s} {s:8.1f} {s / wall:9.1%}")
    print(f"{'total (wall)':36s} {wall:8.1f} {1:9.1%}")
    physics = report["seconds"]["physics"]
    if physics:
        print(f"physics-only time of these steps: {physics:.1f} s ({report['control_steps'] / physics:.0f} "
              f"control steps/s); wall / physics = {report['wall_over_physics']:.2f}")
    if report["eval_success_rate"] is not None:
        print(f"held-out: success {report['eval_success_rate']:.0%}, insertion time mean "
              f"{report['eval_insertion_time_mean_s']:.2f} s")
    p = report["provenance"]
    dirty = " (dirty)" if p["dirty"] else ""
    print(f"measured {p['date_utc']} UTC on {p['host']} ({p['cores']} cores, load {p['load_avg_1min']:.2f}), "
          f"commit {p['commit']}{dirty}, torch {p['torch']}, torchrl {p['torchrl']}, mujoco {p['mujoco']}")


def figure_values(reports: list[dict]) -> dict:
    """The figure file's values: per run, the times and the held-out result it printed."""
    runs = []
    for r in reports:
        physics = r["seconds"]["physics"]
        runs.append({"overrides": r["overrides"], "workers": r["workers"], "wall_s": r["wall_s"],
                     "train_wall_s": r["train_wall_s"], "physics_s": physics,
                     "wall_over_physics": r["wall_over_physics"], "control_steps": r["control_steps"],
                     "control_steps_per_physics_s": r["control_steps"] / physics if physics else None,
                     "eval_episodes": r.get("eval_episodes"), "eval_success_rate": r["eval_success_rate"],
                     "eval_insertion_time_mean_s": r["eval_insertion_time_mean_s"],
                     "seconds": r["seconds"], "load_avg_1min": r["provenance"]["load_avg_1min"],
                     "date_utc": r["provenance"]["date_utc"]})
    return {"runs": runs}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="experiment=smoke instead of the default run")
    parser.add_argument("--json", type=Path, help="also write the report here (a list with --workers)")
    parser.add_argument("--run-dir", type=Path, help="keep the run here (not a temp dir)")
    parser.add_argument("--workers", nargs="+", default=None, metavar="W",
                        help="one run per value, back to back, with env.workers=W after the overrides")
    add_figure_argument(parser)
    parser.add_argument("overrides", nargs="*", help="peg-train overrides (after --)")
    args = parser.parse_args(argv)
    overrides = (["experiment=smoke"] if args.quick else []) + list(args.overrides)
    if args.workers is None:
        if args.run_dir is not None:
            report = profile(overrides, args.run_dir)
        else:
            with tempfile.TemporaryDirectory(prefix="train_profile_") as tmp:
                report = profile(overrides, Path(tmp) / "run")
        print_table(report)
        reports = [report]
    else:
        reports = [run_alone(args, [*overrides, f"env.workers={w}"], k) for k, w in enumerate(args.workers)]
    if args.json:
        args.json.write_text(json.dumps(reports[0] if args.workers is None else reports, indent=2))
    if args.figure:
        extra = ("date_utc", "host", "load_avg_1min")  # in the values
        environments = [{k: v for k, v in r["provenance"].items() if k not in extra} for r in reports]
        path = write(args.figure, figure_values(reports), command_line("train_profile.py", argv),
                     environments)
        print(f"wrote {path}", file=sys.stderr)
    return 0


def run_alone(args, overrides: list[str], k: int) -> dict:
    """One profiled run in a process of its own (the clock patches the library's classes
    once per process); its table goes to this one's output, its report is returned."""
    with tempfile.TemporaryDirectory(prefix="train_profile_") as tmp:
        out = Path(tmp) / "report.json"
        cmd = [sys.executable, os.path.abspath(__file__), "--json", str(out)]
        if args.run_dir is not None:
            cmd += ["--run-dir", str(args.run_dir / f"run{k}")]
        subprocess.run([*cmd, "--", *overrides], check=True)
        return json.loads(out.read_text())


if __name__ == "__main__":
    sys.exit(main())
