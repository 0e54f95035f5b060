"""Command-line entry points (Hydra apps): ``peg-train``, ``peg-eval``, ``peg-collect``
and ``peg-report``.

Each Hydra command first composes and checks its config with the schema snapshot
(:mod:`peg_torchrl.conf_snapshot`) and the light checks (:mod:`peg_torchrl.config_checks`)
before torch, TorchRL or MuJoCo are imported: a bad key or value is one line on stderr and
exit status 2, within a second, and leaves no run directory behind. Errors of the user's
input found later (a checkpoint of another config, demonstrations of another task) are one
line and status 2 too; a bug is a traceback."""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import os
import re
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Optional

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from peg_torchrl import config_checks
from peg_torchrl.conf_snapshot import register
from peg_torchrl.headless import choose_offscreen_backend

register()

#: Overrides whose key moved: old key -> its new spelling (refused with that message).
RENAMED = {"discriminator.absorbing": "algo.loss.absorbing (the GAIL loss builds the discriminator's "
                                      "absorbing input from it)"}

#: At most this many jobs of a multirun's sweep are composed and checked up front.
MAX_PREFLIGHT_JOBS = 64


class CommandError(ValueError):
    """A bad command line: its message is printed alone (``<prog>: <message>``), status 2."""


def fail(prog: str, message) -> None:
    """Print ``<prog>: <message>`` as one line on stderr and exit with status 2."""
    print(f"{prog}: {' '.join(str(message).split())}", file=sys.stderr)
    raise SystemExit(2)


def check_renamed(prog: str, argv: list[str]) -> None:
    """Exit 2 naming the new spelling when a command-line override uses a moved key, and
    naming where the cell goes when ``env/robot`` or ``env.randomize`` meets ``env=hardware``."""
    keys = {arg.split("=", 1)[0].lstrip("+~"): arg for arg in argv}
    for key in keys:
        if key in RENAMED:
            fail(prog, f"{key} is now {RENAMED[key]}")
    if keys.get("env", "").endswith("=hardware"):
        for key in keys:
            if key == "env/robot" or key.split(".")[:2] in (["env", "robot"], ["env", "randomize"]):
                fail(prog, f"{keys[key]} is invalid with env=hardware: the robot model is the simulated "
                           "cell's (env=sim); the robot behind env=hardware is real, or emulated: "
                           "peg-robot-emulator robot=<ideal|yrc1000> task.robot.<field>=...")


def _chain(exc: BaseException):
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        yield exc
        exc = exc.__cause__ or exc.__context__


_MISSING_CHOICE = re.compile(r"Could not find '(?P<group>[^']+)/(?P<name>[^'/]+)'")


def composition_message(exc: BaseException) -> str:
    """One line for a Hydra/OmegaConf composition error, naming the key, the value and
    what is allowed (Hydra's own hint to append with ``+`` is dropped: an unknown key is
    an error with or without it)."""
    from omegaconf.errors import ConfigAttributeError, ConfigKeyError, ValidationError

    for err in _chain(exc):
        full_key = getattr(err, "full_key", None)
        if isinstance(err, (ConfigKeyError, ConfigAttributeError)) and full_key:
            path, _, key = str(full_key).rpartition(".")
            kind = getattr(err, "object_type", None)
            if isinstance(kind, type) and dataclasses.is_dataclass(kind):
                allowed = [f.name for f in dataclasses.fields(kind) if not f.name.startswith("_")]
                return config_checks.unknown_key_message(path, key, allowed)
            return f"{full_key} is not a setting"
        if isinstance(err, ValidationError) and full_key:
            return f"{full_key}: {str(err).splitlines()[0]}"
    text = str(exc)
    found = _MISSING_CHOICE.search(text)
    if found:
        options = [o for o in re.findall(r"^\t(\S+)$", text, flags=re.M) if not o.endswith("_schema")]
        group = found["group"]
        expected = f": expected one of {', '.join(options)}" if options else ""
        return f"{group}={found['name']} is not a choice of {group}{expected}"
    lines = [line.strip() for line in text.splitlines()
             if line.strip() and "HYDRA_FULL_ERROR" not in line and not line.strip().startswith("To append")]
    return "; ".join(lines) or type(exc).__name__


