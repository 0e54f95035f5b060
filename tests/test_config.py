"""Bad geometry and physics values of the simulated task (``SimTaskConfig``) fail at
construction with the field, value and range."""

import pytest

from peg_torchrl.envs import load
from peg_torchrl.envs.config import SimTaskConfig as TaskConfig


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"clearance_um": 0.0}, "geometry.clearance_um"),
        ({"clearance_um": -6.0}, "geometry.clearance_um"),  # peg wider than the hole
        ({"hole_depth_mm": 0.0}, "geometry.hole_depth_mm"),
        ({"hole_depth_mm": -20.0}, "geometry.hole_depth_mm"),
        ({"hole_shape": "hexagon"}, "geometry.hole_shape"),
        ({"timeconst_s": 0.0002}, "contact.timeconst_s"),  # < 2 x 0.125 ms
        ({"tilt_range_deg": 90.0}, "start.tilt_range_deg"),
        ({"tilt_range_deg": -1.0}, "start.tilt_range_deg"),
        ({"timestep_s": 0.0003}, "contact.timestep_s"),  # does not divide 10 ms
        ({"friction": 0.0}, "contact.friction"),
        ({"chamfer_mm": 25.0}, "geometry.chamfer_mm"),
        ({"mode": "joystick"}, "actions.mode"),
    ],
)
def test_invalid_values_name_field_and_value(overrides, field):
    with pytest.raises(ValueError) as info:
        TaskConfig.from_overrides(**overrides)
    message = str(info.value)
    assert field in message
    assert repr(next(iter(overrides.values()))) in message
    assert "expected" in message


def test_load_validates_before_building():
    with pytest.raises(ValueError, match="geometry.clearance_um"):
        load(clearance_um=-1.0)


def test_unknown_parameter_is_refused():
    with pytest.raises(ValueError, match="unknown task parameter 'frction'"):
        TaskConfig.from_overrides(frction=0.2)
    with pytest.raises(ValueError, match="unknown field"):
        TaskConfig.from_overrides(contact={"frction": 0.2})


def test_flat_and_group_overrides_agree():
    a = TaskConfig.from_overrides(friction=0.2, tilt_range_deg=1.0)
    b = TaskConfig.from_overrides(contact={"friction": 0.2}, start={"tilt_range_deg": 1.0})
    assert a == b
    assert a.contact.friction == 0.2 and a.start.tilt_range_deg == 1.0
    c = TaskConfig.from_overrides(base=a, clearance_um=25.0)
    assert c.contact.friction == 0.2 and c.geometry.clearance_um == 25.0


def test_timeconst_defaults_to_twice_the_timestep():
    cfg = TaskConfig.from_overrides(timestep_s=0.0005, timeconst_s=None)
    assert cfg.contact.effective_timeconst_s == pytest.approx(0.001)
    assert cfg.n_substeps == 20
    assert TaskConfig().contact.effective_timeconst_s == pytest.approx(0.0005)


def test_start_presets():
    cfg = TaskConfig.from_overrides(start="paper")
    assert cfg.start.tilt_range_deg == 2.0 and cfg.start.xy_range_mm == 1.0
    assert TaskConfig.from_overrides(start="aligned").start.tilt_range_deg == 0.0
    with pytest.raises(ValueError, match="start='steep' is invalid"):
        TaskConfig.from_overrides(start="steep")
