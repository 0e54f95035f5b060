"""Builders that read an env's specs and wrap the networks as TorchRL modules.

Each takes ``observation_spec`` (a ``Composite``, e.g. ``env.observation_spec``; a
batched env's leading batch dims are ignored) and ``action_spec`` (a discrete ``OneHot``,
single-box ``MultiOneHot`` or ``Categorical``) and returns a ``TensorDictModule`` with
documented keys. No config object goes into a network: the Hydra configs
(``conf/model/``, ``conf/discriminator/``) are partial calls of these functions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Optional

import torch
from tensordict.nn import InteractionType, TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Categorical, MultiOneHot, OneHot
from torchrl.modules import ProbabilisticActor, ValueOperator

from peg_torchrl.modules.common import Activation, MissingKeyError
from peg_torchrl.modules.discriminator import Discriminator
from peg_torchrl.modules.distributions import TypedOneHotCategorical
from peg_torchrl.modules.policy import ConvWindowPolicy, MLPWindowPolicy
from peg_torchrl.modules.value import ValueNet

DISTRIBUTIONS = ("auto", "one_hot", "categorical")


def action_count(action_spec) -> tuple[int, bool]:
    """``(number of actions, one_hot)`` of a discrete action spec."""
    if isinstance(action_spec, OneHot):
        return int(action_spec.shape[-1]), True
    if isinstance(action_spec, MultiOneHot):
        if len(action_spec.nvec) != 1:
            raise ValueError(f"action_spec is a MultiOneHot with nvec={list(action_spec.nvec)}: "
                             "expected a single categorical action")
        return int(action_spec.shape[-1]), True
    if isinstance(action_spec, Categorical):
        return int(action_spec.space.n), False
    raise TypeError(f"action_spec is a {type(action_spec).__name__}: expected a discrete OneHot, "
                    "single-box MultiOneHot or Categorical spec")


def entry_shape(observation_spec, key: NestedKey) -> tuple[int, ...]:
    """Trailing shape of ``observation_spec[key]`` without the spec's own batch dims."""
    try:
        spec = observation_spec[key]
    except KeyError:
        raise MissingKeyError(f"observation_spec has no entry {key!r}: it has "
                       f"{sorted(map(str, observation_spec.keys(True, True)))}") from None
    return tuple(spec.shape[len(observation_spec.shape):])


def _history(observation_spec, history_key: Optional[NestedKey], n_actions: int) -> int:
    if history_key is None or history_key not in observation_spec.keys(True, True):
        return 0
    shape = entry_shape(observation_spec, history_key)
    if len(shape) != 2 or shape[1] != n_actions:
        raise ValueError(f"observation_spec[{history_key!r}] has shape {list(shape)}: expected "
                         f"[H, {n_actions}] previous one-hot actions")
    return shape[0]


def _name_inputs(network: nn.Module, in_keys: Sequence[NestedKey]) -> None:
    if hasattr(network, "input_names"):
        names = list(network.input_names)
        names[: len(in_keys)] = [str(k) for k in in_keys]
        network.input_names = tuple(names)


