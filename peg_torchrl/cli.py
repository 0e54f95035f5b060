"""Command-line entry points (Hydra apps)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from peg_torchrl.conf_schema import register

register()


#: Overrides whose key moved: old key -> its new spelling (refused with that message).
RENAMED = {"discriminator.absorbing": "algo.loss.absorbing (the GAIL loss builds the discriminator's "
                                      "absorbing input from it)"}


def check_renamed(prog: str, argv: list[str]) -> None:
    """Exit 2 naming the new spelling when a command-line override uses a moved key."""
    for arg in argv:
        key = arg.split("=", 1)[0].lstrip("+~")
        if key in RENAMED:
            print(f"{prog}: {key} is now {RENAMED[key]}", file=sys.stderr)
            raise SystemExit(2)


def _with_renames(prog: str, app):
    """``app`` (a Hydra main) after :func:`check_renamed` on the command line."""

    def main():
        check_renamed(prog, sys.argv[1:])
        return app()

    main.__doc__ = app.__doc__
    return main


@hydra.main(version_base="1.3", config_path="pkg://peg_torchrl.conf", config_name="eval")
def _eval_app(cfg: DictConfig) -> dict:
    """``peg-eval``: run a policy (``policy=scripted|push|random`` or ``checkpoint=PATH``)
    on the task; print and save success rate, insertion times, jams, forces and
    penetration (JSON and Markdown), figures and optionally a video (``video=true``);
    ``sweep=DIR`` aggregates a multirun dir. See docs/evaluation.md."""
    from hydra.utils import get_original_cwd

    from peg_torchrl.evaluation.run import USER_ERRORS, evaluate_config, explicit_keys

    hydra_cfg = HydraConfig.get()
    explicit = explicit_keys(list(hydra_cfg.overrides.task))
    try:
        return evaluate_config(cfg, hydra_cfg.runtime.output_dir, explicit=explicit,
                               base_dir=Path(get_original_cwd()))
    except USER_ERRORS as exc:  # bad input: one message, no traceback
        print(f"peg-eval: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


def report_main(argv=None) -> int:
    """``peg-report DIR``: aggregate a ``peg-train`` multirun dir into one table and one
    learning-curve plot over seeds (see docs/evaluation.md)."""
    import argparse

    from peg_torchrl.evaluation.report import SweepError, report_sweep

    parser = argparse.ArgumentParser(prog="peg-report", description=report_main.__doc__)
    parser.add_argument("sweep", help="a multirun dir (outputs/multirun/train/<date>)")
    parser.add_argument("--out", default=None, help="where report.md/.json/.png go (default: the sweep dir)")
    parser.add_argument("--curve", default="insertion_time_ma5_s",
                        help="metric per training episode to plot (default insertion_time_ma5_s)")
    args = parser.parse_args(argv)
    try:
        report = report_sweep(args.sweep, out_dir=args.out, curve=args.curve)
    except SweepError as exc:
        print(f"peg-report: {exc}", file=sys.stderr)
        return 2
    return 0 if report.finished else 1


DEMO_SOURCES = ("scripted", "teleop")


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(path)


@hydra.main(version_base="1.3", config_path="pkg://peg_torchrl.conf", config_name="collect")
def _collect_app(cfg: DictConfig) -> dict:
    """``peg-collect``: :func:`collect` into the Hydra run directory."""
    return collect(cfg, Path(HydraConfig.get().runtime.output_dir))


def collect(cfg: DictConfig, run_dir: Path) -> dict:
    """Record demonstrations (``demos=scripted|teleop``) into ``demos.path``; optionally
    plot one episode like the paper's Fig. 6 (``plot=true``); write ``cfg.output`` (JSON)
    and the plot into ``run_dir``. Returns the summary."""
    from hydra.utils import to_absolute_path

    from peg_torchrl.collection import record_scripted
    from peg_torchrl.data import read_demos
    from peg_torchrl.data.plot import plot_episode

    source = cfg.demos.source
    if source not in DEMO_SOURCES:
        raise ValueError(f"demos.source={source!r} is invalid: expected one of {DEMO_SOURCES}")
    path = Path(to_absolute_path(cfg.demos.path))
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    task = OmegaConf.to_container(cfg.env.task, resolve=True)
    env_kwargs = dict(clearance_um=cfg.env.clearance_um, task=task)
    hardware = "host" in cfg.env  # env=hardware: the robot (or peg-robot-emulator) behind the UDP link
    if hardware and source == "scripted" and cfg.n_episodes > 0:
        raise ValueError("demos=scripted records the simulated expert: with env=hardware use demos=teleop, "
                         "or record scripted demos with env=sim")
    results = []
    if cfg.n_episodes > 0 and source == "scripted":
        expert = OmegaConf.to_container(cfg.demos.expert, resolve=True)
        expert.pop("_target_", None)
        results = record_scripted(path, cfg.n_episodes, seed=cfg.seed, epsilon=expert.pop("epsilon"),
                                  expert=expert, only_success=cfg.demos.only_success,
                                  max_attempts=cfg.demos.max_attempts, label=cfg.demos.label, **env_kwargs)
    elif cfg.n_episodes > 0:
        from peg_torchrl.collection.teleop import run_teleop

        mapping = instantiate(cfg.demos.mapping)
        labeller = instantiate(cfg.demos.labeller,
                               control_timestep_s=cfg.env.task.episode.control_timestep_s)
        extra = {"mapping": mapping} if cfg.device._target_.endswith("ReplayDevice.from_dataset") else {}
        if extra:
            OmegaConf.update(cfg, "device.path", to_absolute_path(cfg.device.path))
        device = instantiate(cfg.device, **extra)
        if hardware:  # the teleop wrench goes through the hardware env (safety filter, link)
            env_kwargs = dict(env=instantiate(cfg.env, seed=cfg.seed, transforms=False, mode="wrench"))
        results = run_teleop(path, device, cfg.n_episodes, seed=cfg.seed, mapping=mapping, labeller=labeller,
                             save_failures=cfg.demos.save_failures, realtime=cfg.demos.realtime,
                             viewer=cfg.demos.viewer, max_ticks=cfg.demos.max_ticks, **env_kwargs)
        if hardware:
            env_kwargs["env"].close()
    demos = read_demos(path)
    saved = [r for r in results if r.saved_as is not None]
    summary = {
        "dataset": str(path),
        "source": demos.meta["source"],
        "clearance_um": demos.meta["clearance_um"],
        "episodes_in_dataset": demos.n_episodes,
        "steps_in_dataset": demos.meta["n_steps"],
        "attempts": [r.__dict__ for r in results],
        "saved": len(saved),
    }
    if cfg.plot:
        index = cfg.plot_episode % demos.n_episodes
        summary["plot"] = str(plot_episode(demos, index, out=run_dir / f"episode_{index}.png"))
    _write_json(run_dir / cfg.output, {"config": OmegaConf.to_container(cfg, resolve=True), **summary})
    times = [r.duration_s for r in saved]
    mean = f", mean insertion time {sum(times) / len(times):.2f} s" if times else ""
    print(f"{source}: saved {len(saved)} of {len(results)} attempts{mean}; {path} holds "
          f"{demos.n_episodes} episodes ({demos.meta['n_steps']} steps)")
    if cfg.plot:
        print(f"plot: {summary['plot']}")
    print(f"saved {run_dir / cfg.output}")
    return summary


@hydra.main(version_base="1.3", config_path="pkg://peg_torchrl.conf", config_name="config")
def _train_app(cfg: DictConfig) -> dict:
    """Train GAIL (default), BC or PPO (``algo=...``); ``resume=RUN_DIR`` continues a run.
    Prints the trained policy's success rate and insertion time on held-out starts."""
    from hydra.utils import get_original_cwd

    from peg_torchrl.trainers import train

    hydra_cfg = HydraConfig.get()
    _share_cores_between_jobs(cfg, hydra_cfg)
    result = train(cfg, hydra_cfg.runtime.output_dir, user_overrides=list(hydra_cfg.overrides.task),
                   base_dir=Path(get_original_cwd()))
    if cfg.get("objective"):
        from peg_torchrl.evaluation.run import objective_value

        return objective_value(result, cfg.objective)
    return result


def _share_cores_between_jobs(cfg: DictConfig, hydra_cfg) -> None:
    """``env.workers=auto`` in a job of a local parallel sweep (the joblib launcher): the
    cores available divided by the jobs running at once, so that the jobs do not
    oversubscribe the machine. An explicit ``env.workers`` is kept."""
    from omegaconf import open_dict

    from peg_torchrl.conf_schema import available_cores

    launcher = hydra_cfg.get("launcher") or {}
    target = str(launcher.get("_target_", ""))
    if "workers" not in cfg.env or cfg.env.workers != "auto" or "joblib" not in target.lower():
        return
    cores = available_cores()
    jobs = int(launcher.get("n_jobs") or 1)
    jobs = cores + 1 + jobs if jobs < 0 else jobs  # joblib: -1 is every core
    with open_dict(cfg):
        cfg.env.workers = max(1, cores // max(1, jobs))


eval_main = _with_renames("peg-eval", _eval_app)
collect_main = _with_renames("peg-collect", _collect_app)
train_main = _with_renames("peg-train", _train_app)
