"""Hydra structured configs generated from a callable's signature, so that a parameter's
default lives in one place: the signature of the class or builder the config builds.

:func:`signature_config` returns a dataclass with ``_target_`` (and ``_partial_``) and one
field per chosen keyword parameter, typed from the annotation (a ``Sequence[int]`` becomes
a ``list[int]``) and defaulting to the signature's default. Only the standard library is
imported: the schemas sit beside their classes in every layer.

Example:
    >>> def make_net(spec, *, hidden=(64, 64), activation: str = "tanh"): ...
    >>> NetConfig = signature_config(make_net, name="NetConfig", partial=True, exclude=("spec",))
    >>> NetConfig()
    NetConfig(_target_='peg_torchrl.schema.make_net', _partial_=True, hidden=[64, 64], activation='tanh')
"""

from __future__ import annotations

import collections.abc
import dataclasses
import inspect
import types
import typing
from typing import Any, Optional, Union

from peg_torchrl.bounds import _META_KEY as _BOUNDS_KEY
from peg_torchrl.bounds import Bounds

_SCALARS = (bool, int, float, str)


def _field_type(annotation: Any) -> Any:
    """An OmegaConf-compatible type for ``annotation`` (``Any`` where there is none)."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation in _SCALARS or dataclasses.is_dataclass(annotation):
        return annotation
    if origin in (Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1 and _field_type(rest[0]) is not Any:
            return Optional[_field_type(rest[0])]
        return Any
    if origin in (list, tuple, collections.abc.Sequence) and args and args[0] in _SCALARS:
        return list[args[0]]
    return Any


def _field_default(value: Any, metadata: dict) -> dataclasses.Field:
    if isinstance(value, (list, tuple)):
        return dataclasses.field(default_factory=lambda v=tuple(value): list(v), metadata=metadata)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.field(default_factory=lambda v=value: dataclasses.replace(v), metadata=metadata)
    return dataclasses.field(default=value, metadata=metadata)


def signature_config(target: Any, *, name: Optional[str] = None, path: Optional[str] = None,
                     partial: bool = False, fields: Optional[tuple[str, ...]] = None,
                     exclude: tuple[str, ...] = (), types: Optional[dict[str, type]] = None,
                     bases: tuple[type, ...] = (), bounds: Optional[dict[str, dict]] = None,
                     doc: Optional[str] = None) -> type:
    """A dataclass config of ``target``'s keyword parameters.

    Args:
        target: a class or function (its ``__init__`` / signature is read).
        name: the dataclass's name (default ``<Target>Config``).
        path: the ``_target_`` (default ``module.qualname``; a public re-export such as
            ``peg_torchrl.modules.make_conv_actor`` keeps saved configs valid).
        partial: add ``_partial_: true`` (the caller passes the remaining arguments).
        fields: the parameters to expose, in this order (default: every parameter with a
            default, minus ``exclude``; ``*args``/``**kwargs`` never).
        types: field types that replace the annotation's (a dataclass type: its default
            instance replaces a ``None`` default).
        bases: dataclasses whose fields come first (a schema shared by several targets).
        bounds: field -> keyword arguments of :class:`peg_torchrl.bounds.Bounds`, checked
            by :func:`peg_torchrl.bounds.validate_mapping` before the target is built.
        doc: the dataclass's docstring (default: the first line of ``target``'s).
    """
    sig = inspect.signature(target)
    hints = typing.get_type_hints(target.__init__ if inspect.isclass(target) else target)
    params = [p for p in sig.parameters.values()
              if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and p.name not in exclude]
    if fields is None:
        params = [p for p in params if p.default is not p.empty]
    else:
        by_name = {p.name: p for p in params}
        missing = [f for f in fields if f not in by_name]
        if missing:
            raise TypeError(f"{target.__qualname__} has no parameter(s) {missing}")
        params = [by_name[f] for f in fields]
    types = dict(types or {})
    path = path or f"{target.__module__}.{target.__qualname__}"
    spec: list[tuple] = [("_target_", str, dataclasses.field(default=path))]
    if partial:
        spec.append(("_partial_", bool, dataclasses.field(default=True)))
    for p in params:
        if p.default is p.empty:
            raise TypeError(f"{target.__qualname__}({p.name}) has no default: exclude it or give one")
        kind = types.get(p.name, _field_type(hints.get(p.name, Any)))
        default = p.default
        metadata = {_BOUNDS_KEY: Bounds(**bounds[p.name])} if p.name in (bounds or {}) else {}
        if default is None and dataclasses.is_dataclass(kind):
            field = dataclasses.field(default_factory=kind, metadata=metadata)
        else:
            field = _field_default(default, metadata)
        spec.append((p.name, kind, field))
    summary = doc or (inspect.getdoc(target) or "").split("\n\n")[0]
    cls = dataclasses.make_dataclass(name or f"{target.__name__.strip('_').title().replace('_', '')}Config",
                                     spec, bases=bases, namespace={"__doc__": summary})
    cls.__module__ = target.__module__
    return cls