def make_actor(
    network: nn.Module,
    action_spec,
    in_keys: Sequence[NestedKey] = ("observation", "action_history"),
    *,
    action_key: NestedKey = "action",
    logits_key: NestedKey = "logits",
    distribution: str = "auto",
    default_interaction_type: str = "random",
) -> ProbabilisticActor:
    """Wrap a logits network as a ``ProbabilisticActor`` over the discrete ``action_spec``.

    Keys: reads ``in_keys`` (passed to ``network`` in order), writes ``logits_key``,
    ``action_key`` and ``"action_log_prob"``. ``distribution="auto"`` picks
    ``OneHotCategorical`` for one-hot specs (actions ``[*B, A]``) and
    ``torch.distributions.Categorical`` for ``Categorical`` specs (indices ``[*B]``).
    ``default_interaction_type``: ``"random"`` samples, ``"deterministic"`` takes the mode
    (``set_exploration_type`` overrides it, as TorchRL collectors do).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> actor = make_actor(ConvWindowPolicy(16, 12), OneHot(4))
        >>> td = actor(TensorDict(observation=torch.randn(16, 12), action_history=torch.zeros(4, 4)))
        >>> td["action"].shape, td["action_log_prob"].shape
        (torch.Size([4]), torch.Size([]))
    """
    n_actions, one_hot = action_count(action_spec)
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution={distribution!r} is invalid: expected one of {DISTRIBUTIONS}")
    if distribution == "auto":
        distribution = "one_hot" if one_hot else "categorical"
    if (distribution == "one_hot") != one_hot:
        raise ValueError(f"distribution={distribution!r} does not match action_spec "
                         f"{type(action_spec).__name__}: one-hot specs need 'one_hot', Categorical "
                         "specs 'categorical'")
    if getattr(network, "n_actions", n_actions) != n_actions:
        raise ValueError(f"network has n_actions={network.n_actions}: action_spec has {n_actions}")
    _name_inputs(network, in_keys)
    module = TensorDictModule(network, in_keys=list(in_keys), out_keys=[logits_key])
    return ProbabilisticActor(
        module,
        in_keys={"logits": logits_key},
        out_keys=[action_key],
        spec=action_spec,
        distribution_class=TypedOneHotCategorical if one_hot else torch.distributions.Categorical,
        # No argument validation: the logits come from the network (checked there) and the
        # actions from this distribution; validation cost ~0.2 ms per call at batch 1.
        distribution_kwargs=({"dtype": action_spec.dtype, "validate_args": False} if one_hot
                             else {"validate_args": False}),
        return_log_prob=True,
        default_interaction_type=InteractionType(default_interaction_type),
    )


def _policy_keys(observation_spec, action_spec, observation_key, history_key):
    n_actions, _ = action_count(action_spec)
    history = _history(observation_spec, history_key, n_actions)
    in_keys = [observation_key] + ([history_key] if history else [])
    return n_actions, history, in_keys


def make_conv_actor(
    observation_spec,
    action_spec,
    *,
    channels: Sequence[int] = (32,),
    kernel_size: int = 5,
    hidden: Sequence[int] = (64, 64),
    activation: Activation = "tanh",
    observation_key: NestedKey = "observation",
    history_key: Optional[NestedKey] = "action_history",
    action_key: NestedKey = "action",
    distribution: str = "auto",
    default_interaction_type: str = "random",
) -> ProbabilisticActor:
    """The paper's generator (:class:`ConvWindowPolicy`) as a ``ProbabilisticActor``.

    ``observation_spec[observation_key]`` must be a window ``[T, D]``; the action history
    ``[H, A]`` is used when ``history_key`` is in the spec (``None``: not used). Keys as
    :func:`make_actor`.

    Example:
        >>> import torch
        >>> from torchrl.data import Composite, OneHot, Unbounded
        >>> obs_spec = Composite(observation=Unbounded((16, 12)), action_history=Unbounded((4, 4)))
        >>> actor = make_conv_actor(obs_spec, OneHot(4), channels=[16], hidden=[32])
        >>> td = actor(obs_spec.zero((8,)))
        >>> td["logits"].shape, td["action"].shape
        (torch.Size([8, 4]), torch.Size([8, 4]))
    """
    n_actions, history, in_keys = _policy_keys(observation_spec, action_spec, observation_key, history_key)
    shape = entry_shape(observation_spec, observation_key)
    if len(shape) != 2:
        raise ValueError(f"observation_spec[{observation_key!r}] has shape {list(shape)}: expected a "
                         "window [T, D]")
    net = ConvWindowPolicy(shape[0], shape[1], n_actions, history, channels=channels,
                           kernel_size=kernel_size, hidden=hidden, activation=activation)
    return make_actor(net, action_spec, in_keys, action_key=action_key, distribution=distribution,
                      default_interaction_type=default_interaction_type)


