"""A snapshot of the Hydra schemas, so that the command lines compose and check a config
without importing torch, TorchRL or MuJoCo (a typo is reported in well under 2 s).

The schemas themselves are generated from the classes' signatures
(:mod:`peg_torchrl.conf_schema`), which means importing those classes. This module writes
their structure (field names, types, defaults, :class:`~peg_torchrl.bounds.Bounds`, one
line of docstring) to ``conf/schemas.json`` and rebuilds equivalent dataclasses from it
with the standard library alone. A command checks the snapshot against the live schemas
once the heavy modules are imported anyway (:func:`check_current`), and a test keeps the
committed file current::

    python -m peg_torchrl.conf_snapshot --write   # after changing a default or a field
    python -m peg_torchrl.conf_snapshot --check
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import types
import typing
from functools import lru_cache
from pathlib import Path
from typing import Any, Optional

from peg_torchrl.bounds import _META_KEY as _BOUNDS_KEY
from peg_torchrl.bounds import Bounds

#: Where the snapshot ships: beside the YAML files (the ``peg_torchrl.conf`` package).
SNAPSHOT = Path(__file__).resolve().parent.parent / "conf" / "schemas.json"
_SCALARS = {"bool": bool, "int": int, "float": float, "str": str}


class StaleSnapshotError(RuntimeError):
    """The snapshot differs from the schemas the code defines."""


def snapshot_path() -> Path:
    """The installed ``schemas.json`` (the source tree's, in an editable install)."""
    if SNAPSHOT.is_file():
        return SNAPSHOT
    from importlib import resources

    return Path(str(resources.files("peg_torchrl.conf") / "schemas.json"))


# --- describe: live dataclasses -> JSON ----------------------------------------------------


def _class_id(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _encode_type(kind: Any, classes: dict) -> Any:
    if kind is Any:
        return "any"
    for name, scalar in _SCALARS.items():
        if kind is scalar:
            return name
    if dataclasses.is_dataclass(kind):
        _describe_class(kind, classes)
        return {"dataclass": _class_id(kind)}
    if kind in (list, tuple):
        return {"list": "any"}
    if kind is dict:
        return {"dict": "any"}
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin is dict and len(args) == 2:
        return {"dict": _encode_type(args[1], classes)}
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return {"optional": _encode_type(rest[0], classes)}
    if origin is list and len(args) == 1:
        return {"list": _encode_type(args[0], classes)}
    raise TypeError(f"a schema field type the snapshot cannot hold: {kind!r}")


def _encode_value(value: Any, classes: dict) -> Any:
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return {"list": [_encode_value(v, classes) for v in value]}
    if isinstance(value, dict):
        return {"dict": {str(k): _encode_value(v, classes) for k, v in value.items()}}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        _describe_class(type(value), classes)
        return {"instance": _class_id(type(value)),
                "fields": {f.name: _encode_value(getattr(value, f.name), classes)
                           for f in dataclasses.fields(value)}}
    raise TypeError(f"a schema default the snapshot cannot hold: {value!r}")


def _describe_class(cls: type, classes: dict) -> str:
    key = _class_id(cls)
    if key in classes:
        return key
    classes[key] = None  # reserved: a field may refer back to it
    hints = typing.get_type_hints(cls)
    fields = []
    for f in dataclasses.fields(cls):
        entry: dict[str, Any] = {"name": f.name, "type": _encode_type(hints.get(f.name, Any), classes)}
        if f.default is not dataclasses.MISSING:
            entry["default"] = _encode_value(f.default, classes)
        elif f.default_factory is not dataclasses.MISSING:
            entry["factory"] = _encode_value(f.default_factory(), classes)
        bounds = f.metadata.get(_BOUNDS_KEY)
        if bounds is not None:
            entry["bounds"] = {k: list(v) if isinstance(v, tuple) else v
                               for k, v in dataclasses.asdict(bounds).items() if v != getattr(Bounds, k)}
        fields.append(entry)
    classes[key] = {"name": cls.__name__, "module": cls.__module__,
                    "doc": (cls.__doc__ or "").strip().split("\n\n")[0], "fields": fields}
    return key


def describe(schemas: dict) -> dict:
    """The JSON snapshot of ``schemas`` (``(group, name) -> dataclass``, as
    :data:`peg_torchrl.conf_schema.SCHEMAS`)."""
    classes: dict[str, Any] = {}
    stored = [{"group": group, "name": name, "class": _describe_class(node, classes)}
              for (group, name), node in schemas.items()]
    return {"schemas": stored, "classes": dict(sorted(classes.items()))}


# --- rebuild: JSON -> equivalent dataclasses (standard library only) -----------------------


def _rebuild_all(data: dict) -> dict[str, type]:
    built: dict[str, type] = {}

    def cls_of(key: str) -> type:
        if key not in built:
            spec = data["classes"][key]
            fields = []
            for f in spec["fields"]:
                metadata = {_BOUNDS_KEY: Bounds(**{k: tuple(v) if isinstance(v, list) else v
                                                   for k, v in f["bounds"].items()})} if "bounds" in f else {}
                kind = type_of(f["type"])
                if "default" in f and not isinstance(f["default"], dict):
                    field = dataclasses.field(default=f["default"], metadata=metadata)
                elif "default" in f or "factory" in f:
                    encoded = f.get("factory", f.get("default"))
                    field = dataclasses.field(default_factory=lambda e=encoded: value_of(e),
                                              metadata=metadata)
                else:
                    field = dataclasses.field(metadata=metadata)
                fields.append((f["name"], kind, field))
            cls = dataclasses.make_dataclass(spec["name"], fields, kw_only=True,
                                             namespace={"__doc__": spec["doc"]})
            cls.__module__ = spec["module"]
            built[key] = cls
        return built[key]

    def type_of(encoded: Any) -> Any:
        if isinstance(encoded, str):
            return Any if encoded == "any" else _SCALARS[encoded]
        if "dataclass" in encoded:
            return cls_of(encoded["dataclass"])
        if "optional" in encoded:
            return Optional[type_of(encoded["optional"])]
        if "dict" in encoded:
            return dict[str, type_of(encoded["dict"])]
        return list[type_of(encoded["list"])]

    def value_of(encoded: Any) -> Any:
        if not isinstance(encoded, dict):
            return encoded
        if "list" in encoded:
            return [value_of(v) for v in encoded["list"]]
        if "dict" in encoded:
            return {k: value_of(v) for k, v in encoded["dict"].items()}
        return cls_of(encoded["instance"])(**{k: value_of(v) for k, v in encoded["fields"].items()})

    for key in data["classes"]:
        cls_of(key)
    return built


@lru_cache(maxsize=1)
def load_snapshot() -> dict:
    """The shipped snapshot (parsed JSON)."""
    return json.loads(snapshot_path().read_text())


def rebuild(data: Optional[dict] = None) -> dict:
    """``(group, name) -> dataclass`` from a snapshot (default: the shipped one)."""
    data = load_snapshot() if data is None else data
    built = _rebuild_all(data)
    return {(entry["group"], entry["name"]): built[entry["class"]] for entry in data["schemas"]}


def register() -> None:
    """Store the snapshot's schemas in Hydra's ConfigStore as ``<choice>_schema`` (what
    :func:`peg_torchrl.conf_schema.register` stores from the live classes), and register
    the ``${available_cores:}`` resolver."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    from peg_torchrl.cores import available_cores

    OmegaConf.register_new_resolver("available_cores", available_cores, replace=True)
    cs = ConfigStore.instance()
    for (group, name), node in rebuild().items():
        if group is None:  # a primary config's schema: <name>_schema
            cs.store(name=f"{name}_schema", node=node)
        else:  # a group choice's: _schemas/<group>/<choice>, out of the choices
            cs.store(group=f"_schemas/{group}", name=name, node=node)


def check_current() -> None:
    """Raise :class:`StaleSnapshotError` when the shipped snapshot is not the live
    schemas' (imports the classes: call it once the heavy modules are loaded anyway)."""
    from peg_torchrl.conf_schema import SCHEMAS

    if describe(SCHEMAS) != load_snapshot():
        raise StaleSnapshotError(
            f"the config schemas in {snapshot_path()} are older than the code's: run "
            "`python -m peg_torchrl.conf_snapshot --write` (after changing a default or a field)")


def main(argv: Optional[list[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m peg_torchrl.conf_snapshot",
                                     description=__doc__.split("\n\n")[0])
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--write", action="store_true", help=f"write {SNAPSHOT}")
    action.add_argument("--check", action="store_true", help="exit 1 when the snapshot is stale")
    args = parser.parse_args(argv)
    from peg_torchrl.conf_schema import SCHEMAS

    text = json.dumps(describe(SCHEMAS), indent=1, ensure_ascii=False) + "\n"
    if args.write:
        SNAPSHOT.write_text(text)
        print(f"wrote {SNAPSHOT}")
        return 0
    current = SNAPSHOT.read_text() == text
    print(f"{SNAPSHOT}: {'current' if current else 'stale: run with --write'}")
    return 0 if current else 1


if __name__ == "__main__":
    sys.exit(main())
