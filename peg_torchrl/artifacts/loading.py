"""A trained policy from what ``peg-train`` writes: an exported ``policy.pt``, a run dir
(its ``policy.pt``, or its newest checkpoint when the run has not finished) or a checkpoint
file, with the architecture and the env settings it was trained with."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import torch

from peg_torchrl.artifacts.checkpoint import FORMAT as CKPT_FORMAT
from peg_torchrl.artifacts.checkpoint import list_checkpoints
from peg_torchrl.artifacts.policy import BUILDERS
from peg_torchrl.artifacts.policy import FORMAT as POLICY_FORMAT
from peg_torchrl.envs.specs import unbatched_specs

#: Env settings a policy depends on (the windowing transforms); ``make_env`` arguments.
POLICY_ENV_KEYS = ("window", "eps", "history", "obs_keys")


class PolicyLoadError(ValueError):
    """``checkpoint=PATH`` does not exist or holds no policy."""


@dataclass
class LoadedPolicy:
    """A policy to evaluate and what it expects."""

    actor: Any                                   #: a ``ProbabilisticActor``
    source: str                                  #: the file it was read from
    kind: str                                    #: ``"policy"`` (exported) or ``"checkpoint"``
    env: dict = field(default_factory=dict)      #: the env settings it was trained with
    input_shapes: dict = field(default_factory=dict)  #: key -> [dims] of its inputs
    builder: str = ""
    kwargs: dict = field(default_factory=dict)
    n_actions: int = 4
    iteration: Optional[int] = None              #: checkpoint iteration (None: exported)

    def untrained(self, seed: int = 0, deterministic: bool = False):
        """A freshly initialised actor of the same architecture (torch seed ``seed``)."""
        return build_actor(self.builder, self.kwargs, self.input_shapes, self.n_actions, None,
                           deterministic, seed=seed)


def build_actor(builder: str, kwargs: dict, input_shapes: dict, n_actions: int,
                state_dict: Optional[dict], deterministic: bool = False, seed: Optional[int] = None):
    """Rebuild an actor with ``builder(spec, OneHot(n_actions), **kwargs)`` and load
    ``state_dict`` (random weights from ``torch.manual_seed(seed)`` when ``None``)."""
    import importlib

    from torchrl.data import Composite, OneHot, Unbounded

    if builder not in BUILDERS:
        raise PolicyLoadError(f"policy builder {builder!r} is invalid: expected one of {BUILDERS}")
    module, name = builder.rsplit(".", 1)
    make = getattr(importlib.import_module(module), name)
    spec = Composite({k: Unbounded(tuple(s)) for k, s in input_shapes.items()})
    with torch.random.fork_rng(devices=[]):
        if seed is not None:
            torch.manual_seed(seed)
        actor = make(spec, OneHot(n_actions, dtype=torch.int64), **kwargs,
                     default_interaction_type="deterministic" if deterministic else "random")
    if state_dict is not None:
        actor.load_state_dict(state_dict)
    return actor.eval()


def _env_settings(config_env: dict, control_timestep_s: Optional[float] = None) -> dict:
    out = {k: config_env.get(k) for k in ("clearance_um", *POLICY_ENV_KEYS)}
    if out["clearance_um"] is None:  # the one place since env.clearance_um folds into the task
        out["clearance_um"] = ((config_env.get("task") or {}).get("geometry") or {}).get("clearance_um")
    if control_timestep_s is not None:
        out["control_timestep_s"] = control_timestep_s
    return out


def load_eval_policy(path, deterministic: bool = False) -> LoadedPolicy:
    """Load the policy at ``path``: an exported policy file, a run dir (``policy.pt``, else
    its newest checkpoint) or a checkpoint file. Raises :class:`PolicyLoadError` naming the
    path and what was expected."""
    expected = ("expected an exported policy (policy.pt), a peg-train run dir (holding policy.pt or "
                "checkpoints/ckpt_*.pt) or a checkpoint file")
    path = Path(path).expanduser()
    if not path.exists():
        raise PolicyLoadError(f"checkpoint={str(path)!r} does not exist: {expected}")
    file = path
    if path.is_dir():
        if (path / "policy.pt").is_file():
            file = path / "policy.pt"
        else:
            found = list_checkpoints(path / "checkpoints") or list_checkpoints(path)
            if not found:
                raise PolicyLoadError(f"checkpoint={str(path)!r} is a directory without policy.pt or "
                                      f"checkpoints: {expected}")
            file = found[-1]
    try:
        payload = torch.load(file, map_location="cpu", weights_only=True)  # never runs a file's code
    except Exception as exc:  # not a torch file, truncated, ...
        raise PolicyLoadError(f"checkpoint={str(file)!r} cannot be read as a policy or checkpoint "
                              f"({type(exc).__name__}: {exc}): {expected}") from None
    fmt = payload.get("format") if isinstance(payload, dict) else None
    if fmt == POLICY_FORMAT:
        return LoadedPolicy(
            actor=build_actor(payload["builder"], payload["kwargs"], payload["input_shapes"],
                              payload["n_actions"], payload["state_dict"], deterministic),
            source=str(file), kind="policy", env=dict(payload.get("env", {})),
            input_shapes=payload["input_shapes"], builder=payload["builder"], kwargs=payload["kwargs"],
            n_actions=payload["n_actions"])
    if fmt == CKPT_FORMAT:
        return _from_checkpoint(payload, file, deterministic)
    raise PolicyLoadError(f"checkpoint={str(file)!r} holds {type(payload).__name__}"
                          f"{' of format ' + repr(fmt) if fmt else ''}, not a peg-torchrl policy: {expected}")


def _from_checkpoint(payload: dict, file: Path, deterministic: bool) -> LoadedPolicy:
    from peg_torchrl.envs import make_env

    config = payload["config"]
    algo = payload["state"]["algo"]
    state = algo.get("best_state") or algo.get("actor")  # BC exports its best weights
    if state is None:
        raise PolicyLoadError(f"checkpoint={str(file)!r} holds no actor weights")
    policy_cfg = dict(config["model"]["policy"])
    builder = policy_cfg.pop("_target_")
    policy_cfg.pop("_partial_", None)
    env_cfg = dict(config["env"])
    if not env_cfg.get("_target_", "").endswith("make_env"):
        raise PolicyLoadError(f"checkpoint={str(file)!r} was trained on env {env_cfg.get('_target_')!r}; "
                              "only checkpoints of the simulated env (env=sim) can be rebuilt: export "
                              "the policy (policy.pt) instead")
    kwargs = {k: env_cfg[k] for k in POLICY_ENV_KEYS if k in env_cfg}
    env = make_env(None, clearance_um=env_cfg.get("clearance_um"), task=env_cfg.get("task"), **kwargs)
    obs_spec, action_spec = unbatched_specs(env)
    actor_keys = ("observation", "action_history")
    shapes = {k: list(obs_spec[k].shape) for k in actor_keys if k in obs_spec.keys()}
    n_actions = int(action_spec.shape[-1])
    dt = env.base_env.config.episode.control_timestep_s
    env.close()
    return LoadedPolicy(
        actor=build_actor(builder, policy_cfg, shapes, n_actions, state, deterministic),
        source=str(file), kind="checkpoint", env=_env_settings(env_cfg, dt), input_shapes=shapes,
        builder=builder, kwargs=policy_cfg, n_actions=n_actions, iteration=payload.get("iteration"))