def _jobs(overrides: list[str], parsed: list) -> list[tuple[str, ...]]:
    """The override lists of a multirun's jobs (the first :data:`MAX_PREFLIGHT_JOBS`)."""
    choices = []
    for text, override in zip(overrides, parsed):
        values = None
        if override.is_sweep_override():
            try:
                values = list(override.sweep_string_iterator())
            except Exception:  # an interval or tagged sweep for a sweeper plugin: not expandable
                values = None
        if values is None:
            choices.append([text])
        else:
            prefix = text.split("=", 1)[0]
            choices.append([f"{prefix}={v}" for v in values])
    return list(itertools.islice(itertools.product(*choices), MAX_PREFLIGHT_JOBS))


def preflight(prog: str, config_name: str, check: Callable, argv: list[str]) -> None:
    """Compose ``config_name`` with the command line's overrides (every job of a multirun,
    up to :data:`MAX_PREFLIGHT_JOBS`) and run ``check`` on each config; a failure is one
    line and exit status 2. Hydra's own options (``--help``, ``--cfg``, ``--info`` ...) are
    left to Hydra."""
    from hydra import compose, initialize_config_module
    from hydra._internal.utils import get_args_parser
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser

    args = get_args_parser().parse_args(argv)  # a bad option: argparse's usage line, status 2
    if (args.help or args.hydra_help or args.cfg or args.info or args.shell_completion or args.config_path
            or args.config_name or args.config_dir or args.experimental_rerun):
        return
    overrides = list(args.overrides)
    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception as exc:
        fail(prog, composition_message(exc))
    sweeps = [o for o in parsed if o.is_sweep_override()]
    if sweeps and not args.multirun:
        key = sweeps[0].get_key_element()
        fail(prog, f"{sweeps[0].input_line} sweeps {key}: add -m (--multirun) for one job per value, "
                   f"or write {key}=[...] for a list")
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3", job_name=prog):
            for job in (_jobs(overrides, parsed) if args.multirun else [tuple(overrides)]):
                try:
                    cfg = compose(config_name=config_name, overrides=list(job))
                except Exception as exc:
                    fail(prog, composition_message(exc))
                try:
                    config_checks.fold_clearance(cfg)
                    check(cfg)
                except ValueError as exc:  # ConfigError, and the task's own checks
                    fail(prog, str(exc))
    finally:
        GlobalHydra.instance().clear()


def resume_in_place(prog: str, argv: list[str]) -> list[str]:
    """``peg-train resume=RUN``: Hydra's run dir becomes the run's own (and no ``.hydra/`` is
    written into it), so that continuing a run creates no new, empty ``outputs/train/<date>/``.
    A path that does not exist is one line and status 2."""
    from hydra._internal.utils import get_args_parser

    args = get_args_parser().parse_args(argv)
    resume = [o.split("=", 1)[1] for o in args.overrides if o.split("=", 1)[0].lstrip("+") == "resume"]
    if (args.multirun or not resume or resume[-1] in ("", "null", "None")
            or any(o.startswith("hydra.run.dir=") for o in args.overrides)):
        return argv
    path = Path(resume[-1]).expanduser()
    if not path.exists():
        fail(prog, f"resume={resume[-1]!r} is invalid: no such run dir or checkpoint file")
    path = path.resolve()
    run_dir = path if path.is_dir() else path.parent
    if run_dir.name == "checkpoints":  # a checkpoint file: <run>/checkpoints/ckpt_*.pt
        run_dir = run_dir.parent
    return [*argv, f"hydra.run.dir={run_dir}", "hydra.output_subdir=null"]


def print_help(prog: str) -> None:
    """The command's ``--help``: the template of ``conf/hydra/help/<prog>.yaml`` (what Hydra
    prints too, without its seconds of listing every config group first)."""
    from importlib import resources

    name = prog.replace("-", "_")
    text = (resources.files("peg_torchrl.conf") / "hydra" / "help" / f"{name}.yaml").read_text()
    print(OmegaConf.create(text)["template"])


def _hydra_command(prog: str, config_name: str, check: Callable, app: Callable,
                   rewrite: Optional[Callable[[str, list[str]], list[str]]] = None) -> Callable[[], None]:
    """The console entry point of a Hydra ``app``: an offscreen renderer when headless, moved
    keys, the preflight composition and checks, ``rewrite`` of the command line, then Hydra."""

    def main() -> None:
        choose_offscreen_backend()
        argv = sys.argv[1:]
        if argv and argv[0] in ("-h", "--help") and len(argv) == 1:
            print_help(prog)
            return
        check_renamed(prog, argv)
        preflight(prog, config_name, check, argv)
        if rewrite is not None:
            sys.argv[1:] = rewrite(prog, argv)
        app()

    main.__doc__ = app.__doc__
    return main


