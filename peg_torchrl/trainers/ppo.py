"""``PPOTrainer``: on-policy PPO on the task reward (``algo=ppo``), and the episode loop
that :class:`~peg_torchrl.trainers.gail.GAILTrainer` extends with a discriminator."""

from __future__ import annotations

import math

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.data import TensorDictReplayBuffer, TensorStorage
from torchrl.data.replay_buffers import ImmutableDatasetWriter, SamplerWithoutReplacement
from torchrl.envs import EnvBase

from peg_torchrl.trainers.common import episode_seed, episode_stats, flatten_valid, rollout_episodes

PPO_LOG_KEYS = ("loss_objective", "loss_critic", "loss_entropy", "entropy", "clip_fraction", "kl_approx")


def mean_metrics(rows: list[dict]) -> dict:
    """Key-wise mean of a list of metric dicts."""
    keys = rows[0].keys() if rows else []
    return {k: sum(r[k] for r in rows) / len(rows) for k in keys}


class PPOTrainer:
    """PPO on the task reward. One iteration: roll out ``episodes_per_iter`` whole episodes
    (``env`` holds that many simulations), GAE on ``[B, T]``, then ``ppo_epochs`` passes
    over the valid steps in minibatches (``SamplerWithoutReplacement``).

    Args:
        cfg: the ``algo`` config (:class:`~peg_torchrl.conf_schema.PPOAlgoConfig`).
        env: the training env (batch ``[episodes_per_iter]``).
        nets: ``actor`` and ``critic``.
        control_timestep_s: s per env step (insertion times).
        seed: the run's seed (episode ``i`` runs on env seed ``episode_seed(seed, i)``).
    """

    name = "ppo"

    def __init__(self, cfg: DictConfig, env: EnvBase, nets: dict, control_timestep_s: float, seed: int):
        self.cfg, self.env, self.dt, self.seed = cfg, env, control_timestep_s, seed
        self.actor, self.critic = nets["actor"], nets["critic"]
        self.n_iterations = math.ceil(cfg.episodes / cfg.episodes_per_iter)
        self.done = False
        self._build_losses()
        keys = set(self.actor.in_keys) | set(self.critic.in_keys)
        self.keys = [*keys, "action", "action_log_prob", "logits", "step_count",
                     *[("next", k) for k in keys],
                     ("next", "reward"), ("next", "done"), ("next", "terminated"), ("next", "truncated")]

    def _build_losses(self) -> None:
        from hydra.utils import instantiate

        self.ppo = instantiate(self.cfg.loss)(self.actor, self.critic)  # objectives.PPO
        self.optim = torch.optim.Adam(self.ppo.generator_parameters(), lr=self.cfg.lr)

    # --- one iteration ----------------------------------------------------------------------
    def collect(self, iteration: int) -> TensorDictBase:
        """Whole episodes ``[B, T]`` of the current policy; env seeded per iteration."""
        return rollout_episodes(self.env, self.actor, episode_seed(self.seed, iteration), self.keys)

    def pre_update(self, rollout: TensorDictBase) -> dict:
        """Hook before the rewards are set (GAIL trains its discriminator here)."""
        return {}

    def relabel(self, rollout: TensorDictBase) -> TensorDictBase:
        """Rewards and GAE (advantage, value target) on ``[B, T]``."""
        return self.ppo.relabel(rollout)

    def ppo_update(self, batch: TensorDictBase) -> dict:
        """``ppo_epochs`` passes over ``batch`` ``[N]`` in minibatches; mean losses."""
        params = self.ppo.generator_parameters()
        n = batch.batch_size[0]
        rb = TensorDictReplayBuffer(storage=TensorStorage(batch.clone()), sampler=SamplerWithoutReplacement(),
                                    writer=ImmutableDatasetWriter(),
                                    batch_size=min(self.cfg.minibatch_size, n))
        per_epoch = math.ceil(n / rb._batch_size)
        rows = []
        for _ in range(self.cfg.ppo_epochs * per_epoch):
            out = self.ppo.generator_loss(rb.sample())
            total = out.get("loss_generator")
            self.optim.zero_grad()
            total.backward()
            torch.nn.utils.clip_grad_norm_(params, self.cfg.max_grad_norm)
            self.optim.step()
            rows.append({k: float(out.get(k).detach().mean()) for k in PPO_LOG_KEYS if k in out.keys()})
        return mean_metrics(rows)

    def iteration(self, iteration: int) -> dict:
        """Collect, (discriminator), rewards + GAE, PPO epochs. Returns the metrics, with
        ``episodes``: success and insertion time (s) of each training episode."""
        if self.cfg.anneal_lr:  # linear to 0 over the run, from the iteration (resume-safe)
            for group in self.optim.param_groups:
                group["lr"] = self.cfg.lr * (1.0 - iteration / self.n_iterations)
        rollout = self.collect(iteration)
        episodes = episode_stats(rollout, self.dt)
        metrics = self.pre_update(rollout)
        rollout = self.relabel(rollout)
        mask = rollout.get(("collector", "mask"))
        returns = (rollout.get(("next", "reward")).squeeze(-1) * mask).sum(-1)
        metrics["train_return"] = float(returns.mean())  # of the reward PPO optimises
        metrics["task_return"] = sum(e["task_return"] for e in episodes) / len(episodes)
        metrics.update(self.ppo_update(flatten_valid(rollout)))
        metrics["lr"] = self.optim.param_groups[0]["lr"]
        metrics["episodes"] = episodes
        return metrics

    # --- checkpoint state ---------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "optim": self.optim.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.optim.load_state_dict(state["optim"])
