"""``train``: one ``peg-train`` run from a composed config: validate, demos, env, networks,
the algorithm's iterations with logging and checkpoints, final evaluation, export, plots."""

from __future__ import annotations

import inspect
import json
import os
import time
import warnings
from pathlib import Path
from typing import Optional

import torch
from omegaconf import DictConfig, OmegaConf

from peg_torchrl import simulator_versions
from peg_torchrl.artifacts.checkpoint import (
    VOLATILE_KEYS,
    CheckpointError,
    checkpoint_dir,
    load_resumable,
    nested_differences,
    save_checkpoint,
)
from peg_torchrl.artifacts.policy import export_policy
from peg_torchrl.config_checks import fold_clearance
from peg_torchrl.envs.specs import unbatched_specs
from peg_torchrl.provenance import environment
from peg_torchrl.trainers.common import (
    build_env,
    build_networks,
    evaluate,
    policy_kwargs,
    rng_state,
    seed_everything,
    set_rng_state,
    task_config,
    validate_config,
)
from peg_torchrl.trainers.logging import (
    make_logger,
    moving_average,
    plot_learning_curves,
    trim_csv_scalars,
    write_history,
)

#: Training episodes PPO on the task reward needs before it inserts (Inoue et al.: >= 100 at
#: 10 µm; here its held-out success after 20 episodes is docs/results.md's headline table's):
#: a shorter run says so.
PPO_EPISODES_TO_LEARN = 20


def prepare_demos(cfg: DictConfig, env, base_dir: Optional[Path] = None):
    """Record the default scripted demos into ``demos.path`` when it holds fewer than
    ``n_demos`` (scripted source only), then load them windowed by ``env``'s transforms.
    Errors (another clearance or control rate, no successful episode) name the dataset."""
    from peg_torchrl.collection import ensure_demos
    from peg_torchrl.data import DemoDataError, load_demos, read_demos
    from peg_torchrl.envs import ScriptedExpert

    path = Path(cfg.demos.path)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    expert = None
    if cfg.demos.source == "scripted":
        expert = OmegaConf.to_container(cfg.demos.expert, resolve=True)
        expert.pop("_target_", None)
        config = task_config(env)
        # One dataset per path, whatever the run's seed: demos are recorded with seeds 0, 1, ...
        ensure_demos(path, cfg.n_demos, seed=0, clearance_um=config.geometry.clearance_um,
                     task=config.to_dict(), epsilon=expert["epsilon"],
                     expert={k: v for k, v in expert.items() if k != "epsilon"},
                     only_success=cfg.demos.only_success, max_attempts=cfg.demos.max_attempts,
                     label=cfg.demos.label, progress=cfg.progress)
    verify = bool(cfg.demos.get("verify", True))
    if not verify:
        warnings.warn(f"{path}: demos.verify=false: the files' checksums are not checked", stacklevel=2)
    meta = read_demos(path, env=env, verify=verify).meta
    if expert is not None and meta.get("source") == "scripted":
        recorder = meta.get("recorder") or {}
        recorded = recorder.get("settings")
        if recorded is not None:  # a setting the recording left out had the expert's default
            defaults = {k: v.default for k, v in inspect.signature(ScriptedExpert).parameters.items()}
            recorded = {k: recorded.get(k, defaults.get(k)) for k in expert}
        differ = task_differences(recorded, expert, "demos.expert.")
        if recorder.get("label", "executed") != cfg.demos.label:
            differ.append(f"demos.label: {recorder.get('label', 'executed')!r} -> {cfg.demos.label!r}")
        if differ:
            warnings.warn(f"{path}: the demonstrations were recorded by another scripted expert than "
                          f"this run's demos.expert ({'; '.join(differ)}); record them again into "
                          "another demos.path (or delete the dataset) for this expert's demos",
                          stacklevel=2)
    recorded, current = meta.get("task"), task_config(env).to_dict()
    if recorded is not None:  # the task contract and, between two simulations, the simulator
        shared = set(recorded) & set(current)
        recorded, current = ({k: v for k, v in d.items() if k in shared} for d in (recorded, current))
    differ = task_differences(recorded, current)
    if differ:
        warnings.warn(f"{path}: the demonstrations were recorded with other task settings than "
                      f"this run's env ({'; '.join(differ)}); record them again into another "
                      "demos.path (or delete the dataset) to train on demonstrations of this task",
                      stacklevel=2)
    recorded, installed = meta.get("simulator_versions"), simulator_versions()
    if cfg.demos.source == "scripted" and recorded and recorded != installed:
        warnings.warn(f"{path}: the scripted demonstrations were recorded with {_releases(recorded)}; "
                      f"installed is {_releases(installed)}, with which the same seeds give other "
                      "trajectories (and other results): record them again into another demos.path "
                      "to train on this release's demos", stacklevel=2)
    if not any(ep.get("success") for ep in meta["episodes"]):
        raise DemoDataError(path / "meta.json", "episodes", f"none of the {len(meta['episodes'])} "
                            "demonstrations inserts the peg: expected at least one successful episode")
    return load_demos(path, env=env, verify=verify)[:], path


