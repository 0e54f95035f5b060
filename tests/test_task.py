"""The dm_control task: determinism, start distribution, flags, units, expert, health."""

import unittest

import numpy as np
import pytest
from dm_env import test_utils

from peg_torchrl.envs import ScriptedExpert, load
from peg_torchrl.envs.actions import PegAction


def run(env, policy, max_steps=None):
    ts = env.reset()
    steps = [ts]
    while not ts.last() and (max_steps is None or len(steps) <= max_steps):
        ts = env.step(policy(ts))
        steps.append(ts)
    return steps


def test_same_seed_same_trajectory():
    trajs = []
    for _ in range(2):
        env = load(clearance_um=25.0, seed=3, time_limit_s=0.5)
        expert = ScriptedExpert()
        trajs.append(np.array([ts.observation["pose"] for ts in run(env, expert.act)]))
    np.testing.assert_array_equal(trajs[0], trajs[1])
    other = load(clearance_um=25.0, seed=4, time_limit_s=0.5)
    assert not np.allclose(other.reset().observation["pose"], trajs[0][0])


def test_start_distribution_bounds():
    env = load(seed=0, xy_range_mm=0.8, tilt_range_deg=1.5, height_mm=1.0)
    poses = np.array([env.reset().observation["pose"] for _ in range(40)])
    assert np.all(np.abs(poses[:, :2]) <= 0.8 + 1e-6)
    assert np.all(np.abs(poses[:, 3:5]) <= 1.5 + 1e-3)
    assert np.allclose(poses[:, 2], 1.0, atol=1e-6)
    assert np.all(np.abs(poses[:, 5]) < 0.05)  # yaw range 0: only the Euler coupling
    # The draws cover the range, not a corner of it.
    assert np.abs(poses[:, :2]).max() > 0.6 and np.abs(poses[:, 3:5]).max() > 1.2


def test_success_terminates_with_discount_zero_and_reports_time():
    env = load(clearance_um=50.0, seed=0, tilt_range_deg=0.5)
    steps = run(env, lambda ts: PegAction.PUSH)
    last = steps[-1]
    assert last.last() and last.discount == 0.0
    assert env.task.success
    t = env.task.insertion_time_s
    assert t == pytest.approx(0.01 * (len(steps) - 1))
    # 1 mm of free fall + 19.5 mm at 10 N / (10 N / 3 mm/s) = 3 mm/s: about 6.8 s.
    assert 6.0 < t < 9.0
    assert last.observation["pose"][2] <= -19.5
    assert last.observation["depth"][0] == pytest.approx(-last.observation["pose"][2])
    assert last.reward == pytest.approx(-0.01 + 10.0)


def test_time_limit_truncates_with_discount_one():
    env = load(clearance_um=50.0, seed=0, time_limit_s=0.2)
    steps = run(env, lambda ts: PegAction.IDLE)
    assert len(steps) == 21
    assert steps[-1].last() and steps[-1].discount == 1.0
    assert not env.task.success and env.task.insertion_time_s is None
    assert steps[-1].reward == pytest.approx(-0.01)


def test_units_of_pose_and_wrench():
    env = load(clearance_um=50.0, seed=1, tilt_range_deg=0.0, xy_range_mm=0.0)
    ts = env.reset()
    np.testing.assert_allclose(ts.observation["pose"], [0, 0, 1.0, 0, 0, 0], atol=1e-9)
    # Free fall at 10 N against the z damper: 3 mm/s, i.e. 0.03 mm per 10 ms step.
    for _ in range(20):
        ts = env.step(PegAction.PUSH)
    dz = ts.observation["pose"][2]
    ts2 = env.step(PegAction.PUSH)
    assert ts2.observation["pose"][2] - dz == pytest.approx(-0.03, rel=0.05)
    np.testing.assert_allclose(ts2.observation["commanded_wrench"], [0, 0, -10, 0, 0, 0])
    # Resting on the hole bottom, the wrist sensor carries the 10 N push: Fz ~ +10 N.
    run(env, lambda ts: PegAction.PUSH)
    assert env.task.success
    env2 = load(clearance_um=50.0, seed=1, tilt_range_deg=0.0, xy_range_mm=0.0, hole_depth_mm=5.0,
                success_tolerance_mm=0.01)
    run(env2, lambda ts: PegAction.PUSH)
    for _ in range(30):
        env2.physics.step(20)
    wrench = env2.physics.wrist_wrench()
    assert wrench[2] == pytest.approx(10.0, rel=0.05)