def make_mlp_actor(
    observation_spec,
    action_spec,
    *,
    hidden: Sequence[int] = (64, 64),
    activation: Activation = "tanh",
    observation_key: NestedKey = "observation",
    history_key: Optional[NestedKey] = "action_history",
    action_key: NestedKey = "action",
    distribution: str = "auto",
    default_interaction_type: str = "random",
) -> ProbabilisticActor:
    """The MLP baseline (:class:`MLPWindowPolicy`) as a ``ProbabilisticActor``; keys as
    :func:`make_actor`, inputs as :func:`make_conv_actor` (any observation shape)."""
    n_actions, history, in_keys = _policy_keys(observation_spec, action_spec, observation_key, history_key)
    net = MLPWindowPolicy(entry_shape(observation_spec, observation_key), n_actions, history,
                          hidden=hidden, activation=activation)
    return make_actor(net, action_spec, in_keys, action_key=action_key, distribution=distribution,
                      default_interaction_type=default_interaction_type)


def make_value_operator(
    observation_spec,
    action_spec,
    *,
    hidden: Sequence[int] = (64, 64),
    activation: Activation = "tanh",
    observation_key: NestedKey = "observation",
    history_key: Optional[NestedKey] = "action_history",
    out_key: NestedKey = "state_value",
) -> ValueOperator:
    """:class:`ValueNet` as a ``ValueOperator``: reads the policy's inputs, writes
    ``out_key`` ``[*B, 1]`` (``"state_value"``, what ``GAE`` and ``ClipPPOLoss`` read).

    Example:
        >>> from torchrl.data import Composite, OneHot, Unbounded
        >>> obs_spec = Composite(observation=Unbounded((16, 12)), action_history=Unbounded((4, 4)))
        >>> critic = make_value_operator(obs_spec, OneHot(4))
        >>> critic(obs_spec.zero((3,)))["state_value"].shape
        torch.Size([3, 1])
    """
    n_actions, history, in_keys = _policy_keys(observation_spec, action_spec, observation_key, history_key)
    net = ValueNet(entry_shape(observation_spec, observation_key), n_actions, history,
                   hidden=hidden, activation=activation)
    _name_inputs(net, in_keys)
    return ValueOperator(net, in_keys=in_keys, out_keys=[out_key])


def make_discriminator(
    observation_spec,
    action_spec,
    *,
    hidden: Sequence[int] = (64, 64),
    activation: Activation = "tanh",
    spectral_norm: bool = False,
    absorbing: bool = False,
    observation_key: NestedKey = "observation",
    action_key: NestedKey = "action",
    absorbing_key: NestedKey = "absorbing",
    out_key: NestedKey = "d_logit",
) -> TensorDictModule:
    """:class:`Discriminator` as a ``TensorDictModule``: reads ``observation_key``,
    ``action_key`` (float one-hot ``[*B, A]``) and, with ``absorbing=True``,
    ``absorbing_key`` ``[*B, 1]``; writes the logit ``out_key`` ``[*B, 1]``.

    Example:
        >>> import torch
        >>> from torchrl.data import Composite, OneHot, Unbounded
        >>> obs_spec = Composite(observation=Unbounded((16, 12)))
        >>> disc = make_discriminator(obs_spec, OneHot(4))
        >>> td = obs_spec.zero((2,)).set("action", torch.eye(4)[:2])
        >>> disc(td)["d_logit"].shape
        torch.Size([2, 1])
    """
    n_actions, _ = action_count(action_spec)
    net = Discriminator(entry_shape(observation_spec, observation_key), n_actions, hidden=hidden,
                        activation=activation, spectral_norm=spectral_norm, absorbing=absorbing)
    in_keys = [observation_key, action_key] + ([absorbing_key] if absorbing else [])
    _name_inputs(net, in_keys)
    return TensorDictModule(net, in_keys=in_keys, out_keys=[out_key])
