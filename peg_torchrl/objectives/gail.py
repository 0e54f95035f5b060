"""``GAIL``: TorchRL's ``ClipPPOLoss`` for the generator, :class:`DiscriminatorLoss` for
the discriminator, the discriminator reward and GAE in one place, as two loss groups that
a trainer steps with their own optimisers at their own rates (the paper updates the
generator more often than the discriminator)."""

from __future__ import annotations

from typing import Optional

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from peg_torchrl.objectives.discriminator import DiscriminatorLoss
from peg_torchrl.objectives.ppo import PPO, PPO_LOSSES
from peg_torchrl.objectives.reward import REWARD_FORMS, DiscriminatorReward
from peg_torchrl.schema import signature_config


class GAIL(PPO):
    """Generative adversarial imitation learning (Ho & Ermon 2016) with a PPO generator.

    Args:
        actor: the policy, a ``ProbabilisticActor`` writing ``action`` and
            ``action_log_prob`` (e.g. :func:`peg_torchrl.modules.make_conv_actor`).
        critic: a ``ValueOperator`` writing ``state_value``.
        discriminator: a ``TensorDictModule`` writing the logit ``d_logit``.

    Keyword Args:
        gamma, lmbda: GAE discount and lambda (``gamma`` also discounts the absorbing state).
            ``lmbda`` is 0.5, not PPO's 0.95: the dense discriminator reward differs
            between actions by a few nats, and at 100 Hz a 0.95 lambda sums the reward
            noise of ~20 later sampled actions into each advantage (docs/results.md,
            "GAE lambda").
        clip_epsilon, entropy_coeff, critic_coeff, loss_critic_type, normalize_advantage:
            passed to ``ClipPPOLoss``.
        reward_form: ``"gail"``, ``"log_d"`` or ``"airl"`` (:mod:`peg_torchrl.objectives.reward`).
        absorbing: DAC absorbing-state handling (needs a discriminator with ``absorbing=True``;
            ``peg-train`` builds it so from this setting).
        gradient_penalty, label_smoothing, discriminator_batch_size: passed to
            :class:`DiscriminatorLoss` (``batch_size``: samples per side per iteration,
            ``None`` the smaller side).

    Parts: :attr:`generator` (``ClipPPOLoss``), :attr:`discriminator`
    (:class:`DiscriminatorLoss`), :attr:`reward` (:class:`DiscriminatorReward`),
    :attr:`advantage` (``GAE``). The loss groups are :attr:`GENERATOR_LOSSES` over
    :meth:`generator_parameters` and :attr:`DISCRIMINATOR_LOSSES` over
    :meth:`discriminator_parameters` (disjoint).

    Example (one GAIL iteration; ``rollout`` from a collector, ``expert`` demonstrations):
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Composite, OneHot, Unbounded
        >>> from peg_torchrl.modules import make_conv_actor, make_discriminator, make_value_operator
        >>> obs_spec = Composite(observation=Unbounded((16, 12)), action_history=Unbounded((4, 4)))
        >>> actor = make_conv_actor(obs_spec, OneHot(4))
        >>> gail = GAIL(actor, make_value_operator(obs_spec, OneHot(4)),
        ...             make_discriminator(obs_spec, OneHot(4)), gradient_penalty=1.0)
        >>> opt_g = torch.optim.Adam(gail.generator_parameters(), lr=3e-4)
        >>> opt_d = torch.optim.Adam(gail.discriminator_parameters(), lr=1e-3)
        >>> def fake_rollout(n):
        ...     td = actor(obs_spec.rand((n,)))
        ...     td["next"] = obs_spec.rand((n,)).update(reward=torch.zeros(n, 1),
        ...         done=torch.zeros(n, 1, dtype=torch.bool), terminated=torch.zeros(n, 1, dtype=torch.bool))
        ...     return td.detach()
        >>> rollout, expert = fake_rollout(64), fake_rollout(64)
        >>> for _ in range(5):  # discriminator iterations on balanced random batches
        ...     opt_d.zero_grad()
        ...     gail.discriminator_loss(expert, rollout)["loss_discriminator"].backward()
        ...     opt_d.step()
        >>> rollout = gail.relabel(rollout)  # discriminator reward, then GAE
        >>> for _ in range(4):  # generator epochs: the generator is stepped more often
        ...     opt_g.zero_grad()
        ...     gail.generator_loss(rollout)["loss_generator"].backward()
        ...     opt_g.step()
        >>> sorted(k for k in rollout.keys() if k in ("advantage", "value_target"))
        ['advantage', 'value_target']
    """

    GENERATOR_LOSSES = PPO_LOSSES
    DISCRIMINATOR_LOSSES = ("loss_discriminator",)

    def __init__(
        self,
        actor: TensorDictModule,
        critic: TensorDictModule,
        discriminator: TensorDictModule,
        *,
        gamma: float = 0.99,
        lmbda: float = 0.5,
        clip_epsilon: float = 0.2,
        entropy_coeff: float = 0.01,
        critic_coeff: float = 1.0,
        loss_critic_type: str = "smooth_l1",
        normalize_advantage: bool = True,
        reward_form: str = "airl",
        absorbing: bool = False,
        gradient_penalty: float = 0.0,
        label_smoothing: float = 0.0,
        discriminator_batch_size: Optional[int] = 256,
    ):
        super().__init__(actor, critic, gamma=gamma, lmbda=lmbda, clip_epsilon=clip_epsilon,
                         entropy_coeff=entropy_coeff, critic_coeff=critic_coeff,
                         loss_critic_type=loss_critic_type, normalize_advantage=normalize_advantage)
        self.discriminator = DiscriminatorLoss(discriminator, batch_size=discriminator_batch_size,
                                               gradient_penalty=gradient_penalty,
                                               label_smoothing=label_smoothing)
        self.reward = DiscriminatorReward(discriminator, form=reward_form, absorbing=absorbing, gamma=gamma)

    def discriminator_parameters(self) -> list[nn.Parameter]:
        """Parameters of the discriminator (the :class:`DiscriminatorLoss` group)."""
        return list(self.discriminator.parameters())

    def discriminator_loss(self, expert: TensorDictBase, policy: TensorDictBase) -> TensorDictBase:
        """:class:`DiscriminatorLoss` on ``expert`` and ``policy`` samples (any batch shapes)."""
        return self.discriminator(TensorDict({self.discriminator.tensor_keys.expert: expert,
                                              self.discriminator.tensor_keys.policy: policy}, batch_size=[]))

    @torch.no_grad()
    def relabel(self, rollout: TensorDictBase) -> TensorDictBase:
        """Write the discriminator reward (task reward kept as ``("next", "task_reward")``),
        then GAE's ``advantage`` and ``value_target``, into ``rollout`` ([..., time])."""
        return self.advantage(self.reward(rollout))


#: ``algo.loss`` of ``algo=gail``: :class:`GAIL` (call with actor, critic, discriminator).
GAILLossConfig = signature_config(
    GAIL, name="GAILLossConfig", path="peg_torchrl.objectives.GAIL", partial=True,
    exclude=("actor", "critic", "discriminator"),
    bounds={"gamma": dict(ge=0, lt=1), "lmbda": dict(ge=0, le=1), "reward_form": dict(choices=REWARD_FORMS),
            "gradient_penalty": dict(ge=0), "label_smoothing": dict(ge=0, lt=1),
            "discriminator_batch_size": dict(ge=1, integer=True, optional=True)})
