"""``DiscriminatorLoss``: binary cross-entropy on logits over balanced expert and policy
batches, with an optional per-sample gradient penalty and label smoothing."""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Optional

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from peg_torchrl.modules.common import MissingKeyError
from peg_torchrl.schema import signature_config


def _key_name(key: NestedKey) -> str:
    return repr(key) if isinstance(key, str) else repr(tuple(key))


def _sample_indices(n_available: int, n: int) -> torch.Tensor:
    """``n`` random indices into ``n_available`` items: without replacement when there are
    enough of them, with replacement otherwise."""
    if n <= n_available:
        return torch.randperm(n_available)[:n]
    return torch.randint(n_available, (n,))


class DiscriminatorLoss(LossModule):
    r"""Discriminator loss of GAIL: binary cross-entropy **on logits** between expert
    (label 1) and policy (label 0) samples, drawn at random in equal numbers.

    .. math::
        \mathcal{L} = \tfrac12\,\mathrm{BCE}(l_E, 1 - \tfrac{s}{2})
        + \tfrac12\,\mathrm{BCE}(l_\pi, \tfrac{s}{2})
        + \lambda\,\mathbb{E}_{\hat x}\big[(\lVert\nabla_{\hat x} l(\hat x)\rVert_2 - 1)^2\big]

    with :math:`l` the discriminator logit (:math:`D = \sigma(l)` is the probability
    "expert"), :math:`s` the label smoothing (PyTorch's two-class convention: targets
    :math:`1 - s/2` and :math:`s/2`), and :math:`\hat x = \alpha x_E + (1-\alpha) x_\pi`
    interpolates with one :math:`\alpha \sim U(0, 1)` **per sample**, shared by all of
    that sample's inputs (WGAN-GP, Gulrajani et al. 2017). The norm is over all inputs of a
    sample together.

    Args:
        discriminator: a ``TensorDictModule`` (e.g. from
            :func:`peg_torchrl.modules.make_discriminator`) that reads its ``in_keys`` and
            writes the logit ``[*B, 1]`` at ``tensor_keys.logit``.

    Keyword Args:
        batch_size: samples drawn per side (each side the same number). ``None``: the
            smaller side's size. Sides with fewer samples are drawn with replacement.
        gradient_penalty: :math:`\lambda` (0 disables the penalty).
        label_smoothing: :math:`s` in [0, 1).

    Input: one tensordict holding two sub-tensordicts, ``tensor_keys.expert`` and
    ``tensor_keys.policy``, of any (possibly different) batch shapes, each with every key the
    discriminator reads (same trailing shapes on both sides). When the discriminator reads
    ``tensor_keys.absorbing`` (DAC absorbing-state indicator), that key is not expected in
    the data: each sampled transition flagged ``tensor_keys.terminated`` adds one absorbing
    sample (zero inputs, indicator 1) to its side, and every other sample gets indicator 0.

    Output keys: ``loss_discriminator`` (BCE + penalty, what to back-propagate), ``bce``,
    ``gradient_penalty`` (the :math:`\lambda`-weighted term), ``interpolate_grad_norm`` (mean
    :math:`\lVert\nabla l\rVert` on the interpolates; only when the penalty is on),
    ``expert_accuracy`` (share of expert samples with :math:`l > 0`), ``policy_accuracy``
    (share of policy samples with :math:`l < 0`), ``d_expert`` and ``d_policy`` (mean
    :math:`D` on each side). All but the loss are detached.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Composite, OneHot, Unbounded
        >>> from peg_torchrl.modules import make_discriminator
        >>> obs_spec = Composite(observation=Unbounded((16, 12)))
        >>> disc = make_discriminator(obs_spec, OneHot(4))
        >>> loss = DiscriminatorLoss(disc, batch_size=32, gradient_penalty=10.0)
        >>> def batch(n):
        ...     return TensorDict(observation=torch.randn(n, 16, 12),
        ...                       action=torch.eye(4)[torch.randint(4, (n,))], batch_size=[n])
        >>> out = loss(TensorDict(expert=batch(100), policy=batch(50)))
        >>> out["loss_discriminator"].backward()
        >>> sorted(out.keys())  # doctest: +NORMALIZE_WHITESPACE
        ['bce', 'd_expert', 'd_policy', 'expert_accuracy', 'gradient_penalty',
         'interpolate_grad_norm', 'loss_discriminator', 'policy_accuracy']
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys (``loss.set_keys(expert=...)``).

        Attributes:
            expert: sub-tensordict of expert samples. Defaults to ``"expert"``.
            policy: sub-tensordict of policy samples. Defaults to ``"policy"``.
            logit: the discriminator's output. Defaults to ``"d_logit"``.
            absorbing: the absorbing-state indicator the discriminator may read.
                Defaults to ``"absorbing"``.
            terminated: termination flag of a sample's transition (absorbing mode only).
                Defaults to ``("next", "terminated")``.
        """

        expert: NestedKey = "expert"
        policy: NestedKey = "policy"
        logit: NestedKey = "d_logit"
        absorbing: NestedKey = "absorbing"
        terminated: NestedKey = ("next", "terminated")

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    discriminator_network: TensorDictModule
    discriminator_network_params: TensorDictParams
    target_discriminator_network_params: TensorDictParams

    def __init__(
        self,
        discriminator: TensorDictModule,
        *,
        batch_size: Optional[int] = None,
        gradient_penalty: float = 0.0,
        label_smoothing: float = 0.0,
    ) -> None:
        if batch_size is not None and (not isinstance(batch_size, int) or batch_size < 1):
            raise ValueError(f"batch_size={batch_size!r} is invalid: expected None or an int >= 1")
        if gradient_penalty < 0:
            raise ValueError(f"gradient_penalty={gradient_penalty!r} is invalid: expected >= 0")
        if not 0.0 <= label_smoothing < 1.0:
            raise ValueError(f"label_smoothing={label_smoothing!r} is invalid: expected in [0, 1)")
        super().__init__()
        self.convert_to_functional(discriminator, "discriminator_network", create_target_params=False)
        self.batch_size = batch_size
        self.gradient_penalty = float(gradient_penalty)
        self.label_smoothing = float(label_smoothing)
        self._finite_seen: dict[int, tuple] = {}  # id -> (weakref, version) of data found finite

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    # --- keys ---------------------------------------------------------------------
    @property
    def absorbing(self) -> bool:
        """Whether the discriminator reads the absorbing-state indicator (DAC mode)."""
        return self.tensor_keys.absorbing in self.discriminator_network.in_keys

    @property
    def data_keys(self) -> list[NestedKey]:
        """The keys read from each side: the discriminator's inputs but the indicator."""
        return [k for k in self.discriminator_network.in_keys if k != self.tensor_keys.absorbing]

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = self.data_keys + ([self.tensor_keys.terminated] if self.absorbing else [])
        return [_join(side, k) for side in (self.tensor_keys.expert, self.tensor_keys.policy) for k in keys]

    @property
    def out_keys(self) -> list[str]:
        keys = ["loss_discriminator", "bce", "gradient_penalty", "expert_accuracy", "policy_accuracy",
                "d_expert", "d_policy"]
        return keys + (["interpolate_grad_norm"] if self.gradient_penalty > 0 else [])

    # --- inputs -------------------------------------------------------------------
    def _side(self, tensordict: TensorDictBase, side_key: NestedKey) -> TensorDictBase:
        side = tensordict.get(side_key, None)
        if side is None:
            raise MissingKeyError(
                f"DiscriminatorLoss input has no {_key_name(side_key)} sub-tensordict: expected "
                f"{_key_name(self.tensor_keys.expert)} and {_key_name(self.tensor_keys.policy)}"
            )
        if not isinstance(side, TensorDictBase):
            raise TypeError(f"{_key_name(side_key)} is a {type(side).__name__}: expected a tensordict of "
                            "samples")
        return side.reshape(-1) if side.batch_dims != 1 else side

    def _check_sides(self, expert: TensorDictBase, policy: TensorDictBase) -> None:
        sides = (("expert", expert), ("policy", policy))
        keys = self.data_keys + ([self.tensor_keys.terminated] if self.absorbing else [])
        for key in keys:
            missing = [name for name, td in sides if key not in td.keys(True)]
            if missing:
                which = f"the {missing[0]} batch has" if len(missing) == 1 else "both batches have"
                raise MissingKeyError(f"{which} no entry {_key_name(key)}: the discriminator loss reads "
                                      f"{', '.join(map(_key_name, keys))} on both sides")
        for key in self.data_keys:
            e, p = expert.get(key), policy.get(key)
            if e.shape[1:] != p.shape[1:]:
                raise ValueError(
                    f"{_key_name(key)} has per-sample shape {list(e.shape[1:])} in the expert batch and "
                    f"{list(p.shape[1:])} in the policy batch: expected the same shape on both sides"
                )
            for name, x in sides:
                x = x.get(key)
                if x.is_floating_point() and not self._finite(x):
                    shape = ", ".join(map(str, x.shape[1:]))
                    raise ValueError(f"{_key_name(key)} in the {name} batch holds NaN or inf values: "
                                     f"expected finite floats of shape [N, {shape}]")

    def _finite(self, x: torch.Tensor) -> bool:
        """Whether ``x`` holds only finite values. A tensor found finite is remembered
        until it is modified (its version counter moves) or freed: GAIL passes the same
        expert and policy data to every discriminator iteration, and checking them each
        time cost more than the iteration itself."""
        seen = self._finite_seen.get(id(x))
        if seen is not None and seen[0]() is x and seen[1] == x._version:
            return True
        if not bool(torch.isfinite(x).all()):
            return False
        if len(self._finite_seen) > 64:  # forget the freed ones
            self._finite_seen = {k: v for k, v in self._finite_seen.items() if v[0]() is not None}
        self._finite_seen[id(x)] = (weakref.ref(x), x._version)
        return True

    def _absorbing_samples(self, side: TensorDictBase) -> tuple[dict, torch.Tensor]:
        """The data of ``side`` followed by one absorbing sample per terminated transition,
        and the indicator ``[n, 1]``."""
        data = {k: side.get(k) for k in self.data_keys}
        n = side.shape[0]
        flag = torch.zeros(n, 1, dtype=torch.get_default_dtype(), device=side.device)
        if not self.absorbing:
            return data, flag
        k = int(side.get(self.tensor_keys.terminated).reshape(n, -1).any(-1).sum())
        # The absorbing sample is all zeros, which no exact bool/int one-hot can hold: the
        # inputs go on as floats (an int64 one-hot from the env or the demos, say).
        data = {key: v if v.is_floating_point() else v.to(flag.dtype) for key, v in data.items()}
        data = {key: torch.cat([v, torch.zeros_like(v[:1]).expand(k, *v.shape[1:])])
                for key, v in data.items()}
        return data, torch.cat([flag, torch.ones(k, 1, dtype=flag.dtype, device=flag.device)])

    def _logits(self, data: dict, flag: torch.Tensor) -> torch.Tensor:
        n = flag.shape[0]
        td = TensorDict(data, batch_size=[n], device=flag.device)
        if self.absorbing:
            td.set(self.tensor_keys.absorbing, flag)
        with self.discriminator_network_params.to_module(self.discriminator_network):
            out = self.discriminator_network(td)
        logit = out.get(self.tensor_keys.logit, None)
        if logit is None:
            raise MissingKeyError(
                f"the discriminator wrote no {_key_name(self.tensor_keys.logit)}: it writes "
                f"{self.discriminator_network.out_keys} (see loss.set_keys(logit=...))"
            )
        if logit.shape != (n, 1):
            raise ValueError(f"the discriminator's {_key_name(self.tensor_keys.logit)} has shape "
                             f"{list(logit.shape)}: expected one logit per sample [{n}, 1]")
        return logit

    # --- loss ---------------------------------------------------------------------
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        expert = self._side(tensordict, self.tensor_keys.expert)
        policy = self._side(tensordict, self.tensor_keys.policy)
        self._check_sides(expert, policy)
        n_e, n_p = expert.shape[0], policy.shape[0]
        if n_e == 0 or n_p == 0:
            raise ValueError(f"empty batch: {n_e} expert and {n_p} policy samples, expected >= 1 each")
        n = self.batch_size or min(n_e, n_p)
        expert = expert[_sample_indices(n_e, n)]
        policy = policy[_sample_indices(n_p, n)]

        data_e, flag_e = self._absorbing_samples(expert)
        data_p, flag_p = self._absorbing_samples(policy)
        data = {}
        for k in self.data_keys:
            dtype = torch.promote_types(data_e[k].dtype, data_p[k].dtype)
            data[k] = torch.cat([data_e[k].to(dtype), data_p[k].to(dtype)])
        logits = self._logits(data, torch.cat([flag_e, flag_p]))
        logit_e, logit_p = logits[: flag_e.shape[0]], logits[flag_e.shape[0]:]

        s = self.label_smoothing
        bce_e = F.binary_cross_entropy_with_logits(logit_e, torch.full_like(logit_e, 1.0 - s / 2))
        bce_p = F.binary_cross_entropy_with_logits(logit_p, torch.full_like(logit_p, s / 2))
        bce = 0.5 * (bce_e + bce_p)
        out = {"bce": bce.detach()}
        if self.gradient_penalty > 0:
            penalty, grad_norm = self.penalty(expert, policy)
            out["gradient_penalty"] = penalty.detach()
            out["interpolate_grad_norm"] = grad_norm.detach()
            loss = bce + penalty
        else:
            out["gradient_penalty"] = torch.zeros((), device=bce.device)
            loss = bce
        with torch.no_grad():
            out.update(
                expert_accuracy=(logit_e > 0).float().mean(),
                policy_accuracy=(logit_p < 0).float().mean(),
                d_expert=torch.sigmoid(logit_e).mean(),
                d_policy=torch.sigmoid(logit_p).mean(),
            )
        out["loss_discriminator"] = loss
        return TensorDict(out, batch_size=[])

    def penalty(self, expert: TensorDictBase, policy: TensorDictBase,
                alpha: Optional[torch.Tensor] = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The gradient-penalty term ``lambda * mean((||grad l(x_hat)|| - 1)^2)`` and the mean
        norm, for paired samples ``expert[i]``, ``policy[i]`` (``[n]`` tensordicts of the
        discriminator's inputs) mixed by ``alpha[i]`` (drawn from U(0, 1) when ``None``),
        one weight per sample shared by all its inputs."""
        n = expert.shape[0]
        dtype = torch.get_default_dtype()
        if alpha is None:
            alpha = torch.rand(n, dtype=dtype, device=expert.device)
        mixed = {}
        for key in self.data_keys:
            e, p = expert.get(key), policy.get(key)
            e = e if e.is_floating_point() else e.to(dtype)
            p = p if p.is_floating_point() else p.to(dtype)
            a = alpha.reshape(n, *([1] * (e.ndim - 1))).to(e.dtype)
            mixed[key] = (a * e + (1 - a) * p).detach().requires_grad_(True)
        logit = self._logits(mixed, torch.zeros(n, 1, dtype=dtype, device=expert.device))
        grads = torch.autograd.grad(logit.sum(), list(mixed.values()), create_graph=True)
        sq = sum(g.reshape(n, -1).pow(2).sum(-1) for g in grads)
        norm = (sq + 1e-12).sqrt()
        return self.gradient_penalty * (norm - 1.0).pow(2).mean(), norm.mean()


def _join(prefix: NestedKey, key: NestedKey) -> tuple:
    prefix = (prefix,) if isinstance(prefix, str) else tuple(prefix)
    key = (key,) if isinstance(key, str) else tuple(key)
    return prefix + key


#: :class:`DiscriminatorLoss` as a Hydra config (call with the discriminator).
DiscriminatorLossConfig = signature_config(
    DiscriminatorLoss, name="DiscriminatorLossConfig", path="peg_torchrl.objectives.DiscriminatorLoss",
    partial=True, exclude=("discriminator",),
    bounds={"batch_size": dict(ge=1, integer=True, optional=True), "gradient_penalty": dict(ge=0),
            "label_smoothing": dict(ge=0, lt=1)})
