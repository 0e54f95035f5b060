"""Hydra structured-config schemas, registered in the ConfigStore.

One dataclass per config group choice (``env=sim`` ...), so that a typo or a wrong type in
an override fails at composition with Hydra's own message. The YAML files in ``conf/``
extend these schemas (``defaults: [<name>_schema]``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore

from peg_torchrl.envs.config import TaskConfig
from peg_torchrl.envs.transforms import DEFAULT_EPS, DEFAULT_HISTORY, DEFAULT_WINDOW


@dataclass
class SimEnvConfig:
    """``env=sim``: arguments of :func:`peg_torchrl.envs.make_env`."""

    _target_: str = "peg_torchrl.envs.make_env"
    clearance_um: Optional[float] = None
    task: TaskConfig = field(default_factory=TaskConfig)
    num_envs: Optional[int] = None
    window: int = DEFAULT_WINDOW
    eps: float = DEFAULT_EPS
    history: int = DEFAULT_HISTORY
    obs_keys: list[str] = field(default_factory=lambda: ["pose", "wrench"])


@dataclass
class ExpertConfig:
    """Arguments of :class:`peg_torchrl.envs.ScriptedExpert` (times s, lengths mm)."""

    _target_: str = "peg_torchrl.envs.ScriptedExpert"
    stall_window_s: float = 0.15
    stall_progress_mm: float = 0.02
    backoff_s: float = 0.3
    calm_after_s: float = 1.0
    epsilon: float = 0.0


@dataclass
class EvalConfig:
    """``peg-eval``: run a policy for ``n_episodes`` and report success and insertion time."""

    env: Any = None
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    policy: str = "scripted"
    n_episodes: int = 20
    seed: int = 0
    output: str = "eval.json"


def register() -> None:
    cs = ConfigStore.instance()
    cs.store(name="eval_schema", node=EvalConfig)
    cs.store(group="env", name="sim_schema", node=SimEnvConfig)