def user_errors(*more: type) -> tuple:
    """The errors of the user's input a command reports in one line (and ``more``): with
    them a robot that does not answer when ``env=hardware`` opens the link (its message
    names the address and what to start there), and a controller that refuses it (its
    message names the setting or the fault: a missing force scale, a RESET target outside
    its box, another sender's live session)."""
    from peg_torchrl.artifacts.checkpoint import CheckpointError
    from peg_torchrl.artifacts.loading import PolicyLoadError
    from peg_torchrl.conf_snapshot import StaleSnapshotError
    from peg_torchrl.data.store import DemoDataError
    from peg_torchrl.robot.link import ControllerRefused, ControllerUnreachable

    return (config_checks.ConfigError, CheckpointError, PolicyLoadError, DemoDataError, StaleSnapshotError,
            CommandError, ControllerUnreachable, ControllerRefused, *more)


def _holds_only_hydra_files(run_dir: Path) -> bool:
    return run_dir.is_dir() and all(p.name == ".hydra" or p.suffix == ".log" for p in run_dir.iterdir())


@contextlib.contextmanager
def reported(prog: str, run_dir, errors: Callable[[], tuple] = user_errors, remove_empty: bool = True):
    """Run a command's body: an error of ``errors()`` is one line and exit status 2, and
    (``remove_empty``) a run dir holding nothing but Hydra's own files, which this command
    made, is removed (a failed start leaves none)."""
    try:
        yield
    except Exception as exc:
        if not isinstance(exc, errors()):
            raise
        if remove_empty and _holds_only_hydra_files(Path(run_dir)):
            shutil.rmtree(run_dir, ignore_errors=True)
        fail(prog, str(exc))


@hydra.main(version_base="1.3", config_path="pkg://peg_torchrl.conf", config_name="eval")
def _eval_app(cfg: DictConfig) -> dict:
    """``peg-eval``: run a policy (``policy=scripted|push|random`` or ``checkpoint=PATH``)
    on the task; print and save success rate, insertion times, jams, forces and
    penetration (JSON and Markdown), figures and optionally a video (``video=true``);
    ``sweep=DIR`` aggregates a multirun dir. See docs/evaluation.md."""
    from hydra.utils import get_original_cwd

    hydra_cfg = HydraConfig.get()
    run_dir = hydra_cfg.runtime.output_dir

    def errors():
        from peg_torchrl.evaluation.run import USER_ERRORS

        return user_errors(*USER_ERRORS)

    with reported("peg-eval", run_dir, errors):
        from peg_torchrl.conf_snapshot import check_current
        from peg_torchrl.evaluation.run import evaluate_config, explicit_keys

        check_current()
        explicit = explicit_keys(list(hydra_cfg.overrides.task))
        return evaluate_config(cfg, run_dir, explicit=explicit, base_dir=Path(get_original_cwd()))


def report_main(argv=None) -> int:
    """``peg-report DIR``: aggregate a ``peg-train`` multirun dir into one table and one
    learning-curve plot over seeds (see docs/evaluation.md)."""
    import argparse

    from peg_torchrl.evaluation.report import SweepError, report_sweep

    parser = argparse.ArgumentParser(
        prog="peg-report", description=report_main.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  peg-train -m experiment=smoke algo=gail,bc seed=0,1\n"
               "  peg-report outputs/multirun/train/latest\n\n"
               "exit status: 0 when every job finished, 1 when some did not, 2 for a bad directory.\n"
               "Guide: docs/evaluation.md.")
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


