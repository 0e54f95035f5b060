"""Networks of the paper (policy, discriminator, value) and builders that wrap them as
TorchRL modules from an env's specs. Built on torch, tensordict and torchrl only: this
package imports neither MuJoCo nor dm_control.

Keys (defaults): the policies read ``observation`` [*B, T, D] and ``action_history``
[*B, H, A] and write ``logits``, ``action`` and ``action_log_prob``; the critic writes
``state_value`` [*B, 1]; the discriminator reads ``observation`` and a float one-hot
``action`` [*B, A] and writes ``d_logit`` [*B, 1].
"""

from peg_torchrl.modules.builders import (
    action_count,
    make_actor,
    make_conv_actor,
    make_discriminator,
    make_mlp_actor,
    make_value_operator,
)
from peg_torchrl.modules.common import ACTIVATIONS
from peg_torchrl.modules.discriminator import Discriminator
from peg_torchrl.modules.distributions import TypedOneHotCategorical
from peg_torchrl.modules.policy import ConvWindowPolicy, FlatWindowMLP, MLPWindowPolicy
from peg_torchrl.modules.value import ValueNet

__all__ = [
    "ACTIVATIONS",
    "ConvWindowPolicy",
    "Discriminator",
    "FlatWindowMLP",
    "MLPWindowPolicy",
    "TypedOneHotCategorical",
    "ValueNet",
    "action_count",
    "make_actor",
    "make_conv_actor",
    "make_discriminator",
    "make_mlp_actor",
    "make_value_operator",
]