def _releases(versions: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(versions.items()))


def task_differences(recorded: Optional[dict], current: dict, prefix: str = "") -> list[str]:
    """``"group.field: recorded -> current"`` for every task setting that differs between a
    dataset's recorded task config and the env's (nothing when none was recorded)."""
    if recorded is None:
        return []
    return nested_differences(recorded, current, prefix, rel_tol=1e-12)


#: Overrides a resumed run may carry that are not part of what it trains with.
RESUME_FREE_KEYS = (*VOLATILE_KEYS, "hydra.")


def _resolve_resume(cfg: DictConfig, user_overrides: Optional[list[str]]):
    """``(config to run, checkpoint payload)`` for ``cfg.resume``: the run's own config.

    The command line's other overrides are laid over the run's config, not over the
    defaults: each must agree with what the run was made with, and one that does not is
    refused naming that key alone (a resumed run keeps its config). A group choice that is
    no config key (``experiment=...``) is checked against the whole composed config.
    ``user_overrides=None`` (a caller with a composed config): all of it must agree."""
    if not cfg.resume:
        return cfg, None
    payload = load_resumable(cfg.resume, force=bool(cfg.get("resume_force", False)))
    stored = OmegaConf.create(payload["config"])
    composed = OmegaConf.to_container(cfg, resolve=True)
    differ = nested_differences(payload["config"], composed, arrow=" vs ",
                                only_in=("the run", "this command line"), skip=VOLATILE_KEYS)
    if user_overrides is not None:
        keys = [o.split("=", 1)[0].lstrip("+~") for o in user_overrides]
        keys = [k for k in keys if not k.startswith(RESUME_FREE_KEYS)]
        missing = object()
        if all(OmegaConf.select(stored, k, default=missing) is not missing for k in keys):
            differ = [d for d in differ if d.startswith(tuple(f"{k}{end}" for k in keys for end in ".: "))]
    if differ:
        raise CheckpointError(f"resume={cfg.resume}: {'; '.join(differ[:10])} (the run vs this command "
                              "line): a resumed run keeps its own config; start a new run to change it")
    stored.resume, stored.progress, stored.plots = cfg.resume, cfg.progress, cfg.plots
    stored.resume_force = bool(cfg.get("resume_force", False))
    return stored, payload


