"""``peg-eval`` as a plain function: :func:`evaluate_config` runs the policy of an eval
config (scripted, push, random, or ``checkpoint=PATH``) on the env of the config and
writes the summary (JSON, Markdown), the figures and optionally a video into a run dir.
:func:`evaluate_policy` is the same without any config."""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import Any, Optional

import torch
from omegaconf import DictConfig, OmegaConf

from peg_torchrl.config_checks import ConfigError, check_eval, fold_clearance
from peg_torchrl.evaluation.metrics import evaluate_policy
from peg_torchrl.evaluation.policies import (
    POLICY_ENV_KEYS,
    LoadedPolicy,
    check_policy_env,
    load_eval_policy,
)

#: ``policy=`` values; ``checkpoint`` is implied by ``checkpoint=PATH``.
POLICIES = ("scripted", "push", "random", "checkpoint")


class EvalConfigError(ConfigError):
    """An eval config value that cannot be evaluated with."""


def _user_errors() -> tuple:
    from peg_torchrl.evaluation.plots import PlotDataError
    from peg_torchrl.evaluation.policies import PolicyEnvMismatchError, PolicyLoadError
    from peg_torchrl.evaluation.report import SweepError
    from peg_torchrl.evaluation.video import RendererUnavailableError

    return (EvalConfigError, PolicyLoadError, PolicyEnvMismatchError, SweepError, PlotDataError,
            RendererUnavailableError)


#: Errors caused by the user's input: ``peg-eval`` prints their message alone.
USER_ERRORS = _user_errors()


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _validate(cfg: DictConfig) -> str:
    policy = cfg.policy or ("checkpoint" if cfg.checkpoint else "scripted")
    if policy not in POLICIES:
        raise EvalConfigError(f"policy={policy!r} is invalid: expected one of {POLICIES}")
    if policy == "checkpoint" and not cfg.checkpoint:
        raise EvalConfigError("policy=checkpoint needs checkpoint=PATH (a policy.pt, run dir or checkpoint)")
    if cfg.checkpoint and policy != "checkpoint":
        raise EvalConfigError(f"policy={policy!r} with checkpoint={cfg.checkpoint!r}: give one of them "
                              "(checkpoint=PATH evaluates the trained policy)")
    if cfg.compare_untrained and policy != "checkpoint":
        raise EvalConfigError("compare_untrained=true needs checkpoint=PATH (the trained policy)")
    if cfg.video and cfg.video_opts.episodes < 1:
        raise EvalConfigError(f"video_opts.episodes={cfg.video_opts.episodes} is invalid: expected >= 1")
    check_eval(cfg, EvalConfigError)  # unknown keys, bounds, the task's rules, env.workers
    return policy


def evaluate_config(cfg: DictConfig, run_dir, explicit: Optional[set] = None,
                    base_dir: Optional[Path] = None) -> dict:
    """Run ``peg-eval`` for the composed eval config ``cfg`` into ``run_dir``.

    ``explicit``: the dotted config keys the user set (``env.window`` ...): with a
    checkpoint, the windowing settings it was trained with (window, eps, history,
    obs_keys) are used unless set explicitly; a mismatch is one clear error.
    ``base_dir``: where a relative ``checkpoint`` / ``sweep`` path is resolved (default cwd).
    Returns the summary dict (also in ``<run_dir>/<output>`` and ``eval.md``)."""
    from hydra.utils import instantiate

    fold_clearance(cfg)  # env.clearance_um: written into the task (one place)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    if cfg.sweep:
        from peg_torchrl.evaluation.report import report_sweep

        return report_sweep(_resolve(cfg.sweep, base), out_dir=run_dir).to_dict()
    policy_name = _validate(cfg)
    torch.set_num_threads(cfg.threads)
    loaded: Optional[LoadedPolicy] = None
    env_cfg = cfg.env
    if policy_name == "checkpoint":
        loaded = load_eval_policy(_resolve(cfg.checkpoint, base), deterministic=cfg.deterministic)
        env_cfg = _adopt_policy_env(cfg.env, loaded, explicit or set())
    env = instantiate(env_cfg, seed=cfg.seed)
    settings = {k: env_cfg.get(k) for k in POLICY_ENV_KEYS}
    settings["obs_keys"] = list(settings["obs_keys"]) if settings.get("obs_keys") is not None else None
    if loaded is not None:
        check_policy_env(loaded, env, settings)
        policy = loaded.actor
        label = f"trained ({Path(loaded.source).name})"
    else:
        from peg_torchrl.evaluation.policies import make_policy

        policy = make_policy(policy_name, env, cfg.expert, cfg.seed)
        label = policy_name
    from peg_torchrl.progress import Progress

    def progress_of(bar):
        return lambda result: bar.add_episode(result, insertion_time_s=result.duration_s)

    traces = max(cfg.traces, 1) if cfg.compare_untrained else cfg.traces  # Fig. 9 needs one
    with Progress(cfg.n_episodes, f"peg-eval {policy_name}", "episode", enabled=cfg.progress) as bar:
        summary, episodes = evaluate_policy(env, policy, cfg.n_episodes, cfg.seed, traces, progress_of(bar))
    out: dict[str, Any] = {"config": OmegaConf.to_container(cfg, resolve=True), "policy": policy_name,
                           "policy_source": loaded.source if loaded else None,
                           "env": OmegaConf.to_container(env_cfg, resolve=True), **summary.to_dict()}
    markdown = summary.markdown(f"{label}, {cfg.n_episodes} episodes, seed {cfg.seed}")
    lines = [f"{label} policy, {cfg.n_episodes} episodes: {summary.line()}"]
    untrained_eps = None
    if cfg.compare_untrained:
        untrained = loaded.untrained(cfg.seed, cfg.deterministic)
        with Progress(cfg.n_episodes, "peg-eval untrained", "episode", enabled=cfg.progress) as bar:
            u_summary, untrained_eps = evaluate_policy(env, untrained, cfg.n_episodes, cfg.seed,
                                                       max(cfg.traces, 1), progress_of(bar))
        out["untrained"] = u_summary.to_dict()
        markdown += "\n" + u_summary.markdown(f"untrained (same architecture), {cfg.n_episodes} episodes")
        lines.append(f"untrained policy, {cfg.n_episodes} episodes: {u_summary.line()}")
    dt = env.base_env.config.episode.control_timestep_s if hasattr(env, "base_env") else 0.01
    # The results first: a figure or a video that fails never loses the evaluation.
    _write_text(run_dir / cfg.output, json.dumps(out, indent=2, default=str))
    _write_text(run_dir / "eval.md", markdown)
    if cfg.plots:
        source = Path(loaded.source) if loaded is not None else None
        try:
            out["figures"] = _figures(run_dir, episodes, untrained_eps, label, dt, lines, source)
        except Exception as exc:  # noqa: BLE001 - a plot must not cost the results
            message = f"figures failed ({type(exc).__name__}: {exc}); the results are saved"
            warnings.warn(message, stacklevel=2)
            lines.append(message)
            out["figures_error"] = f"{type(exc).__name__}: {exc}"
    if cfg.video:
        from peg_torchrl.evaluation.video import record_video

        v = cfg.video_opts
        video = record_video(lambda: instantiate(env_cfg, seed=cfg.seed, num_envs=None), policy,
                             run_dir / v.name, episodes=v.episodes, seed=cfg.seed, fps=v.fps, height=v.height,
                             width=v.width, fmt=v.format, panel=v.panel)
        out["video"] = video.to_dict()
        lines.append(f"video: {video.path} ({video.frames} frames, {video.episodes} episodes)")
    env.close()
    _write_text(run_dir / cfg.output, json.dumps(out, indent=2, default=str))
    _write_text(run_dir / "eval.md", markdown)
    for line in lines:
        print(line)
    print(f"saved {run_dir / cfg.output} and {run_dir / 'eval.md'}")
    return out


