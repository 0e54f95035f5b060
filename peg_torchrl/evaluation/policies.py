"""The policy to evaluate: a trained one (:func:`load_eval_policy`, from
:mod:`peg_torchrl.artifacts.loading`: an exported ``policy.pt``, a ``peg-train`` run dir or
a checkpoint file) or a baseline (:func:`make_policy`); and the check that an eval env
gives the observations the policy was trained on."""

from __future__ import annotations

from typing import Optional

import torch
from tensordict.nn import TensorDictModuleBase

from peg_torchrl.artifacts.loading import (
    POLICY_ENV_KEYS,
    LoadedPolicy,
    PolicyLoadError,
    build_actor,
    load_eval_policy,
)
from peg_torchrl.envs.specs import unbatched_specs


class PolicyEnvMismatchError(ValueError):
    """The eval env's observations are not those the policy was trained on."""


def check_policy_env(policy: LoadedPolicy, env, env_settings: Optional[dict] = None) -> None:
    """Raise :class:`PolicyEnvMismatchError` when ``env`` (its unbatched observation spec and
    the ``env_settings`` it was built with: window, eps, history, obs_keys) does not give the
    inputs ``policy`` was trained on. One message names every difference and the override
    that fixes it."""
    problems = []
    obs_spec, action_spec = unbatched_specs(env)
    for key, shape in policy.input_shapes.items():
        if key not in obs_spec.keys():
            problems.append(f"{key}: the policy reads it, the env has no such entry")
        elif list(obs_spec[key].shape) != list(shape):
            problems.append(f"{key}: the policy expects shape {list(shape)}, the env gives "
                            f"{list(obs_spec[key].shape)}")
    if action_spec.shape[-1] != policy.n_actions:
        problems.append(f"action: the policy has {policy.n_actions} actions, the env "
                        f"{action_spec.shape[-1]}")
    for key in POLICY_ENV_KEYS:
        trained = policy.env.get(key)
        given = (env_settings or {}).get(key)
        if trained is None or given is None:
            continue
        same = (list(trained) == list(given)) if key == "obs_keys" else float(trained) == float(given)
        if not same:
            problems.append(f"env.{key}: the policy was trained with {trained!r}, "
                            f"the eval env uses {given!r}")
    if problems:
        fixes = " ".join(f"env.{k}={_override(policy.env[k])}" for k in POLICY_ENV_KEYS
                         if policy.env.get(k) is not None)
        raise PolicyEnvMismatchError(
            f"the eval env's observations do not match the policy {policy.source}: " + "; ".join(problems)
            + (f". Evaluate with the policy's settings: {fixes}" if fixes else ""))


def _override(value) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(str(v) for v in value) + "]"
    return str(value)


# --- baseline policies ------------------------------------------------------------------------

#: The baseline policies of ``peg-eval policy=...``.
BASELINES = ("scripted", "push", "random")


class ConstantActionPolicy(TensorDictModuleBase):
    """Always the same discrete action (``PegAction.PUSH``: the plain-push baseline)."""

    def __init__(self, action_spec, action: int):
        super().__init__()
        self.in_keys, self.out_keys = [], ["action"]
        self.spec, self.action = action_spec, int(action)

    def forward(self, tensordict):
        value = torch.zeros(self.spec.shape, dtype=self.spec.dtype)
        value[..., self.action] = 1
        return tensordict.set("action", value)


def make_policy(name: str, env, expert_cfg=None, seed: int = 0):
    """A TensorDict policy by name: the scripted expert, plain push, or uniform random."""
    from hydra.utils import instantiate
    from torchrl.envs.utils import RandomPolicy

    from peg_torchrl.envs import ScriptedExpert
    from peg_torchrl.envs.actions import PegAction

    if name == "scripted":
        if expert_cfg is None:
            return ScriptedExpert(seed=seed).as_module()
        return instantiate(expert_cfg, seed=seed).as_module()
    if name == "push":
        return ConstantActionPolicy(env.action_spec, PegAction.PUSH)
    if name == "random":
        torch.manual_seed(seed)
        return RandomPolicy(env.action_spec)
    raise ValueError(f"policy={name!r} is invalid: expected one of {BASELINES}")


__all__ = ["BASELINES", "POLICY_ENV_KEYS", "ConstantActionPolicy", "LoadedPolicy", "PolicyEnvMismatchError",
           "PolicyLoadError", "build_actor", "check_policy_env", "load_eval_policy", "make_policy"]
