"""``GAILTrainer``: the paper's GAIL schedule on top of :class:`PPOTrainer`'s episode loop."""

from __future__ import annotations

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase

from peg_torchrl.objectives import DiscreteBCLoss
from peg_torchrl.trainers.bc import bc_epoch
from peg_torchrl.trainers.common import flatten_valid
from peg_torchrl.trainers.ppo import PPOTrainer, mean_metrics

DISC_LOG_KEYS = ("loss_discriminator", "bce", "gradient_penalty", "expert_accuracy", "policy_accuracy",
                 "d_expert", "d_policy")


class GAILTrainer(PPOTrainer):
    """GAIL as the paper runs it. One iteration (one episode by default):

    1. roll out ``episodes_per_iter`` episodes of the current policy;
    2. train the discriminator ``discriminator_iters`` (K) times, each on a balanced random
       batch of expert and policy transitions (``loss.discriminator_batch_size`` per side);
       the policy side is this rollout, or the last ``policy_buffer`` transitions;
    3. replace the task reward by the discriminator reward (``loss.reward_form``; the task
       reward is kept as ``("next", "task_reward")``), then GAE;
    4. ``ppo_epochs`` PPO passes over the rollout in minibatches.

    ``bc_warm_start_epochs`` > 0 first trains the policy by BC on the demos.

    Args:
        cfg: the ``algo`` config (:class:`~peg_torchrl.conf_schema.GAILAlgoConfig`).
        env, nets (``actor``, ``critic``, ``discriminator``), control_timestep_s, seed: as
            :class:`PPOTrainer`.
        demos: the windowed expert transitions ``[N]``.
    """

    name = "gail"

    def __init__(self, cfg: DictConfig, env: EnvBase, nets: dict, control_timestep_s: float, seed: int,
                 demos: TensorDictBase):
        self.discriminator = nets["discriminator"]
        self.expert = demos
        super().__init__(cfg, env, nets, control_timestep_s, seed)
        self.disc_keys = [*self.discriminator.in_keys, ("next", "terminated")]
        self.expert_d = self._disc_data(demos)
        self.policy_buffer = None
        if cfg.policy_buffer > 0:
            self.policy_buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.policy_buffer))
        self.warm_started = cfg.bc_warm_start_epochs == 0

    def _build_losses(self) -> None:
        from hydra.utils import instantiate

        self.gail = self.ppo = instantiate(self.cfg.loss)(self.actor, self.critic, self.discriminator)
        self.optim = torch.optim.Adam(self.gail.generator_parameters(), lr=self.cfg.lr)
        self.optim_d = torch.optim.Adam(self.gail.discriminator_parameters(), lr=self.cfg.discriminator_lr)

    def warm_start(self) -> dict:
        """BC epochs on the demos (once, before the first episode)."""
        loss = DiscreteBCLoss(self.actor)
        optim = torch.optim.Adam(self.actor.parameters(), lr=self.cfg.bc_lr)
        rows = [bc_epoch(loss, optim, self.expert, self.cfg.bc_batch_size)
                for _ in range(self.cfg.bc_warm_start_epochs)]
        self.warm_started = True
        return {"warm_start_" + k: v for k, v in rows[-1].items()}

    def _disc_data(self, steps: TensorDictBase) -> TensorDictBase:
        """What the discriminator reads, with the action as a float one-hot."""
        data = steps.select(*self.disc_keys, strict=False).clone()
        data.set("action", data.get("action").to(torch.get_default_dtype()))
        return data

    def pre_update(self, rollout: TensorDictBase) -> dict:
        """K discriminator iterations on balanced random expert/policy batches."""
        policy = self._disc_data(flatten_valid(rollout))
        if self.policy_buffer is not None:
            self.policy_buffer.extend(policy)
            policy = self.policy_buffer[:]
        rows = []
        for _ in range(self.cfg.discriminator_iters):
            out = self.gail.discriminator_loss(self.expert_d, policy)
            self.optim_d.zero_grad()
            out["loss_discriminator"].backward()
            self.optim_d.step()
            rows.append({k: float(out[k].detach()) for k in DISC_LOG_KEYS if k in out.keys()})
        return mean_metrics(rows)

    def iteration(self, iteration: int) -> dict:
        extra = self.warm_start() if not self.warm_started else {}
        metrics = super().iteration(iteration)
        metrics["generator_reward"] = metrics["train_return"]
        return {**extra, **metrics}

    def state_dict(self) -> dict:
        state = super().state_dict()
        buffer = self.policy_buffer.state_dict() if self.policy_buffer is not None else None
        state.update(discriminator=self.discriminator.state_dict(), optim_d=self.optim_d.state_dict(),
                     warm_started=self.warm_started, policy_buffer=buffer)
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.discriminator.load_state_dict(state["discriminator"])
        self.optim_d.load_state_dict(state["optim_d"])
        self.warm_started = state["warm_started"]
        if self.policy_buffer is not None and state["policy_buffer"] is not None:
            self.policy_buffer.load_state_dict(state["policy_buffer"])
