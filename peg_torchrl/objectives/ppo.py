"""``PPO``: TorchRL's ``ClipPPOLoss`` and ``GAE`` in one module with the summed loss a PPO
step minimises — the RL baseline on the task reward, and the generator part of
:class:`~peg_torchrl.objectives.GAIL`."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from peg_torchrl.schema import signature_config

#: The ``ClipPPOLoss`` terms a PPO (generator) step minimises, summed in this order.
PPO_LOSSES = ("loss_objective", "loss_critic", "loss_entropy")


def total_ppo_loss(out: TensorDictBase) -> torch.Tensor:
    """The sum of the :data:`PPO_LOSSES` terms of a ``ClipPPOLoss`` output (those it has):
    what a PPO step, or GAIL's generator step, backpropagates."""
    return sum(out.get(k) for k in PPO_LOSSES if k in out.keys())


class PPO(nn.Module):
    """Clipped PPO (Schulman et al. 2017) with GAE advantages.

    Args:
        actor: the policy, a ``ProbabilisticActor`` writing ``action`` and
            ``action_log_prob``.
        critic: a ``ValueOperator`` writing ``state_value``.

    Keyword Args:
        gamma, lmbda: GAE discount and lambda.
        clip_epsilon, entropy_coeff, critic_coeff, loss_critic_type, normalize_advantage:
            passed to ``ClipPPOLoss``.

    Parts: :attr:`generator` (``ClipPPOLoss``) over :meth:`generator_parameters`,
    :attr:`advantage` (``GAE``).

    Example:
        >>> import torch
        >>> from torchrl.data import Composite, OneHot, Unbounded
        >>> from peg_torchrl.modules import make_conv_actor, make_value_operator
        >>> obs_spec = Composite(observation=Unbounded((16, 12)), action_history=Unbounded((4, 4)))
        >>> actor = make_conv_actor(obs_spec, OneHot(4))
        >>> ppo = PPO(actor, make_value_operator(obs_spec, OneHot(4)))
        >>> td = actor(obs_spec.rand((32,)))
        >>> td["next"] = obs_spec.rand((32,)).update(reward=torch.randn(32, 1),
        ...     done=torch.zeros(32, 1, dtype=torch.bool), terminated=torch.zeros(32, 1, dtype=torch.bool))
        >>> td = ppo.relabel(td.detach())
        >>> ppo.generator_loss(td)["loss_generator"].backward()
    """

    def __init__(
        self,
        actor: TensorDictModule,
        critic: TensorDictModule,
        *,
        gamma: float = 0.99,
        lmbda: float = 0.95,
        clip_epsilon: float = 0.2,
        entropy_coeff: float = 0.01,
        critic_coeff: float = 1.0,
        loss_critic_type: str = "smooth_l1",
        normalize_advantage: bool = True,
    ):
        super().__init__()
        self.generator = ClipPPOLoss(actor, critic, clip_epsilon=clip_epsilon, entropy_coeff=entropy_coeff,
                                     critic_coeff=critic_coeff, loss_critic_type=loss_critic_type,
                                     normalize_advantage=normalize_advantage)
        self.advantage = GAE(gamma=gamma, lmbda=lmbda, value_network=critic)

    def generator_parameters(self) -> list[nn.Parameter]:
        """Parameters of the actor and the critic (the ``ClipPPOLoss`` group)."""
        return list(self.generator.parameters())

    @torch.no_grad()
    def relabel(self, rollout: TensorDictBase) -> TensorDictBase:
        """GAE's ``advantage`` and ``value_target`` written into ``rollout`` ([..., time])."""
        return self.advantage(rollout)

    def generator_loss(self, batch: TensorDictBase) -> TensorDictBase:
        """``ClipPPOLoss`` outputs on a relabelled batch, plus ``loss_generator``, their sum
        (:func:`total_ppo_loss`)."""
        out = self.generator(batch)
        out.set("loss_generator", total_ppo_loss(out))
        return out


#: ``algo.loss`` of ``algo=ppo``: :class:`PPO` (call with actor and critic).
PPOLossConfig = signature_config(PPO, name="PPOLossConfig", path="peg_torchrl.objectives.PPO", partial=True,
                                 exclude=("actor", "critic"),
                                 bounds={"gamma": dict(ge=0, lt=1), "lmbda": dict(ge=0, le=1)})
