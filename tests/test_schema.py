"""Configs generated from signatures (peg_torchrl.schema) and declarative field bounds
(peg_torchrl.bounds): types, defaults, validation messages, Hydra composition."""

import dataclasses
import doctest
from typing import Optional

import pytest
from omegaconf import OmegaConf
from omegaconf.errors import ValidationError

import peg_torchrl.bounds
import peg_torchrl.schema
from peg_torchrl.bounds import Bounds, bounded, from_mapping, validate, validate_mapping
from peg_torchrl.schema import signature_config


@pytest.mark.parametrize("module", [peg_torchrl.bounds, peg_torchrl.schema])
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def build(spec, *, hidden=(64, 64), rate: float = 0.1, width: Optional[int] = None, name: str = "x",
          key=("next", "reward"), **rest):
    return spec, hidden, rate, width, name


def test_fields_types_and_defaults_come_from_the_signature():
    cfg = signature_config(build, partial=True, exclude=("spec",), path="pkg.build")
    assert [f.name for f in dataclasses.fields(cfg)] == ["_target_", "_partial_", "hidden", "rate", "width",
                                                        "name", "key"]
    node = OmegaConf.structured(cfg)
    assert node._target_ == "pkg.build" and node.hidden == [64, 64] and node.width is None
    node.width = 3
    with pytest.raises(ValidationError):
        node.rate = "fast"  # typed from the annotation
    assert cfg().hidden is not cfg().hidden  # a fresh list per instance
    only = signature_config(build, fields=("rate",))
    assert [f.name for f in dataclasses.fields(only)] == ["_target_", "rate"]
    with pytest.raises(TypeError, match="no parameter"):
        signature_config(build, fields=("nope",))
    with pytest.raises(TypeError, match="has no default"):
        signature_config(build, fields=("spec",))


def test_bounds_on_generated_fields_are_checked_on_a_composed_mapping():
    cfg = signature_config(build, exclude=("spec",), bounds={"rate": dict(gt=0, le=1, unit="1/s")})
    validate_mapping(OmegaConf.structured(cfg), cfg, "algo")
    with pytest.raises(ValueError, match=r"algo.rate=2.0 is invalid: expected in \(0, 1\] 1/s"):
        validate_mapping({"rate": 2.0}, cfg, "algo")


@dataclasses.dataclass
class Inner:
    n: int = bounded(3, ge=1, integer=True, unit="steps")


@dataclasses.dataclass
class Outer:
    mode: str = bounded("a", choices=("a", "b"))
    scale: Optional[float] = bounded(None, gt=0, optional=True)
    inner: Inner = dataclasses.field(default_factory=Inner)

    def __post_init__(self):
        validate(self, "outer")


@pytest.mark.parametrize("kwargs, message", [
    ({"mode": "c"}, r"outer.mode='c' is invalid: expected one of \('a', 'b'\)"),
    ({"scale": 0.0}, r"outer.scale=0.0 is invalid: expected > 0 or None"),
    ({"scale": float("nan")}, r"outer.scale=nan is invalid"),
    ({"scale": True}, r"outer.scale=True is invalid"),
])
def test_a_bad_value_names_the_field_the_value_and_the_range(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Outer(**kwargs)


def test_nested_mappings_and_from_mapping():
    with pytest.raises(ValueError, match=r"outer.inner.n=0 is invalid: expected an integer >= 1 steps"):
        validate_mapping({"inner": {"n": 0}}, Outer, "outer")
    with pytest.raises(ValueError, match=r"outer.inner.n=2.5 is invalid"):
        validate_mapping({"inner": {"n": 2.5}}, Outer, "outer")
    assert from_mapping(Inner, None, "inner") == Inner() and from_mapping(Inner, {"n": 5}, "inner").n == 5
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['m'\] in inner"):
        from_mapping(Inner, {"m": 1}, "inner")
    assert Bounds(ge=0, lt=90, unit="deg").expected() == "in [0, 90) deg"