def test_expert_succeeds_on_easy_starts():
    for seed in range(3):
        env = load(clearance_um=50.0, seed=seed)
        expert = ScriptedExpert()
        run(env, expert.act)
        assert env.task.success, f"seed {seed}"


def test_round_hole_accepts_the_peg():
    env = load(clearance_um=50.0, seed=0, hole_shape="round", tilt_range_deg=0.5)
    run(env, lambda ts: PegAction.PUSH)
    assert env.task.success


def test_physics_failure_ends_the_episode_with_a_flag():
    # A penetration bound below what contact produces turns the first contact into a failure.
    env = load(clearance_um=6.0, seed=0, max_penetration_um=1e-4)
    steps = run(env, lambda ts: PegAction.PUSH)
    last = steps[-1]
    assert last.last() and last.discount == 1.0  # truncated, not a success
    assert last.observation["physics_error"][0] == 1.0
    assert not env.task.success
    assert all(ts.observation["physics_error"][0] == 0.0 for ts in steps[:-1])


def test_non_finite_state_ends_the_episode_with_a_flag():
    env = load(clearance_um=50.0, seed=0)
    env.reset()
    for _ in range(5):
        env.step(PegAction.PUSH)
    env.physics.data.ptr.qvel[0] = np.nan  # what a diverging solver leaves behind
    ts = env.step(PegAction.PUSH)
    assert ts.last() and ts.discount == 1.0
    assert ts.observation["physics_error"][0] == 1.0
    assert not env.task.success


def test_static_contact_appears_exactly_when_offset_exceeds_the_gap():
    """Peg aligned 5 mm deep in a 6 µm hole: no contact until the side gap (3 µm) closes."""
    env = load(clearance_um=6.0, seed=0)
    env.reset()
    physics = env.physics
    for offset_um, expect in ((2.5, False), (3.5, True)):
        physics.set_joint_positions(np.array([offset_um * 1e-6, 0, -5e-3, 0, 0, 0]))
        physics.forward()
        assert (physics.data.ncon > 0) == expect, offset_um


class TestDmEnvInterface(test_utils.EnvironmentTestMixin, unittest.TestCase):
    def make_object_under_test(self):
        return load(clearance_um=25.0, seed=0, time_limit_s=0.3)

    def make_action_sequence(self):
        for i in range(60):
            yield np.int64(i % 4)


class TestDmEnvInterfaceWrench(test_utils.EnvironmentTestMixin, unittest.TestCase):
    def make_object_under_test(self):
        return load(clearance_um=25.0, seed=0, time_limit_s=0.3, mode="wrench")


def test_expert_backs_off_and_wiggles_on_a_stall():
    expert = ScriptedExpert(stall_window_s=0.05, stall_progress_mm=0.02, backoff_s=0.03,
                            calm_after_s=0.1)
    z = 1.0
    actions = []
    for step in range(30):
        if step < 10:
            z -= 0.03  # moving at 3 mm/s: no stall
        actions.append(expert.act_on_z(z))  # afterwards stuck
    assert actions[:10] == [PegAction.PUSH] * 10
    first_wiggle = actions.index(PegAction.WIGGLE)
    assert 10 <= first_wiggle <= 16
    assert actions[first_wiggle:first_wiggle + 3] == [PegAction.WIGGLE] * 3
    assert actions[first_wiggle + 3] == PegAction.PUSH_WIGGLE
    expert.reset()
    assert expert.act_on_z(0.0) == PegAction.PUSH