def _figures(run_dir: Path, episodes, untrained_eps, label: str, dt: float, lines: list,
             source: Optional[Path]) -> dict:
    """Fig. 7 (traces), Fig. 9 (with ``compare_untrained``) and Fig. 8 (when the policy
    comes from a run dir with training metrics)."""
    from peg_torchrl.evaluation import plots

    figures = {}
    traced = [e for e in episodes if e.trace is not None]
    if traced:
        title = f"{label}: p_z, roll and pitch, {len(traced[:5])} episodes"
        figures["fig7"] = str(plots.plot_traces(traced[:5], run_dir / "fig7_traces.png", title=title))
    if untrained_eps is not None:
        fig9 = plots.plot_untrained_vs_trained(untrained_eps, episodes, run_dir / "fig9_actions.png",
                                               control_timestep_s=dt)
        figures["fig9"] = str(fig9)
    if source is not None:
        run = source.parent.parent if source.parent.name == "checkpoints" else source.parent
        if (run / "metrics.jsonl").is_file() or (run / "logs").is_dir():
            try:
                figures["fig8"] = str(plots.plot_training(run, run_dir / "fig8_training.png"))
            except plots.PlotDataError as exc:
                lines.append(f"fig8 skipped: {exc}")
    for name, path in figures.items():
        lines.append(f"{name}: {path}")
    return figures


def _resolve(path, base: Path) -> Path:
    p = Path(str(path)).expanduser()
    return p if p.is_absolute() else base / p


def _adopt_policy_env(env_cfg: DictConfig, loaded: LoadedPolicy, explicit: set) -> DictConfig:
    """``env_cfg`` with the policy's windowing settings where the user set none."""
    env_cfg = OmegaConf.create(OmegaConf.to_container(env_cfg, resolve=True))
    OmegaConf.set_struct(env_cfg, False)
    for key in POLICY_ENV_KEYS:
        value = loaded.env.get(key)
        if value is not None and f"env.{key}" not in explicit and key in env_cfg:
            env_cfg[key] = list(value) if isinstance(value, (list, tuple)) else value
    return env_cfg


def explicit_keys(overrides: list[str]) -> set:
    """Dotted keys set by Hydra command-line overrides (``env.window=8`` -> ``env.window``)."""
    keys = set()
    for o in overrides:
        key = o.split("=", 1)[0].lstrip("+~")
        keys.add(key)
    return keys


def objective_value(result: dict, key: str) -> float:
    """The float at dotted ``key`` of a ``peg-train`` result (``eval.success_rate``,
    ``eval.insertion_time_mean_s``, ``train_wall_s``): what a sweeper optimises."""
    value = result
    for part in key.split("."):
        if not isinstance(value, dict) or part not in value:
            have = sorted(value) if isinstance(value, dict) else []
            raise KeyError(f"objective={key!r} is invalid: {part!r} is not in the result (it has {have}); "
                           "the eval.* keys need eval.episodes > 0")
        value = value[part]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"objective={key!r} is invalid: it is {value!r}, expected a number")
    return float(value)
