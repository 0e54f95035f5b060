"""Helpers shared by the networks: activation lookup, input checks, one-hot handling."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Union

import torch
from torch import nn

#: Activation names accepted wherever an ``activation`` argument is (what a config holds).
ACTIVATIONS: dict[str, type[nn.Module]] = {
    "tanh": nn.Tanh,
    "relu": nn.ReLU,
    "elu": nn.ELU,
    "gelu": nn.GELU,
    "silu": nn.SiLU,
    "leaky_relu": nn.LeakyReLU,
}

Activation = Union[str, type[nn.Module]]


class MissingKeyError(KeyError):
    """A ``KeyError`` whose message prints as written (``KeyError`` shows its repr)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def activation_class(activation: Activation) -> type[nn.Module]:
    """The ``nn.Module`` class of ``activation`` (a name of :data:`ACTIVATIONS` or a class)."""
    if isinstance(activation, str):
        try:
            return ACTIVATIONS[activation]
        except KeyError:
            raise ValueError(
                f"activation={activation!r} is invalid: expected one of {sorted(ACTIVATIONS)} "
                "or an nn.Module class"
            ) from None
    if isinstance(activation, type) and issubclass(activation, nn.Module):
        return activation
    raise TypeError(f"activation={activation!r} is invalid: expected a name or an nn.Module class")


def positive_int(name: str, value: int) -> int:
    """``value`` if it is an int >= 1, else a ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name}={value!r} is invalid: expected an int >= 1")
    return value


def non_negative_int(name: str, value: int) -> int:
    """``value`` if it is an int >= 0, else a ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name}={value!r} is invalid: expected an int >= 0")
    return value


def positive_ints(name: str, values: Sequence[int], allow_empty: bool = True) -> tuple[int, ...]:
    """``values`` as a tuple of ints >= 1, or a ``ValueError`` naming ``name``."""
    if isinstance(values, int):
        values = (values,)
    values = tuple(values)
    if (not values and not allow_empty) or not all(isinstance(v, int) and v >= 1 for v in values):
        raise ValueError(f"{name}={values!r} is invalid: expected a list of ints >= 1")
    return values


_is_wrapped = getattr(torch._C._functorch, "is_functorch_wrapped_tensor", lambda x: False)


def can_inspect_values(x: torch.Tensor) -> bool:
    """Whether value checks (NaN, one-hot) can run on ``x``: not under ``vmap``/``grad``
    transforms (TorchRL's GAE vmaps the critic) nor inside ``torch.compile``, where
    data-dependent control flow is not allowed; shape and dtype checks always run."""
    return not (torch.compiler.is_compiling() or _is_wrapped(x))


def _shape(tail: Sequence[int]) -> str:
    return "[*B, " + ", ".join(str(t) for t in tail) + "]" if tail else "[*B]"


def check_float_input(name: str, x: torch.Tensor, tail: Sequence[int]) -> None:
    """Raise unless ``x`` is a finite floating tensor of shape ``[*B, *tail]``.

    ``name`` (the tensordict key the input comes from) is in every message.
    """
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name!r} is a {type(x).__name__}: expected a tensor {_shape(tail)}")
    tail = tuple(tail)
    if x.ndim < len(tail) or tuple(x.shape[x.ndim - len(tail):]) != tail:
        raise ValueError(f"{name!r} has shape {list(x.shape)}: expected {_shape(tail)}")
    if not x.is_floating_point():
        raise TypeError(f"{name!r} has dtype {x.dtype}: expected a floating tensor {_shape(tail)}")
    # One reduction and one host read on the hot path (a sum is finite iff every term is,
    # barring float overflow, which the exact check below then rules in or out).
    # (detached: reading the sum of a tensor that requires grad is no part of its graph)
    total = float(x.detach().sum()) if can_inspect_values(x) else 0.0
    if not math.isfinite(total) and not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name!r} holds NaN or inf values: expected finite floats {_shape(tail)}")


def check_one_hot(name: str, x: torch.Tensor, n: int, dtype: torch.dtype) -> torch.Tensor:
    """``x`` as a ``dtype`` one-hot ``[*B, n]``.

    Floating inputs pass as they are (soft or interpolated one-hots are valid inputs);
    bool and integer inputs must be exact one-hots (each row one 1, zeros elsewhere), as
    torchrl's ``OneHot`` specs and ``OneHotCategorical`` produce, and are cast. Integer
    action *indices* (``[*B]`` or ``[*B, 1]``) raise: convert them with
    ``torch.nn.functional.one_hot``.
    """
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name!r} is a {type(x).__name__}: expected a one-hot tensor [*B, {n}]")
    if x.is_floating_point():
        check_float_input(name, x, (n,))
        return x
    if x.ndim == 0 or x.shape[-1] != n:
        raise ValueError(
            f"{name!r} has shape {list(x.shape)} and dtype {x.dtype}: expected a float one-hot "
            f"[*B, {n}] (action indices must be converted with torch.nn.functional.one_hot)"
        )
    if not can_inspect_values(x):
        return x.to(dtype)
    if x.dtype == torch.bool:
        ok = bool((x.sum(-1) == 1).all())
    else:
        ok = bool(((x == 0) | (x == 1)).all() and (x.sum(-1) == 1).all())
    if not ok:
        raise ValueError(
            f"{name!r} has dtype {x.dtype} but is not a one-hot: expected a float one-hot [*B, {n}] "
            "(a bool/integer input must hold exactly one 1 per row)"
        )
    return x.to(dtype)
