"""Checks of a composed config that need neither torch nor MuJoCo, so that the command
lines reject a bad key or value before importing them: keys the schemas do not have
(``+algo.episdes=3`` included), the bounds declared on every field, the task's
cross-field rules, ``env.workers`` against the run's batches; and the one-place rule for
the clearance (:func:`fold_clearance`).

Example:
    >>> from omegaconf import OmegaConf
    >>> from dataclasses import dataclass
    >>> from peg_torchrl.bounds import bounded
    >>> @dataclass
    ... class Algo:
    ...     episodes: int = bounded(20, ge=1)
    >>> check_structure(OmegaConf.create({"algo": OmegaConf.structured(Algo)}))
    >>> cfg = OmegaConf.create({"algo": OmegaConf.structured(Algo)})
    >>> OmegaConf.update(cfg, "algo.episdes", 3, force_add=True)  # what Hydra's +algo.episdes=3 does
    >>> try:
    ...     check_structure(cfg)
    ... except ConfigError as exc:
    ...     print(exc)
    algo.episdes is not a setting of algo: did you mean algo.episodes? (its settings: episodes)
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

from peg_torchrl.bounds import _META_KEY as _BOUNDS_KEY
from peg_torchrl.cores import resolve_workers

__all__ = ["ConfigError", "check_structure", "check_task", "check_reset_targets", "check_train", "check_eval",
           "check_collect", "fold_clearance", "largest_batch"]


class ConfigError(ValueError):
    """A config value that cannot be run with (raised before anything is built)."""


def _schema_of(node: Any) -> Any:
    kind = OmegaConf.get_type(node) if isinstance(node, DictConfig) else None
    return kind if isinstance(kind, type) and dataclasses.is_dataclass(kind) else None


def unknown_key_message(path: str, key: str, allowed: list[str]) -> str:
    """``algo.episdes is not a setting of algo: did you mean algo.episodes? (its settings: ...)``."""
    where = f"{path}." if path else ""
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f": did you mean {where}{close[0]}?" if close else ""
    return (f"{where}{key} is not a setting of {path or 'the config'}{hint} "
            f"(its settings: {', '.join(allowed)})")


def check_structure(cfg: DictConfig, error: type[Exception] = ConfigError) -> None:
    """Every key of ``cfg`` is a field of its node's schema and every bounded field holds
    an allowed value; the first violation raises ``error`` naming the full key."""
    _walk(cfg, "", error)


def _walk(node: DictConfig, path: str, error: type[Exception]) -> None:
    schema = _schema_of(node)
    fields = {f.name: f for f in dataclasses.fields(schema)} if schema is not None else None
    for key in node.keys():
        key = str(key)
        full = f"{path}.{key}" if path else key
        if fields is not None and key not in fields:
            raise error(unknown_key_message(path, key, [k for k in fields if not k.startswith("_")]))
        if fields is not None and _BOUNDS_KEY in fields[key].metadata:
            fields[key].metadata[_BOUNDS_KEY].check(full, node[key], error)
        child = node._get_node(key)
        if isinstance(child, DictConfig) and not child._is_none() and not child._is_missing():
            _walk(child, full, error)


def fold_clearance(cfg: DictConfig, error: type[Exception] = ConfigError) -> None:
    """``env.clearance_um`` is a short spelling of ``env.task.geometry.clearance_um``: when
    given, it is checked (under its own name), written there and cleared, so that the
    config holds the clearance once."""
    from peg_torchrl.bounds import field_bounds
    from peg_torchrl.envs.config import GeometryConfig

    env = cfg.get("env")
    if env is None or env.get("clearance_um") is None or "task" not in env:
        return
    field_bounds(GeometryConfig, "clearance_um").check("env.clearance_um", env.clearance_um, error)
    with open_dict(cfg):
        env.task.geometry.clearance_um = float(env.clearance_um)
        env.clearance_um = None


def check_task(env: DictConfig, error: type[Exception] = ConfigError) -> None:
    """The task's cross-field rules (``episode.success_tolerance_mm`` below the hole depth,
    a timestep dividing the control period ...), as the env will check them."""
    from peg_torchrl.envs.config import SimTaskConfig, TaskConfig

    if env is None or "task" not in env:
        return
    task = OmegaConf.to_container(env.task, resolve=True)
    cls = SimTaskConfig if "contact" in task else TaskConfig
    try:
        cls(**task)
    except (ValueError, TypeError) as exc:
        raise error(f"env.task.{exc}" if " is invalid" in str(exc) else f"env.task: {exc}") from None
    cell = {name: OmegaConf.to_container(env[name], resolve=True) for name in ("robot", "randomize")
            if env.get(name) is not None}
    if cell:  # env.robot / env.randomize (make_env's): the task they make, with their messages
        try:
            SimTaskConfig.from_overrides(**{**task, **cell})
        except (ValueError, TypeError) as exc:
            raise error(f"env.{exc}" if " is invalid" in str(exc) else f"env: {exc}") from None


def largest_batch(cfg: DictConfig) -> int:
    """The most simulations one env of a ``peg-train`` run steps together: the held-out
    evaluation's ``min(eval.batch, eval.episodes)`` or the training env's
    ``algo.episodes_per_iter``."""
    n = min(cfg.eval.batch, cfg.eval.episodes)
    if cfg.algo.name != "bc" and not cfg.algo.get("parallel", False):
        n = max(n, cfg.algo.episodes_per_iter)
    return max(1, n)


def check_reset_targets(env: DictConfig, error: type[Exception] = ConfigError) -> None:
    """``env=hardware``: every start pose the task can draw lies inside the safety
    workspace (a RESET is a planned motion of the arm)."""
    from peg_torchrl.robot.config import SafetyConfig

    if env is None or "safety" not in env or "task" not in env:
        return
    start = env.task.start
    try:
        safety = SafetyConfig(**OmegaConf.to_container(env.safety, resolve=True))
        safety.check_start_distribution(start.xy_range_mm, start.height_mm, error)
    except ValueError as exc:
        raise error(f"env.{exc}") from None


def _check_common(cfg: DictConfig, batch: int, error: type[Exception]) -> None:
    check_structure(cfg, error)
    check_task(cfg.get("env"), error)
    check_reset_targets(cfg.get("env"), error)
    if cfg.get("env") is not None and "workers" in cfg.env:
        resolve_workers(cfg.env.workers, batch, "env.workers", error)


def check_train(cfg: DictConfig, error: type[Exception] = ConfigError) -> None:
    """What ``peg-train`` checks before importing anything heavy."""
    _check_common(cfg, largest_batch(cfg), error)


def check_eval(cfg: DictConfig, error: type[Exception] = ConfigError) -> None:
    """What ``peg-eval`` checks before importing anything heavy."""
    _check_common(cfg, (cfg.env.get("num_envs") or 1) if cfg.get("env") is not None else 1, error)


def check_collect(cfg: DictConfig, error: type[Exception] = ConfigError) -> None:
    """What ``peg-collect`` checks before importing anything heavy (and that teleoperation
    in MuJoCo's viewer has a display to open it on)."""
    from peg_torchrl.headless import NO_DISPLAY, has_display

    _check_common(cfg, (cfg.env.get("num_envs") or 1) if cfg.get("env") is not None else 1, error)
    demos = cfg.get("demos")
    if (demos is not None and demos.get("source") == "teleop" and demos.get("viewer") and cfg.n_episodes > 0
            and not has_display()):
        raise error(f"demos=teleop with demos.viewer=true: {NO_DISPLAY} (demos.viewer=false with "
                    "device=spacemouse or device=replay)")