def train(cfg: DictConfig, run_dir, user_overrides: Optional[list[str]] = None,
          base_dir: Optional[Path] = None) -> dict:
    """Run (or, with ``cfg.resume``, continue) a training run writing into ``run_dir``.

    ``user_overrides``: the command line's overrides (``resume=X`` alone continues with the
    checkpoint's config; with others the composed config must equal the checkpoint's).
    ``base_dir``: where relative data paths (``demos.path``) are resolved (default: cwd).
    Returns the final metrics (also written to ``<run_dir>/metrics.json``, with the
    environment the run was made in)."""
    fold_clearance(cfg)  # env.clearance_um: written into the task, so the config holds it once
    cfg, payload = _resolve_resume(cfg, user_overrides)
    validate_config(cfg)
    torch.set_num_threads(cfg.threads)
    run_dir = Path(run_dir)
    if payload is not None:
        run_dir = Path(payload["path"]).parent.parent
    run_dir.mkdir(parents=True, exist_ok=True)
    config = OmegaConf.to_container(cfg, resolve=True)
    seed_everything(cfg.seed)

    algo_cfg = cfg.algo
    n_train = None if algo_cfg.name == "bc" else algo_cfg.episodes_per_iter
    eval_env = build_env(cfg, seed=cfg.eval.seed)  # also the first check of env=...
    dt = task_config(eval_env).episode.control_timestep_s
    demos, demo_path = None, None
    if algo_cfg.name in ("gail", "bc"):
        demos, demo_path = prepare_demos(cfg, eval_env, base_dir)
    train_env = None
    if n_train is not None:
        train_env = build_env(cfg, seed=cfg.seed, num_envs=n_train, parallel=algo_cfg.parallel)
    nets = build_networks(cfg, eval_env)
    batch_env = _evaluation_env(cfg, eval_env)
    algo = _make_algorithm(cfg, train_env, nets, dt, demos)

    history: list[dict] = []
    start = 0
    if payload is not None:
        algo.load_state_dict(payload["state"]["algo"])
        set_rng_state(payload["state"]["rng"])
        history = payload["state"]["history"]
        start = payload["iteration"]
        trained = start >= algo.n_iterations or getattr(algo, "done", False)
        if trained and is_finished(run_dir):
            _close(eval_env, batch_env, train_env)
            return _finished(run_dir, payload, algo)
        if trained:  # killed after its last checkpoint: what follows training is still to do
            write_history(run_dir / "metrics.jsonl", history)  # its last row may not have been written
            print(f"finishing {run_dir} from {payload['path']} (trained: iteration {start} of "
                  f"{algo.n_iterations}): the held-out evaluation, policy.pt and metrics.json")
        else:
            print(f"resuming {run_dir} from {payload['path']} (iteration {start} of {algo.n_iterations})")
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    log_dir = run_dir / "logs"
    if payload is not None and cfg.logger.backend == "csv":
        trim_csv_scalars(log_dir, history[-1]["step"] if history else -1)
    logger = make_logger(cfg.logger, log_dir, algo.name)

    from peg_torchrl.progress import Progress

    unit = "epoch" if algo.name == "bc" else "episode"
    total = algo.n_iterations if algo.name == "bc" else algo_cfg.episodes
    bar = Progress(total, f"peg-train {algo.name}", unit, enabled=cfg.progress,
                   initial=history[-1]["step"] if history else 0)
    times = [e["insertion_time_s"] for row in history for e in row.get("episodes", [])]
    t0 = time.time()
    it = start
    while it < algo.n_iterations and not getattr(algo, "done", False):
        metrics = algo.iteration(it)
        it += 1
        episodes = metrics.get("episodes", [])
        step = it if algo.name == "bc" else min(it * algo_cfg.episodes_per_iter, algo_cfg.episodes)
        row = {"iteration": it, "step": step, **metrics}
        if episodes:
            times += [e["insertion_time_s"] for e in episodes]
            row["success"] = sum(e["success"] for e in episodes) / len(episodes)
            row["insertion_time_s"] = sum(e["insertion_time_s"] for e in episodes) / len(episodes)
            row["insertion_time_ma5_s"] = moving_average(times)[-1]
        # wall_s: training time so far (s), without the evaluations in the loop
        row["wall_s"] = (history[-1]["wall_s"] if history else 0.0) + time.time() - t0
        if algo.name != "bc" and cfg.eval.every and cfg.eval.episodes and step % cfg.eval.every == 0:
            t_eval = time.time()
            summary = evaluate(batch_env, nets["actor"], cfg.eval.episodes, cfg.eval.seed,
                               cfg.eval.deterministic)
            row.update(eval_success_rate=summary.success_rate,
                       eval_insertion_time_mean_s=summary.insertion_time_mean_s,
                       eval_wall_s=time.time() - t_eval)
        t0 = time.time()
        history.append(row)
        for key, value in row.items():
            if isinstance(value, (int, float)) and key not in ("iteration", "step"):
                logger.log_scalar(key, float(value), step=step)
        last = (it >= algo.n_iterations) or getattr(algo, "done", False)
        if (cfg.checkpoint.every and it % cfg.checkpoint.every == 0) or last:
            state = {"algo": algo.state_dict(), "rng": rng_state(), "history": history}
            save_checkpoint(checkpoint_dir(run_dir), it, state, config, keep=cfg.checkpoint.keep)
        write_history(run_dir / "metrics.jsonl", history)
        bar.update(step - bar.n, **{k: float(row[k]) for k in ("success", "insertion_time_s", "loss_bc",
                                                               "val_accuracy") if k in row})
    bar.close()
    if hasattr(logger, "experiment") and hasattr(logger.experiment, "files"):
        for f in logger.experiment.files.values():
            f.close()

    result = {"algo": algo.name, "run_dir": str(run_dir), "iterations": it,
              "demos": str(demo_path) if demo_path else None,
              "train_wall_s": history[-1]["wall_s"] if history else 0.0}
    line = f"{algo.name}: trained {history[-1]['step'] if history else 0} {unit}s"
    if cfg.eval.episodes:
        with Progress(cfg.eval.episodes, "peg-train held-out evaluation", "episode",
                      enabled=cfg.progress) as bar:
            summary = evaluate(batch_env, nets["actor"], cfg.eval.episodes, cfg.eval.seed,
                               cfg.eval.deterministic, progress=bar.add_episode)
        result["eval"] = summary.to_dict()
        line += f"; {cfg.eval.episodes} held-out episodes: {summary.line()}"
    obs_spec, action_spec = unbatched_specs(eval_env)
    builder, kwargs = policy_kwargs(cfg)
    env_info = {"clearance_um": task_config(eval_env).geometry.clearance_um,
                **{k: config["env"].get(k) for k in ("window", "eps", "history", "obs_keys")}}
    env_info["control_timestep_s"] = dt
    export_policy(run_dir / "policy.pt", nets["actor"], builder, kwargs, obs_spec, action_spec.shape[-1],
                  env=env_info, metrics=result.get("eval", {}))
    result["policy"] = str(run_dir / "policy.pt")
    if cfg.plots:
        plot = plot_learning_curves(history, run_dir / "learning_curves.png",
                                    title=f"{algo.name}, seed {cfg.seed}")
        result["plot"] = str(plot) if plot else None
    tmp = run_dir / "metrics.json.tmp"
    tmp.write_text(json.dumps({"config": config, **result, "environment": environment(), "history": history},
                              indent=2, default=str))
    os.replace(tmp, run_dir / "metrics.json")
    print(line)
    if algo.name == "ppo" and algo_cfg.episodes < PPO_EPISODES_TO_LEARN and cfg.eval.episodes:
        print(f"note: PPO learns from the task reward alone; on the 6 µm task it took about "
              f"{PPO_EPISODES_TO_LEARN} episodes to insert (docs/results.md): success is not expected "
              f"after {algo_cfg.episodes}")
    print(f"run dir {run_dir}: policy.pt, metrics.json, checkpoints/")
    _close(eval_env, batch_env, train_env)
    return result


