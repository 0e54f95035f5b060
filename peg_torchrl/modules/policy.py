"""Policy networks over an observation window: the paper's :class:`ConvWindowPolicy` and
the :class:`MLPWindowPolicy` baseline. Both map ``(observation [*B, T, D], action_history
[*B, H, A])`` to action logits ``[*B, A]``; wrap them with
:func:`peg_torchrl.modules.make_actor` (or the ``make_*_actor`` builders) for a
``ProbabilisticActor``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Optional

import torch
from torch import nn
from torchrl.modules import MLP

from peg_torchrl.modules.common import (
    Activation,
    activation_class,
    check_float_input,
    non_negative_int,
    positive_int,
    positive_ints,
)


def _history_features(name: str, history: Optional[torch.Tensor], shape: tuple[int, int],
                      batch: torch.Size, like: torch.Tensor) -> Optional[torch.Tensor]:
    """Flattened float history ``[*batch, H*A]`` (bool/integer one-hots are cast)."""
    if shape[0] == 0:
        return None
    if history is None:
        raise ValueError(f"{name!r} is missing: this network was built with history={shape[0]}")
    if not history.is_floating_point():
        history = history.to(like.dtype)
    check_float_input(name, history, shape)
    if tuple(history.shape[:-2]) != tuple(batch):
        raise ValueError(
            f"{name!r} has batch shape {list(history.shape[:-2])}: expected the observation's "
            f"{list(batch)}"
        )
    return history.flatten(-2)


def _shrink_last_layer(mlp: nn.Module, scale: float) -> None:
    """Scale the last linear layer so the initial policy is close to uniform."""
    last = [m for m in mlp.modules() if isinstance(m, nn.Linear)][-1]
    with torch.no_grad():
        last.weight.mul_(scale)
        last.bias.zero_()


class ConvWindowPolicy(nn.Module):
    """The paper's generator: a 1-D convolution along time over the normalised window,
    then dense layers fed with the conv features and the action history, then logits.

    Args:
        window: T, steps in the observation window.
        n_features: D, features per step (12 for pose + wrench).
        n_actions: A, number of discrete actions (the paper's 4).
        history: H, previous actions fed back (0: none); ``action_history`` is
            ``[*B, H, A]`` one-hots, oldest first.
        channels: output channels of each conv layer (valid padding, stride 1).
        kernel_size: conv kernel length (steps).
        hidden: widths of the dense layers.
        activation: a name (``"tanh"``, ``"relu"``, ...) or an ``nn.Module`` class.

    Inputs ``observation [*B, T, D]`` (float) and ``action_history [*B, H, A]`` (any
    dtype; cast to float); output logits ``[*B, A]``. ``*B`` may be empty.
    :attr:`input_names` holds the names used in error messages (the builders set them
    to the tensordict keys).

    Example:
        >>> import torch
        >>> net = ConvWindowPolicy(window=16, n_features=12, n_actions=4, history=4)
        >>> net(torch.randn(16, 12), torch.zeros(4, 4)).shape
        torch.Size([4])
        >>> net(torch.randn(8, 5, 16, 12), torch.zeros(8, 5, 4, 4)).shape
        torch.Size([8, 5, 4])
    """

    def __init__(
        self,
        window: int,
        n_features: int,
        n_actions: int = 4,
        history: int = 4,
        channels: Sequence[int] = (32,),
        kernel_size: int = 5,
        hidden: Sequence[int] = (64, 64),
        activation: Activation = "tanh",
    ):
        super().__init__()
        window, n_features = positive_int("window", window), positive_int("n_features", n_features)
        n_actions, history = positive_int("n_actions", n_actions), non_negative_int("history", history)
        channels = positive_ints("channels", channels, allow_empty=False)
        kernel_size = positive_int("kernel_size", kernel_size)
        hidden = positive_ints("hidden", hidden)
        out_len = window - len(channels) * (kernel_size - 1)
        if out_len < 1:
            raise ValueError(
                f"kernel_size={kernel_size} with {len(channels)} conv layers does not fit a window of "
                f"{window} steps: expected len(channels) * (kernel_size - 1) < window"
            )
        act = activation_class(activation)
        layers: list[nn.Module] = []
        c_in = n_features
        for c_out in channels:
            layers += [nn.Conv1d(c_in, c_out, kernel_size), act()]
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        self.head = MLP(in_features=c_in * out_len + history * n_actions, out_features=n_actions,
                        num_cells=list(hidden), activation_class=act)
        _shrink_last_layer(self.head, 0.01)
        self.window, self.n_features, self.n_actions, self.history = window, n_features, n_actions, history
        self.input_names = ("observation", "action_history")

    def forward(self, observation: torch.Tensor,
                action_history: Optional[torch.Tensor] = None) -> torch.Tensor:
        t, d = self.window, self.n_features
        check_float_input(self.input_names[0], observation, (t, d))
        batch = observation.shape[:-2]
        x = self.conv(observation.reshape(-1, t, d).transpose(1, 2)).flatten(1)
        hist = _history_features(self.input_names[1], action_history, (self.history, self.n_actions),
                                 batch, observation)
        if hist is not None:
            x = torch.cat([x, hist.reshape(x.shape[0], -1)], dim=-1)
        return self.head(x).reshape(*batch, self.n_actions)


class FlatWindowMLP(nn.Module):
    """Dense layers over the flattened observation and action history, ``n_outputs`` out.

    The common body of :class:`MLPWindowPolicy` and :class:`~peg_torchrl.modules.ValueNet`.

    Args:
        observation_shape: trailing shape of ``observation`` (``(T, D)``, or ``(D,)``).
        n_actions: A, the one-hot width of ``action_history``.
        history: H, previous actions fed back (0: none).
        n_outputs: output width.
        hidden, activation: as in :class:`ConvWindowPolicy`.
        last_layer_scale: factor on the initial weights of the output layer.
    """

    def __init__(
        self,
        observation_shape: Sequence[int],
        n_actions: int,
        history: int,
        n_outputs: int,
        hidden: Sequence[int] = (64, 64),
        activation: Activation = "tanh",
        last_layer_scale: float = 1.0,
    ):
        super().__init__()
        self.observation_shape = positive_ints("observation_shape", observation_shape, allow_empty=False)
        self.n_actions = positive_int("n_actions", n_actions)
        self.history = non_negative_int("history", history)
        self.net = MLP(in_features=math.prod(self.observation_shape) + self.history * self.n_actions,
                       out_features=positive_int("n_outputs", n_outputs),
                       num_cells=list(positive_ints("hidden", hidden)),
                       activation_class=activation_class(activation))
        if last_layer_scale != 1.0:
            _shrink_last_layer(self.net, last_layer_scale)
        self.input_names = ("observation", "action_history")

    def forward(self, observation: torch.Tensor,
                action_history: Optional[torch.Tensor] = None) -> torch.Tensor:
        check_float_input(self.input_names[0], observation, self.observation_shape)
        batch = observation.shape[: observation.ndim - len(self.observation_shape)]
        x = observation.reshape(*batch, -1)
        hist = _history_features(self.input_names[1], action_history, (self.history, self.n_actions),
                                 batch, observation)
        if hist is not None:
            x = torch.cat([x, hist], dim=-1)
        return self.net(x)


class WindowHead(FlatWindowMLP):
    """:class:`FlatWindowMLP` with the policy's and the critic's signature; a subclass sets
    ``n_outputs`` (``None``: one per action) and ``last_layer_scale``."""

    n_outputs: Optional[int] = None
    last_layer_scale: float = 1.0

    def __init__(
        self,
        observation_shape: Sequence[int],
        n_actions: int = 4,
        history: int = 4,
        hidden: Sequence[int] = (64, 64),
        activation: Activation = "tanh",
    ):
        super().__init__(observation_shape, n_actions, history, self.n_outputs or n_actions, hidden,
                         activation, last_layer_scale=self.last_layer_scale)


class MLPWindowPolicy(WindowHead):
    """Baseline policy: dense layers over the flattened window and the action history.

    Args:
        observation_shape: trailing shape of ``observation`` (``(T, D)``, or ``(D,)``).
        n_actions, history, hidden, activation: as in :class:`ConvWindowPolicy`.

    Inputs ``observation [*B, *observation_shape]``, ``action_history [*B, H, A]``;
    output logits ``[*B, A]``.

    Example:
        >>> import torch
        >>> net = MLPWindowPolicy(observation_shape=(16, 12), n_actions=4, history=4)
        >>> net(torch.randn(3, 16, 12), torch.zeros(3, 4, 4)).shape
        torch.Size([3, 4])
    """

    last_layer_scale = 0.01  # near-uniform action probabilities at the start
