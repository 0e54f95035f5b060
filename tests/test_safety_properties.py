"""Property-based tests (hypothesis) of the PC's safety filter, and of the C controller's
own limits with the same request generator: over random limits, random request sequences
and random poses (inside the stop margin), every wrench the PC sends holds the invariants
docs/hardware.md states, whatever came before:

- no component above its limit, and no lateral force above the norm limit;
- no step away from zero larger than the rate limit (a step towards zero is free);
- no force pushing the tip further out of the workspace box when it is on or beyond a face.
"""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from peg_torchrl.robot.config import SafetyConfig
from peg_torchrl.robot.safety import SafetyFilter, SafetyStop

EPS = 1e-9
finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)


@st.composite
def configs(draw):
    down = draw(st.floats(1.0, 40.0))
    return SafetyConfig(
        max_down_force_n=down, max_up_force_n=draw(st.floats(1.0, 40.0)),
        max_lateral_force_n=draw(st.floats(0.5, 30.0)), max_torque_nm=draw(st.floats(0.05, 2.0)),
        max_force_rate_n_per_s=draw(st.floats(10.0, 5000.0)),
        max_torque_rate_nm_per_s=draw(st.floats(1.0, 100.0)),
        workspace_xy_mm=draw(st.floats(0.5, 10.0)), max_measured_force_n=draw(st.floats(down, 78.0)))


@st.composite
def steps(draw, config):
    c = config
    m = c.workspace_stop_margin_mm
    xy = st.floats(-c.workspace_xy_mm - m, c.workspace_xy_mm + m)
    # poses on the faces (and beyond them, within the stop margin) are drawn often
    face = st.sampled_from([c.workspace_xy_mm, -c.workspace_xy_mm, c.workspace_xy_mm + m / 2])
    z = st.one_of(st.floats(c.workspace_z_min_mm - m, c.workspace_z_max_mm + m),
                  st.sampled_from([c.workspace_z_min_mm, c.workspace_z_max_mm]))
    pose = [draw(st.one_of(xy, face)), draw(st.one_of(xy, face)), draw(z),
            draw(st.floats(-5.0, 5.0)), draw(st.floats(-5.0, 5.0)), 0.0]
    return [draw(finite) for _ in range(6)], pose


def towards_zero(w: float, last: float) -> bool:
    return min(0.0, last) - EPS <= w <= max(0.0, last) + EPS


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_every_sent_wrench_keeps_the_invariants(data):
    config = data.draw(configs())
    period = data.draw(st.sampled_from([0.01, 0.02, 0.004]))
    f = SafetyFilter(config, period)
    c = config
    last = [0.0] * 6
    for _ in range(data.draw(st.integers(1, 25))):
        request, pose = data.draw(steps(config))
        w = f(request, pose, [0.0] * 6)
        for i in range(6):
            assert f.low[i] - EPS <= w[i] <= f.high[i] + EPS, (i, w[i])
            step_ok = abs(w[i] - last[i]) <= f.max_delta[i] + EPS
            assert towards_zero(w[i], last[i]) or step_ok, (i, last[i], w[i])
        assert math.hypot(w[0], w[1]) <= c.max_lateral_force_n + EPS
        xy = c.workspace_xy_mm
        assert not (pose[0] >= xy and w[0] > 0) and not (pose[0] <= -xy and w[0] < 0)
        assert not (pose[1] >= xy and w[1] > 0) and not (pose[1] <= -xy and w[1] < 0)
        assert not (pose[2] >= c.workspace_z_max_mm and w[2] > 0)
        assert not (pose[2] <= c.workspace_z_min_mm and w[2] < 0)
        last = w
        if data.draw(st.integers(0, 9)) == 0:
            f.reset()  # a new episode: the rate limit starts from zero again
            last = [0.0] * 6


@settings(max_examples=100, deadline=None)
@given(config=configs(), extra=st.floats(0.01, 100.0))
def test_a_measurement_beyond_a_stop_limit_always_stops(config, extra):
    f = SafetyFilter(config, 0.01)
    with pytest.raises(SafetyStop):
        outside = config.workspace_xy_mm + config.workspace_stop_margin_mm + extra
        f([0.0] * 6, [outside, 0, 0, 0, 0, 0], [0.0] * 6)
    with pytest.raises(SafetyStop):
        f([0.0] * 6, [0.0] * 6, [0.0, 0.0, config.max_measured_force_n + extra, 0.0, 0.0, 0.0])
    with pytest.raises(SafetyStop, match="tilted"):
        f([0.0] * 6, [0.0, 0.0, 0.0, config.max_tilt_deg + extra, 0.0, 0.0], [0.0] * 6)


