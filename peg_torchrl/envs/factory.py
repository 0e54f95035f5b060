"""What the env factories share (:func:`~peg_torchrl.envs.make_env` for the simulation,
:func:`~peg_torchrl.envs.hardware.make_hardware_env` for the robot): the task config from
their arguments and the transforms on top of the raw env."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Optional

from torchrl.envs import EnvBase, TransformedEnv

from peg_torchrl.envs.config import TaskConfig
from peg_torchrl.envs.contract import RAW_KEYS
from peg_torchrl.envs.transforms import DEFAULT_EPS, DEFAULT_HISTORY, DEFAULT_WINDOW, make_transforms
from peg_torchrl.schema import signature_config


def task_config(cls: type[TaskConfig], task: Optional[TaskConfig | dict], clearance_um: Optional[float],
                overrides: dict[str, Any]) -> TaskConfig:
    """A ``cls`` (:class:`TaskConfig` or :class:`SimTaskConfig`) from ``task`` (a config
    or a mapping of its groups), ``clearance_um`` (µm; ``None`` keeps ``task``'s) and
    field or group ``overrides``."""
    if not isinstance(task, TaskConfig):
        task = cls.from_overrides(**dict(task or {}))
    overrides = dict(overrides)
    if clearance_um is not None:
        overrides["clearance_um"] = clearance_um
    return cls.from_overrides(base=task, **overrides)


def check_obs_keys(obs_keys: Sequence[str]) -> None:
    """Every entry of ``obs_keys`` must be a raw observation key (checked before an env is
    built: a robot env opens its link)."""
    for key in obs_keys:
        if key not in RAW_KEYS:
            raise ValueError(f"obs_keys entry {key!r} is invalid: expected some of {RAW_KEYS}")


def with_transforms(env: EnvBase, config: TaskConfig, window: int, eps: float, history: int,
                    obs_keys: Sequence[str], transforms: bool = True) -> EnvBase:
    """``env`` with :func:`~peg_torchrl.envs.transforms.make_transforms` (windowed LayerNorm
    of ``obs_keys``, action history), or ``env`` itself when ``transforms`` is false."""
    if not transforms:
        return env
    discrete = config.actions.mode == "discrete"
    return TransformedEnv(env, make_transforms(window, eps, history, list(obs_keys), discrete))


def build_task_env(make_raw: Callable[[TaskConfig, str], EnvBase], config_cls: type[TaskConfig], *,
                   clearance_um: Optional[float] = None, task: Optional[TaskConfig | dict] = None,
                   window: int = DEFAULT_WINDOW, eps: float = DEFAULT_EPS, history: int = DEFAULT_HISTORY,
                   obs_keys: Sequence[str] = ("pose", "wrench"), transforms: bool = True,
                   device: str = "cpu", **overrides: Any) -> EnvBase:
    """An env factory's body: check ``obs_keys``, build the ``config_cls`` from ``task``,
    ``clearance_um`` and ``overrides``, then ``make_raw(config, device)`` with the
    transforms (:func:`with_transforms`). The arguments are :func:`~peg_torchrl.envs.make_env`'s."""
    check_obs_keys(obs_keys)
    config = task_config(config_cls, task, clearance_um, overrides)
    return with_transforms(make_raw(config, device), config, window, eps, history, obs_keys, transforms)


#: Bounds of the arguments every env factory takes (checked at composition).
ENV_BOUNDS = {
    "clearance_um": dict(gt=0, optional=True, unit="µm", note="None: the task's"),
    "window": dict(ge=2, integer=True, unit="steps", note="the std over 1 step is 0"),
    "eps": dict(gt=0),
    "history": dict(ge=1, integer=True, unit="actions"),
    "num_envs": dict(ge=1, integer=True, optional=True, unit="simulations", note="None: unbatched"),
}

#: The task and input arguments every env factory takes (:func:`build_task_env`'s).
TaskEnvConfig = signature_config(
    build_task_env, name="TaskEnvConfig",
    fields=("clearance_um", "task", "window", "eps", "history", "obs_keys"), types={"task": TaskConfig},
    bounds={k: v for k, v in ENV_BOUNDS.items() if k != "num_envs"})
