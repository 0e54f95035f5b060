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


@pytest.mark.parametrize("shape", ["square", "round"])
def test_the_start_range_is_bounded_by_the_models_block(shape):
    """``start.xy_range_mm`` reaches at most where the upright peg is still wholly over the
    compiled model's block (its top face's half width read from the MJCF), and that edge
    is accepted; a micrometre more is refused naming the field, the value and the range."""
    import math

    import mujoco

    from peg_torchrl.envs.model import HOLE_PREFIX, build_mjcf

    task = TaskConfig.from_overrides(hole_shape=shape)
    model = mujoco.MjModel.from_xml_string(build_mjcf(task).to_xml_string())
    blocks = [model.geom(i) for i in range(model.ngeom) if model.geom(i).name.startswith(HOLE_PREFIX)]
    top = [g for g in blocks if abs(g.pos[2] + g.size[2]) < 1e-12]  # geoms whose top is z = 0
    half_width_mm = 1e3 * max(g.pos[0] + g.size[0] for g in top if abs(g.pos[1]) < 1e-12)
    assert half_width_mm == pytest.approx(task.geometry.block_half_width_mm, abs=1e-9)
    reach = half_width_mm - 0.5 * task.geometry.peg_width_mm
    limit = task.geometry.max_start_offset_mm
    assert limit <= (reach / math.sqrt(2.0) if shape == "round" else reach) < limit + 1e-3
    assert TaskConfig.from_overrides(hole_shape=shape, xy_range_mm=limit).start.xy_range_mm == limit
    for bad in (limit + 1e-3, 1e6):
        with pytest.raises(ValueError) as info:
            TaskConfig.from_overrides(hole_shape=shape, xy_range_mm=bad)
        expected = f"start.xy_range_mm={bad!r} is invalid: expected in [0, {limit:g}] mm"
        assert str(info.value).startswith(expected), str(info.value)
    wider = TaskConfig.from_overrides(hole_shape=shape, block_margin_mm=30.0)
    assert wider.geometry.max_start_offset_mm > limit + 10.0  # a 15 mm wider margin: farther starts


def test_a_latency_at_which_no_command_is_applied_is_refused():
    """``robot.latency_periods`` (and a randomised high end) at most the episode's control
    steps less one: 2999 for 30 s at 10 ms, 49 for a 0.5 s episode."""
    steps = TaskConfig().episode.max_steps
    assert steps == 3000
    assert TaskConfig.from_overrides(latency_periods=steps - 1).robot.latency_periods == 2999
    ranged = TaskConfig.from_overrides(randomize={"latency_periods": [0, 2999]})
    assert ranged.randomize.latency_periods == [0, 2999]
    with pytest.raises(ValueError, match=r"^robot.latency_periods=3000 is invalid: expected an integer in "
                                         r"0..2999 control periods \(fewer than the episode's 3000"):
        TaskConfig.from_overrides(latency_periods=3000)
    with pytest.raises(ValueError, match=r"^randomize.latency_periods=\[0, 100000\] is invalid: expected "
                                         r"\[low, high\] with high <= 2999 control periods"):
        TaskConfig.from_overrides(randomize={"latency_periods": [0, 100000]})
    short = dict(time_limit_s=0.5)
    assert TaskConfig.from_overrides(**short, latency_periods=49).robot.latency_periods == 49
    with pytest.raises(ValueError, match=r"latency_periods=50 is invalid: expected an integer in 0\.\.49 "):
        TaskConfig.from_overrides(**short, latency_periods=50)
