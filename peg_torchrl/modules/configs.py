"""Hydra schemas of the network builders (``model=conv|mlp``, ``discriminator=mlp``),
generated from the builders' signatures: each default is the builder's own.

Partial calls: the builders take the env's specs, e.g.
``actor = instantiate(cfg.model.policy)(env.observation_spec, env.action_spec)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from peg_torchrl.modules.builders import (
    make_conv_actor,
    make_discriminator,
    make_mlp_actor,
    make_value_operator,
)
from peg_torchrl.schema import signature_config

ConvPolicyConfig = signature_config(
    make_conv_actor, name="ConvPolicyConfig", path="peg_torchrl.modules.make_conv_actor", partial=True,
    fields=("channels", "kernel_size", "hidden", "activation", "distribution"))
MLPPolicyConfig = signature_config(
    make_mlp_actor, name="MLPPolicyConfig", path="peg_torchrl.modules.make_mlp_actor", partial=True,
    fields=("hidden", "activation", "distribution"))
ValueConfig = signature_config(
    make_value_operator, name="ValueConfig", path="peg_torchrl.modules.make_value_operator", partial=True,
    fields=("hidden", "activation"))
#: ``discriminator=mlp``. ``absorbing`` is not here: it is the GAIL loss's
#: (``algo.loss.absorbing``), and the trainer builds the discriminator from it.
DiscriminatorConfig = signature_config(
    make_discriminator, name="DiscriminatorConfig", path="peg_torchrl.modules.make_discriminator",
    partial=True, fields=("hidden", "activation", "spectral_norm"))


@dataclass
class ConvModelConfig:
    """``model=conv``: the paper's policy and a critic."""

    policy: ConvPolicyConfig = field(default_factory=ConvPolicyConfig)
    value: ValueConfig = field(default_factory=ValueConfig)


@dataclass
class MLPModelConfig:
    """``model=mlp``: the MLP baseline policy and a critic."""

    policy: MLPPolicyConfig = field(default_factory=MLPPolicyConfig)
    value: ValueConfig = field(default_factory=ValueConfig)
