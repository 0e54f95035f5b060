r"""The discriminator as a reward: :func:`reward_from_logit` and :class:`DiscriminatorReward`.

With :math:`D = \sigma(l)` the discriminator's probability that a pair is the expert's:

``"gail"``: :math:`-\log(1 - D) = \mathrm{softplus}(l) > 0`
    The original GAIL generator reward (Ho & Ermon 2016). Always positive: every step
    alive earns reward, a *survival bonus*. The peg task ends the episode on success, so
    this form pays the policy to stay in the episode, i.e. not to insert.
``"log_d"``: :math:`\log D = -\mathrm{softplus}(-l) < 0`
    Always negative: a per-step cost, so it pays the policy to end the episode; here
    that is success (the only termination), but on a task that also terminates on
    failure it rewards failing fast.
``"airl"``: :math:`\log D - \log(1 - D) = l`
    The logit (AIRL, Fu et al. 2018; the estimate of :math:`\log \pi_E / \pi`), of either
    sign: no built-in bias towards ending or prolonging episodes. The default.

The absorbing-state option (DAC, Kostrikov et al. 2019) removes the survival/termination
bias instead of picking a sign: a termination leads to a virtual absorbing state that
loops forever with reward :math:`r_a = r(s_a)` scored by the discriminator, so a
terminating transition's reward gains :math:`\gamma\, r_a / (1 - \gamma)`, the discounted
value of staying there (GAE masks the bootstrap at ``terminated``, so adding it to the
reward is exact).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey

from peg_torchrl.modules.common import MissingKeyError
from peg_torchrl.schema import signature_config

REWARD_FORMS = ("gail", "log_d", "airl")


def reward_from_logit(logit: torch.Tensor, form: str = "airl") -> torch.Tensor:
    """The reward of ``form`` (see the module docstring) from discriminator logits,
    computed stably on logits (no ``log`` of a saturated sigmoid).

    Example:
        >>> import torch
        >>> reward_from_logit(torch.tensor([0.0]), "gail")  # -log(1 - 0.5)
        tensor([0.6931])
    """
    if form == "gail":
        return F.softplus(logit)
    if form == "log_d":
        return -F.softplus(-logit)
    if form == "airl":
        return logit
    raise ValueError(f"form={form!r} is invalid: expected one of {REWARD_FORMS}")


class DiscriminatorReward(TensorDictModuleBase):
    """Writes the discriminator reward of each transition into ``reward_key`` and keeps
    the task reward under ``task_reward_key``.

    Args:
        discriminator: a ``TensorDictModule`` writing the logit ``[*B, 1]`` at its single
            out key, e.g. from :func:`peg_torchrl.modules.make_discriminator`.

    Keyword Args:
        form: ``"gail"``, ``"log_d"`` or ``"airl"`` (see the module docstring).
        absorbing: add the absorbing-state value at terminations (DAC); needs a
            discriminator that reads ``absorbing_key``.
        gamma: discount of the absorbing-state value (use the one GAE uses).
        reward_key: where the reward is written. Defaults to ``("next", "reward")``.
        task_reward_key: where the task reward is kept. Defaults to ``("next", "task_reward")``.
            Copied only when absent, so relabelling twice keeps the task reward.
        terminated_key: termination flags. Defaults to ``("next", "terminated")``.
        absorbing_key: the discriminator's absorbing-state indicator input.

    Reads the discriminator's inputs at the transition's root (``observation`` and
    ``action`` of step t), ``reward_key`` and, with ``absorbing``, ``terminated_key``.
    The reward is computed without gradient. Works on any batch shape.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Composite, OneHot, Unbounded
        >>> from peg_torchrl.modules import make_discriminator
        >>> disc = make_discriminator(Composite(observation=Unbounded((16, 12))), OneHot(4))
        >>> rollout = TensorDict({"observation": torch.randn(10, 16, 12), "action": torch.eye(4)[[0] * 10],
        ...                       ("next", "reward"): torch.ones(10, 1)}, batch_size=[10])
        >>> rollout = DiscriminatorReward(disc, form="gail")(rollout)
        >>> bool((rollout["next", "reward"] > 0).all()), rollout["next", "task_reward"].sum().item()
        (True, 10.0)
    """

    def __init__(
        self,
        discriminator: TensorDictModule,
        *,
        form: str = "airl",
        absorbing: bool = False,
        gamma: float = 0.99,
        reward_key: NestedKey = ("next", "reward"),
        task_reward_key: NestedKey = ("next", "task_reward"),
        terminated_key: NestedKey = ("next", "terminated"),
        absorbing_key: NestedKey = "absorbing",
    ):
        if form not in REWARD_FORMS:
            raise ValueError(f"form={form!r} is invalid: expected one of {REWARD_FORMS}")
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma={gamma!r} is invalid: expected in [0, 1)")
        if len(discriminator.out_keys) != 1:
            raise ValueError(f"the discriminator writes {discriminator.out_keys}: expected a single "
                             "logit key")
        reads_absorbing = absorbing_key in discriminator.in_keys
        if absorbing and not reads_absorbing:
            raise ValueError(f"absorbing=True needs a discriminator that reads {absorbing_key!r} "
                             f"(make_discriminator(..., absorbing=True)); it reads {discriminator.in_keys}")
        super().__init__()
        self.discriminator = discriminator
        self.form, self.absorbing, self.gamma = form, bool(absorbing), float(gamma)
        self.reward_key, self.task_reward_key = reward_key, task_reward_key
        self.terminated_key, self.absorbing_key = terminated_key, absorbing_key
        self._reads_absorbing = reads_absorbing
        data_keys = [k for k in discriminator.in_keys if k != absorbing_key]
        self.in_keys = data_keys + [reward_key] + ([terminated_key] if self.absorbing else [])
        self.out_keys = [reward_key, task_reward_key]

    def logits(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Discriminator logits ``[*B, 1]`` of the transitions (indicator 0 if it reads one)."""
        keys = [k for k in self.discriminator.in_keys if k != self.absorbing_key]
        td = tensordict.select(*keys)
        if self._reads_absorbing:
            ref = td.get(keys[0])
            td.set(self.absorbing_key, torch.zeros(*tensordict.batch_size, 1, dtype=torch.get_default_dtype(),
                                                   device=ref.device))
        return self.discriminator(td).get(self.discriminator.out_keys[0])

    def absorbing_reward(self, like: TensorDictBase) -> torch.Tensor:
        """``r(s_a)``: the reward of the absorbing state (zero inputs, indicator 1), ``[1]``."""
        keys = [k for k in self.discriminator.in_keys if k != self.absorbing_key]
        one = like.reshape(-1)[:1].select(*keys)
        td = TensorDict({k: torch.zeros_like(one.get(k), dtype=_float(one.get(k).dtype)) for k in keys},
                        batch_size=[1], device=one.device)
        td.set(self.absorbing_key, torch.ones(1, 1, dtype=torch.get_default_dtype(), device=one.device))
        logit = self.discriminator(td).get(self.discriminator.out_keys[0])
        return reward_from_logit(logit, self.form).reshape(1)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        reward = tensordict.get(self.reward_key, None)
        if reward is None:
            raise MissingKeyError(f"the transitions have no {self.reward_key!r}: expected the env reward "
                                  "[*B, 1]")
        if self.task_reward_key not in tensordict.keys(True):
            tensordict.set(self.task_reward_key, reward.clone())
        new = reward_from_logit(self.logits(tensordict), self.form)
        if self.absorbing:
            terminated = tensordict.get(self.terminated_key).reshape(new.shape)
            value = self.gamma / (1.0 - self.gamma) * self.absorbing_reward(tensordict)
            new = new + terminated.to(new.dtype) * value
        tensordict.set(self.reward_key, new.to(reward.dtype).reshape(reward.shape))
        return tensordict


def _float(dtype: torch.dtype) -> torch.dtype:
    return dtype if dtype.is_floating_point else torch.get_default_dtype()


#: :class:`DiscriminatorReward` as a Hydra config (call with the discriminator).
DiscriminatorRewardConfig = signature_config(
    DiscriminatorReward, name="DiscriminatorRewardConfig", path="peg_torchrl.objectives.DiscriminatorReward",
    partial=True, fields=("form", "absorbing", "gamma"),
    bounds={"form": dict(choices=REWARD_FORMS), "gamma": dict(ge=0, lt=1)})
