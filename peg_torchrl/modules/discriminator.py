"""``Discriminator``: (state window, action one-hot) -> one logit per sample (expert vs policy)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Optional

import torch
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm as _spectral_norm
from torchrl.modules import MLP

from peg_torchrl.modules.common import (
    Activation,
    activation_class,
    check_float_input,
    check_one_hot,
    positive_int,
    positive_ints,
)


def spectral_norm_linear(*args, **kwargs) -> nn.Module:
    """An ``nn.Linear`` under a spectral-norm parametrisation (largest singular value 1)."""
    return _spectral_norm(nn.Linear(*args, **kwargs))


class Discriminator(nn.Module):
    """Classifies ``(state, action)`` pairs: logit ``l`` with ``D = sigmoid(l)`` the
    probability that the pair comes from the expert.

    Args:
        observation_shape: trailing shape of ``observation`` (``(T, D)`` for a window).
        n_actions: A, width of the one-hot ``action``.
        hidden: widths of the dense layers.
        activation: a name (``"tanh"``, ``"relu"``, ...) or an ``nn.Module`` class.
        spectral_norm: put every linear layer under spectral normalisation (a 1-Lipschitz
            bound per layer, an alternative or complement to the gradient penalty).
        absorbing: take a third input, an absorbing-state indicator ``[*B, 1]`` (DAC,
            Kostrikov et al. 2019): 1 for the virtual state after a termination, 0 otherwise.

    Inputs ``observation [*B, *observation_shape]`` (float), ``action [*B, A]`` (a float
    one-hot; bool/integer exact one-hots are cast, integer indices raise), optional
    ``absorbing [*B, 1]``; output logits ``[*B, 1]``. :attr:`input_names` holds the names
    used in error messages (the builder sets them to the tensordict keys).

    Example:
        >>> import torch
        >>> d = Discriminator(observation_shape=(16, 12), n_actions=4, spectral_norm=True)
        >>> action = torch.nn.functional.one_hot(torch.tensor([0, 3]), 4).float()
        >>> d(torch.randn(2, 16, 12), action).shape
        torch.Size([2, 1])
    """

    def __init__(
        self,
        observation_shape: Sequence[int],
        n_actions: int = 4,
        hidden: Sequence[int] = (64, 64),
        activation: Activation = "tanh",
        spectral_norm: bool = False,
        absorbing: bool = False,
    ):
        super().__init__()
        self.observation_shape = positive_ints("observation_shape", observation_shape, allow_empty=False)
        self.n_actions = positive_int("n_actions", n_actions)
        self.absorbing = bool(absorbing)
        in_features = math.prod(self.observation_shape) + self.n_actions + int(self.absorbing)
        self.net = MLP(in_features=in_features, out_features=1,
                       num_cells=list(positive_ints("hidden", hidden)),
                       activation_class=activation_class(activation),
                       layer_class=spectral_norm_linear if spectral_norm else nn.Linear)
        self.spectral_norm = bool(spectral_norm)
        self.input_names = ("observation", "action", "absorbing")

    def forward(self, observation: torch.Tensor, action: torch.Tensor,
                absorbing: Optional[torch.Tensor] = None) -> torch.Tensor:
        obs_name, act_name, abs_name = self.input_names
        check_float_input(obs_name, observation, self.observation_shape)
        batch = observation.shape[: observation.ndim - len(self.observation_shape)]
        action = check_one_hot(act_name, action, self.n_actions, observation.dtype)
        if tuple(action.shape[:-1]) != tuple(batch):
            raise ValueError(f"{act_name!r} has batch shape {list(action.shape[:-1])}: expected the "
                             f"{obs_name!r} batch shape {list(batch)}")
        parts = [observation.reshape(*batch, -1), action]
        if self.absorbing:
            if absorbing is None:
                absorbing = observation.new_zeros(*batch, 1)
            absorbing = absorbing.to(observation.dtype)
            check_float_input(abs_name, absorbing, (1,))
            parts.append(absorbing.expand(*batch, 1))
        return self.net(torch.cat(parts, dim=-1))
