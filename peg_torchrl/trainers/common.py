"""Shared pieces of the trainers: config validation, seeding and RNG states, building the
env and the networks from a config, rollouts of whole episodes, evaluation."""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Optional

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, ExplorationType, ParallelEnv, set_exploration_type

from peg_torchrl.bounds import require
from peg_torchrl.config_checks import ConfigError, check_train
from peg_torchrl.envs.specs import unbatched_specs
from peg_torchrl.evaluation import EpisodeResult, Summary
from peg_torchrl.evaluation.metrics import evaluate_policy
from peg_torchrl.trainers.configs import ALGO_SCHEMAS, ALGOS, LOGGER_SCHEMAS, LOGGERS


def validate_config(cfg: DictConfig) -> None:
    """Check the values a schema's types cannot: unknown keys, the bounds declared on every
    field (:mod:`peg_torchrl.trainers.configs`, the losses' and the env's schemas), the
    task's cross-field rules and ``env.workers``; raise one :class:`ConfigError` naming the
    setting. Called before anything is built or trained (``peg-train`` also calls it
    before importing torch: :func:`peg_torchrl.config_checks.check_train`)."""
    require(cfg.algo.name in ALGO_SCHEMAS, "algo.name", cfg.algo.name, f"one of {ALGOS}", ConfigError)
    logger = LOGGER_SCHEMAS.get(cfg.logger.backend)
    require(logger is not None, "logger.backend", cfg.logger.backend, f"one of {LOGGERS}", ConfigError)
    check_train(cfg, ConfigError)


# --- seeds and RNG states ------------------------------------------------------------------


