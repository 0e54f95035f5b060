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
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from peg_torchrl.objectives.discriminator import DiscriminatorLoss
from peg_torchrl.objectives.reward import DiscriminatorReward

#: The ``ClipPPOLoss`` terms a PPO (generator) step minimises, summed in this order.
PPO_LOSSES = ("loss_objective", "loss_critic", "loss_entropy")


def total_ppo_loss(out: TensorDictBase) -> torch.Tensor:
    """The sum of the :data:`PPO_LOSSES` terms of a ``ClipPPOLoss`` output (those it has):
    what a PPO step, or GAIL's generator step, backpropagates."""
    return sum(out.get(k) for k in PPO_LOSSES if k in out.keys())


class GAIL(nn.Module):
    """Generative adversarial imitation learning (Ho & Ermon 2016) with a PPO generator.

    Args:
        actor: the policy, a ``ProbabilisticActor`` writing ``action`` and
            ``action_log_prob`` (e.g. :func:`peg_torchrl.modules.make_conv_actor`).
        critic: a ``ValueOperator`` writing ``state_value``.
        discriminator: a ``TensorDictModule`` writing the logit ``d_logit``.

    Keyword Args:
        gamma, lmbda: GAE discount and lambda (``gamma`` also discounts the absorbing state).
            ``peg-train`` uses ``lmbda=0.5`` on the peg task (``algo.loss.lmbda``): the
            dense discriminator reward separates actions better with a short lambda at
            100 Hz (docs/results.md).
        clip_epsilon, entropy_coeff, critic_coeff, loss_critic_type, normalize_advantage:
            passed to ``ClipPPOLoss``.
        reward_form: ``"gail"``, ``"log_d"`` or ``"airl"`` (:mod:`peg_torchrl.objectives.reward`).
        absorbing: DAC absorbing-state handling (needs a discriminator with ``absorbing=True``).
        gradient_penalty, label_smoothing, discriminator_batch_size: passed to
            :class:`DiscriminatorLoss` (``batch_size``).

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
        lmbda: float = 0.95,
        clip_epsilon: float = 0.2,
        entropy_coeff: float = 0.01,
        critic_coeff: float = 1.0,
        loss_critic_type: str = "smooth_l1",
        normalize_advantage: bool = True,
        reward_form: str = "airl",
        absorbing: bool = False,
        gradient_penalty: float = 0.0,
        label_smoothing: float = 0.0,
        discriminator_batch_size: Optional[int] = None,
    ):
        super().__init__()
        self.generator = ClipPPOLoss(actor, critic, clip_epsilon=clip_epsilon, entropy_coeff=entropy_coeff,
                                     critic_coeff=critic_coeff, loss_critic_type=loss_critic_type,
                                     normalize_advantage=normalize_advantage)
        self.advantage = GAE(gamma=gamma, lmbda=lmbda, value_network=critic)
        self.discriminator = DiscriminatorLoss(discriminator, batch_size=discriminator_batch_size,
                                               gradient_penalty=gradient_penalty,
                                               label_smoothing=label_smoothing)
        self.reward = DiscriminatorReward(discriminator, form=reward_form, absorbing=absorbing, gamma=gamma)

    def generator_parameters(self) -> list[nn.Parameter]:
        """Parameters of the actor and the critic (the ``ClipPPOLoss`` group)."""
        return list(self.generator.parameters())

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

    def generator_loss(self, batch: TensorDictBase) -> TensorDictBase:
        """``ClipPPOLoss`` outputs on a relabelled batch, plus ``loss_generator``, their sum
        (:func:`total_ppo_loss`)."""
        out = self.generator(batch)
        out.set("loss_generator", total_ppo_loss(out))
        return out
