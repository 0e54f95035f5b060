"""``DiscreteBCLoss``: behaviour cloning of a discrete policy, cross-entropy on its logits.

torchrl 0.15's ``BCLoss`` handles a discrete ``ProbabilisticActor`` only when the expert
actions are floats (it then takes ``-log_prob``). With integer labels, which is what a
``OneHot(dtype=int64)`` env spec and a ``Categorical`` spec produce, it runs the actor,
which samples into the ``action`` entry, and applies cross-entropy to that sampled action
(a ``RuntimeError`` for one-hot labels); bool one-hots fail in ``log_prob``. This loss
reads the logits instead and takes labels as indices or as one-hots of any dtype.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from peg_torchrl.modules.common import MissingKeyError
from peg_torchrl.schema import signature_config


def action_indices(name: NestedKey, labels: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """Expert labels ``[*B]`` (int64) from indices ``[*B]``/``[*B, 1]`` or one-hots ``[*B, A]``."""
    batch, n = logits.shape[:-1], logits.shape[-1]
    if n > 1 and labels.shape == (*batch, n):
        ok = bool(((labels == 0) | (labels == 1)).all() and (labels.sum(-1) == 1).all())
        if not ok:
            raise ValueError(f"{name!r} has shape {list(labels.shape)} but is not a one-hot: expected "
                             f"exact one-hot labels [*B, {n}] or integer indices [*B]")
        return (labels if labels.is_floating_point() else labels.long()).argmax(-1)
    if labels.shape in ((*batch,), (*batch, 1)):
        if labels.is_floating_point() or labels.dtype == torch.bool:
            raise TypeError(f"{name!r} has dtype {labels.dtype} and shape {list(labels.shape)}: expected "
                            f"integer indices [*B] or one-hots [*B, {n}]")
        labels = labels.reshape(batch).long()
        if bool(((labels < 0) | (labels >= n)).any()):
            raise ValueError(f"{name!r} holds indices outside [0, {n}): expected action indices")
        return labels
    raise ValueError(f"{name!r} has shape {list(labels.shape)}: expected one-hots {[*batch, n]} or indices "
                     f"{list(batch)} to match the logits {list(logits.shape)}")


class DiscreteBCLoss(LossModule):
    """Behaviour cloning for a discrete actor: ``cross_entropy(logits, expert action)``.

    Args:
        actor_network: a ``ProbabilisticActor`` (its distribution parameters are computed
            without sampling) or any ``TensorDictModule`` that writes ``tensor_keys.logits``.

    Keyword Args:
        label_smoothing: as in ``torch.nn.functional.cross_entropy`` (0: none).

    Input keys: the actor's inputs and the expert label ``tensor_keys.action`` (one-hot
    ``[*B, A]`` of any dtype, or integer indices ``[*B]``/``[*B, 1]``); any batch shape.
    Output keys: ``loss_bc`` (mean cross-entropy) and ``accuracy`` (share of samples whose
    most likely action is the label; detached).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Composite, OneHot, Unbounded
        >>> from peg_torchrl.modules import make_conv_actor
        >>> obs_spec = Composite(observation=Unbounded((16, 12)), action_history=Unbounded((4, 4)))
        >>> actor = make_conv_actor(obs_spec, OneHot(4))
        >>> data = obs_spec.rand((32,)).set("action", torch.nn.functional.one_hot(torch.randint(4, (32,)), 4))
        >>> out = DiscreteBCLoss(actor)(data)
        >>> out["loss_bc"].backward()
        >>> sorted(out.keys())
        ['accuracy', 'loss_bc']
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys (``loss.set_keys(action=...)``).

        Attributes:
            action: the expert action label. Defaults to ``"action"``.
            logits: the actor's logits. Defaults to ``"logits"``.
        """

        action: NestedKey = "action"
        logits: NestedKey = "logits"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    actor_network: TensorDictModule
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(self, actor_network: TensorDictModule, *, label_smoothing: float = 0.0) -> None:
        if not 0.0 <= label_smoothing < 1.0:
            raise ValueError(f"label_smoothing={label_smoothing!r} is invalid: expected in [0, 1)")
        super().__init__()
        self.convert_to_functional(actor_network, "actor_network")
        self.label_smoothing = float(label_smoothing)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self) -> list[NestedKey]:
        return [*self.actor_network.in_keys, self.tensor_keys.action]

    @property
    def out_keys(self) -> list[str]:
        return ["loss_bc", "accuracy"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        labels = tensordict.get(self.tensor_keys.action, None)
        if labels is None:
            raise MissingKeyError(f"the batch has no expert label {self.tensor_keys.action!r}")
        td = tensordict.select(*self.actor_network.in_keys, strict=False)
        with self.actor_network_params.to_module(self.actor_network):
            if isinstance(self.actor_network, ProbabilisticTensorDictSequential):
                td = self.actor_network.get_dist_params(td)
            else:
                td = self.actor_network(td)
        logits = td.get(self.tensor_keys.logits, None)
        if logits is None:
            raise MissingKeyError(f"the actor wrote no {self.tensor_keys.logits!r}: set "
                           "loss.set_keys(logits=...) to its logits key")
        target = action_indices(self.tensor_keys.action, labels, logits)
        n = logits.shape[-1]
        loss = F.cross_entropy(logits.reshape(-1, n), target.reshape(-1),
                               label_smoothing=self.label_smoothing)
        accuracy = (logits.detach().argmax(-1) == target).float().mean()
        return TensorDict(loss_bc=loss, accuracy=accuracy)


#: ``algo.loss`` of ``algo=bc``: :class:`DiscreteBCLoss` (call with the actor).
BCLossConfig = signature_config(DiscreteBCLoss, name="BCLossConfig",
                                path="peg_torchrl.objectives.DiscreteBCLoss", partial=True,
                                exclude=("actor_network",),
                                bounds={"label_smoothing": dict(ge=0, lt=1)})