def seed_everything(seed: int) -> None:
    """Seed python's, numpy's and torch's global generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def rng_state() -> dict:
    """The global RNG states (python, numpy, torch), for a checkpoint: tensors and plain
    values only (numpy's key array as a tensor), so that it loads with
    ``torch.load(weights_only=True)``."""
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {"python": random.getstate(), "torch": torch.get_rng_state(),
            "numpy": {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "cached_gaussian": float(cached)}}


def set_rng_state(state: dict) -> None:
    random.setstate(_python_state(state["python"]))
    n = state["numpy"]
    np.random.set_state((n["name"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    torch.set_rng_state(state["torch"])


def _python_state(state):
    """``random.setstate`` wants tuples; a safe load may give lists."""
    version, internal, gauss = state
    return int(version), tuple(int(x) for x in internal), gauss


def episode_seed(seed: int, episode: int) -> int:
    """Seed of the env for training episode ``episode`` of run ``seed``: env starts and
    wiggle noise depend on (seed, episode) only, so a resumed run sees the same episodes."""
    return int(np.random.SeedSequence([seed, 7, episode]).generate_state(1)[0])


# --- env and networks ----------------------------------------------------------------------


def env_kwargs(cfg: DictConfig) -> dict:
    """``cfg.env`` as keyword arguments of its ``_target_`` (plain containers)."""
    kwargs = OmegaConf.to_container(cfg.env, resolve=True)
    kwargs.pop("_target_")
    return kwargs


def build_env(cfg: DictConfig, seed: Optional[int] = None, num_envs: Optional[int] = None,
              parallel: bool = False) -> EnvBase:
    """The env of ``cfg.env`` with ``num_envs`` simulations: one process stepping a batch
    (``parallel=False``) or a TorchRL ``ParallelEnv`` of ``num_envs`` worker processes."""
    from hydra.utils import get_method

    kwargs = env_kwargs(cfg)
    target = get_method(cfg.env._target_)
    if parallel and num_envs and num_envs > 1:
        kwargs["num_envs"] = None
        if "workers" in kwargs:
            kwargs["workers"] = 1
        return ParallelEnv(num_envs, _EnvFactory(target, kwargs, seed), mp_start_method="spawn")
    kwargs["num_envs"] = num_envs
    if isinstance(kwargs.get("workers"), int):  # env.workers is checked against the largest batch
        kwargs["workers"] = min(kwargs["workers"], num_envs or 1)
    return target(seed, **kwargs)


class _EnvFactory:
    """A picklable env constructor for ``ParallelEnv`` workers."""

    def __init__(self, target: Callable, kwargs: dict, seed: Optional[int]):
        self._target, self._env_kwargs, self._seed = target, kwargs, seed

    def __call__(self):
        torch.set_num_threads(1)
        return self._target(self._seed, **self._env_kwargs)


def task_config(env: EnvBase):
    """The :class:`~peg_torchrl.envs.config.TaskConfig` of an env from ``make_env`` (not a
    ``ParallelEnv``: its simulations live in the workers)."""
    return env.base_env.config


def policy_kwargs(cfg: DictConfig) -> tuple[str, dict]:
    """``(builder path, keyword arguments)`` of ``cfg.model.policy``."""
    kwargs = OmegaConf.to_container(cfg.model.policy, resolve=True)
    target = kwargs.pop("_target_")
    kwargs.pop("_partial_", None)
    return target, kwargs


def build_networks(cfg: DictConfig, env: EnvBase) -> dict:
    """Actor, critic and (for GAIL) discriminator from ``cfg.model`` / ``cfg.discriminator``
    over the env's specs (unbatched)."""
    from hydra.utils import instantiate

    obs_spec, action_spec = unbatched_specs(env)
    nets = {"actor": instantiate(cfg.model.policy)(obs_spec, action_spec)}
    if cfg.algo.name in ("gail", "ppo"):
        nets["critic"] = instantiate(cfg.model.value)(obs_spec, action_spec)
    if cfg.algo.name == "gail":
        nets["discriminator"] = instantiate(cfg.discriminator)(obs_spec, action_spec,
                                                                absorbing=cfg.algo.loss.absorbing)
    return nets


# --- rollouts and evaluation -----------------------------------------------------------------


def rollout_episodes(env: EnvBase, policy: TensorDictModuleBase, seed: int,
                     keys: Optional[list] = None, max_steps: int = 10**7) -> TensorDictBase:
    """One whole episode per simulation of ``env`` (reseeded with ``seed`` first), sampled
    from ``policy``: a tensordict ``[B, T]`` (``T`` the longest episode) with a ``("collector",
    "mask")`` entry that is true on the steps of each simulation's first episode.

    TorchRL's ``env.rollout(..., break_when_all_done=True)``: a simulation whose episode
    has ended is no longer stepped (partial steps; its entries repeat its last step, masked
    out), and the rollout stops when every simulation is done. ``keys``: entries to keep
    (root and ``"next"``), all when ``None``. ``max_steps`` only guards against an env that
    never ends (the task truncates at its time limit).
    """
    env.set_seed(seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        rollout = env.rollout(max_steps, policy, auto_reset=True, break_when_any_done=False,
                              break_when_all_done=True, auto_cast_to_device=False)
    if len(rollout.batch_size) == 1:  # an unbatched env: [T]
        rollout = rollout.unsqueeze(0)
    if keys is not None:
        rollout = rollout.select(*keys, strict=False)
    done = rollout.get(("next", "done")).reshape(*rollout.batch_size).long()
    # step t belongs to the first episode when no earlier step was done
    rollout.set(("collector", "mask"), (done.cumsum(-1) - done) == 0)
    return rollout


def flatten_valid(rollout: TensorDictBase) -> TensorDictBase:
    """The masked steps of a ``[B, T]`` rollout as one batch ``[N]``."""
    return rollout[rollout.get(("collector", "mask"))]


def episode_stats(rollout: TensorDictBase, control_timestep_s: float) -> list[dict]:
    """Per simulation of a ``[B, T]`` rollout: success, insertion time (s; the episode length
    when it failed) and task return."""
    mask = rollout.get(("collector", "mask"))
    reward_key = ("next", "task_reward")
    if reward_key not in rollout.keys(True):
        reward_key = ("next", "reward")
    out = []
    for b in range(mask.shape[0]):
        ep = rollout[b][mask[b]]
        out.append({"success": bool(ep.get(("next", "terminated"))[-1]),
                    "insertion_time_s": ep.batch_size[0] * control_timestep_s,
                    "task_return": float(ep.get(reward_key).sum())})
    return out


def evaluate(env: EnvBase, actor: TensorDictModuleBase, n_episodes: int, seed: int,
             deterministic: bool = False,
             progress: Optional[Callable[[EpisodeResult], None]] = None) -> Summary:
    """``n_episodes`` episodes of ``actor`` on fixed starts, as ``peg-eval`` runs them
    (:func:`~peg_torchrl.evaluation.metrics.evaluate_policy`): episode ``j`` on the start
    and wiggle torques of an env seeded ``seed + j``, the same for every policy and run, a
    batched simulated env running ``num_envs`` of them at once; actions sampled from a
    generator seeded ``seed`` (forked: the caller's RNG stream is untouched), or the most
    likely action with ``deterministic``."""
    kind = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with set_exploration_type(kind):
        return evaluate_policy(env, actor, n_episodes, seed, progress=progress)[0]