def _close(*envs) -> None:
    for env in envs:
        if env is not None and not env.is_closed:
            env.close()


def is_finished(run_dir) -> bool:
    """Whether a run wrote what follows its training: ``policy.pt`` and ``metrics.json``
    (written last, atomically, so that it exists only once the rest is done)."""
    run_dir = Path(run_dir)
    return (run_dir / "metrics.json").is_file() and (run_dir / "policy.pt").is_file()


def _finished(run_dir: Path, payload: dict, algo) -> dict:
    """``resume=`` of a finished run (:func:`is_finished`): say so, evaluate nothing again,
    return the run's recorded result (``metrics.json``)."""
    print(f"{run_dir} is finished (iteration {payload['iteration']} of {algo.n_iterations}): nothing to "
          f"resume; its results are in {run_dir / 'metrics.json'} (peg-eval checkpoint={run_dir} "
          "evaluates it again)")
    data = json.loads((run_dir / "metrics.json").read_text())
    return {k: v for k, v in data.items() if k not in ("config", "history")}


def _evaluation_env(cfg: DictConfig, eval_env):
    """The env the held-out evaluations run on: ``eval_env`` itself, or for the simulated
    task with ``eval.batch`` > 1 one env stepping up to ``eval.batch`` simulations at once."""
    n = min(cfg.eval.batch, cfg.eval.episodes)
    if n <= 1 or not hasattr(getattr(eval_env, "base_env", eval_env), "seed_simulations"):
        return eval_env
    return build_env(cfg, seed=cfg.eval.seed, num_envs=n)


def _make_algorithm(cfg, train_env, nets, dt, demos):
    from peg_torchrl.trainers.bc import BCTrainer
    from peg_torchrl.trainers.gail import GAILTrainer
    from peg_torchrl.trainers.ppo import PPOTrainer

    if cfg.algo.name == "gail":
        return GAILTrainer(cfg.algo, train_env, nets, dt, cfg.seed, demos)
    if cfg.algo.name == "ppo":
        return PPOTrainer(cfg.algo, train_env, nets, dt, cfg.seed)
    return BCTrainer(cfg.algo, nets, demos)


__all__ = ["CheckpointError", "is_finished", "prepare_demos", "train"]