def collect(cfg: DictConfig, run_dir: Path) -> dict:
    """Record demonstrations (``demos=scripted|teleop``) into ``demos.path``; optionally
    plot one episode like the paper's Fig. 6 (``plot=true``); write ``cfg.output`` (JSON)
    and the plot into ``run_dir``. Returns the summary."""
    from hydra.utils import to_absolute_path

    from peg_torchrl.collection import record_scripted
    from peg_torchrl.data import read_demos
    from peg_torchrl.data.plot import plot_episode

    config_checks.fold_clearance(cfg)
    source = cfg.demos.source
    if source not in DEMO_SOURCES:
        raise CommandError(f"demos.source={source!r} is invalid: expected one of {DEMO_SOURCES}")
    path = Path(to_absolute_path(cfg.demos.path))
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    task = OmegaConf.to_container(cfg.env.task, resolve=True)
    env_kwargs = dict(task=task)  # the clearance is the task's (fold_clearance)
    hardware = "host" in cfg.env  # env=hardware: the robot (or peg-robot-emulator) behind the UDP link
    if hardware and source == "scripted" and cfg.n_episodes > 0:
        raise CommandError("demos=scripted records the simulated expert: with env=hardware use demos=teleop, "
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


@hydra.main(version_base="1.3", config_path="pkg://peg_torchrl.conf", config_name="collect")
def _collect_app(cfg: DictConfig) -> dict:
    """``peg-collect``: :func:`collect` into the Hydra run directory."""
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    with reported("peg-collect", run_dir):
        from peg_torchrl.conf_snapshot import check_current

        check_current()
        return collect(cfg, run_dir)


@hydra.main(version_base="1.3", config_path="pkg://peg_torchrl.conf", config_name="config")
def _train_app(cfg: DictConfig) -> dict:
    """Train GAIL (default), BC or PPO (``algo=...``); ``resume=RUN_DIR`` continues a run.
    Prints the trained policy's success rate and insertion time on held-out starts."""
    from hydra.utils import get_original_cwd

    hydra_cfg = HydraConfig.get()
    run_dir = hydra_cfg.runtime.output_dir
    # resume=RUN runs in the run's own dir (resume_in_place): never removed here
    with reported("peg-train", run_dir, remove_empty=not cfg.get("resume")):
        from peg_torchrl.conf_snapshot import check_current
        from peg_torchrl.trainers import train

        check_current()
        _share_cores_between_jobs(cfg, hydra_cfg)
        if not cfg.get("resume"):
            link_latest(hydra_cfg)
        result = train(cfg, run_dir, user_overrides=list(hydra_cfg.overrides.task),
                       base_dir=Path(get_original_cwd()))
    if cfg.get("objective"):
        from peg_torchrl.evaluation.run import objective_value

        return objective_value(result, cfg.objective)
    return result


def link_latest(hydra_cfg) -> Path:
    """Point ``<outputs>/latest`` at this run: ``outputs/train/latest`` at the run dir, or in
    a multirun ``outputs/multirun/train/latest`` at the sweep dir, so that the next command
    can name it (``peg-eval checkpoint=outputs/train/latest``, ``peg-report
    outputs/multirun/train/latest``). The link is relative and replaced atomically."""
    from hydra.types import RunMode

    target = Path(hydra_cfg.sweep.dir if hydra_cfg.mode == RunMode.MULTIRUN else hydra_cfg.runtime.output_dir)
    target = target.resolve()
    link = target.parent / "latest"
    tmp = target.parent / f".latest.{os.getpid()}"
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    tmp.symlink_to(target.name, target_is_directory=True)
    os.replace(tmp, link)
    return link


def _share_cores_between_jobs(cfg: DictConfig, hydra_cfg) -> None:
    """``env.workers=auto`` in a job of a local parallel sweep (the joblib launcher): the
    cores available divided by the jobs running at once, so that the jobs do not
    oversubscribe the machine. An explicit ``env.workers`` is kept."""
    from omegaconf import open_dict

    from peg_torchrl.cores import available_cores

    launcher = hydra_cfg.get("launcher") or {}
    target = str(launcher.get("_target_", ""))
    if "workers" not in cfg.env or cfg.env.workers != "auto" or "joblib" not in target.lower():
        return
    cores = available_cores()
    jobs = int(launcher.get("n_jobs") or 1)
    jobs = cores + 1 + jobs if jobs < 0 else jobs  # joblib: -1 is every core
    with open_dict(cfg):
        cfg.env.workers = max(1, cores // max(1, jobs))


eval_main = _hydra_command("peg-eval", "eval", config_checks.check_eval, _eval_app)
collect_main = _hydra_command("peg-collect", "collect", config_checks.check_collect, _collect_app)
train_main = _hydra_command("peg-train", "config", config_checks.check_train, _train_app, resume_in_place)