def test_the_rate_limit_can_no_longer_undo_the_workspace_zeroing():
    """The reported case: at x = 5.5 mm (beyond the +5 mm face) +10 N asked with a 500 N/s
    rate limit used to send +5 N outward while logging it as zeroed."""
    f = SafetyFilter(SafetyConfig(max_force_rate_n_per_s=500), 0.01)
    assert f([10.0, 0, 0, 0, 0, 0], [5.5, 0, 0, 0, 0, 0], [0.0] * 6)[0] == 0.0


def test_the_lateral_force_is_limited_as_a_norm():
    f = SafetyFilter(SafetyConfig(max_force_rate_n_per_s=1e5), 0.01)
    w = f([10.0, 10.0, 0, 0, 0, 0], [0.0] * 6, [0.0] * 6)
    assert math.hypot(w[0], w[1]) == pytest.approx(10.0) and w[0] == pytest.approx(w[1])


def test_a_down_force_limit_above_the_measured_force_stop_is_refused():
    with pytest.raises(ValueError, match=r"safety.max_down_force_n=70.0 is invalid: expected <= "
                                         r"safety.max_measured_force_n=60 N"):
        SafetyConfig(max_down_force_n=70.0)


# --- the same requests through the C controller's core (controller/, via ctypes) ----------------

CONTROLLER = __import__("pathlib").Path(__file__).resolve().parents[1] / "controller"


@pytest.fixture(scope="module")
def c_core(tmp_path_factory):
    import ctypes
    import shutil
    import subprocess

    if shutil.which("make") is None or shutil.which("cc") is None:
        pytest.skip("no C toolchain (.ci/run installs gcc and make)")
    build = tmp_path_factory.mktemp("controller")
    subprocess.run(["make", "-s", "-C", str(CONTROLLER), f"BUILD={build}", "harness"], check=True,
                   capture_output=True)
    lib = ctypes.CDLL(str(build / "libpegharness.so"))
    lib.peg_harness_run.restype = ctypes.c_int
    return lib


def run_c(lib, limits, requests):
    import ctypes

    n = len(requests)
    flat = (ctypes.c_double * (6 * n))(*[v for r in requests for v in r])
    refs = (ctypes.c_double * (6 * n))()
    hits = (ctypes.c_int * n)()
    rc = lib.peg_harness_run((ctypes.c_double * 4)(*limits), flat, n, refs, hits)
    assert rc == 0
    return [list(refs[6 * k:6 * k + 6]) for k in range(n)], list(hits)


@settings(max_examples=300, deadline=None)
@given(force=st.floats(0.5, 78.45), torque=st.floats(0.05, 10.0), force_rate=st.floats(10.0, 5000.0),
       torque_rate=st.floats(1.0, 100.0),
       requests=st.lists(st.lists(finite, min_size=6, max_size=6), min_size=1, max_size=25))
def test_the_c_controller_keeps_its_limits_for_any_request_sequence(c_core, force, torque, force_rate,
                                                                    torque_rate, requests):
    """The controller's own clamp and rate limit, independent of the PC: every reference's
    force and torque norms within their limits (so never more than the GP8's rated 78.45 N,
    whatever the direction), every step away from zero within the rate limit (from zero after
    the RESET), and LIMIT_HIT exactly when the request was not applied as sent."""
    refs, hits = run_c(c_core, (force, torque, force_rate, torque_rate), requests)
    step = [force_rate * 0.01] * 3 + [torque_rate * 0.01] * 3
    limit = [force] * 3 + [torque] * 3
    last = [0.0] * 6
    for request, ref, hit in zip(requests, refs, hits):
        assert math.hypot(*ref[:3]) <= force * (1 + 1e-12) + EPS
        assert math.hypot(*ref[3:]) <= torque * (1 + 1e-12) + EPS
        for i in range(6):
            assert abs(ref[i]) <= limit[i] + EPS
            within_step = abs(ref[i] - last[i]) <= step[i] + 1e-9 * max(1.0, step[i])
            assert towards_zero(ref[i], last[i]) or within_step
        assert bool(hit) == any(ref[i] != request[i] for i in range(6))
        last = ref
