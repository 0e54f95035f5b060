"""The task contract: one definition of the peg-in-hole episode, of what the env observes
and takes, and of how a seed becomes the task's random streams.

The dm_control :class:`~peg_torchrl.envs.task.PegInsertion`, the batched
:class:`~peg_torchrl.envs.torchrl_env.PegInHoleEnv` and the robot's
:class:`~peg_torchrl.envs.hardware.HardwareEnv` all use it; none restates it.

- :class:`EpisodeRules`: success (the tip within ``success_tolerance_mm`` of the hole
  bottom), the failure rule (solver failure or wall penetration above
  ``max_penetration_um``; on the robot a controller fault or a safety stop), termination
  (success) and truncation (the time limit first, then a failure), the task reward and the
  insertion time.
- :data:`RAW_OBS_SHAPES`, :func:`raw_observation`, :func:`wrench_bounds`: the raw
  observation (``pose`` mm/deg, ``wrench`` N/N·m, ``depth`` mm, ``commanded_wrench``,
  ``penetration_um``, ``physics_error``) and the bounds of a wrench action; their TorchRL
  specs are :func:`peg_torchrl.envs.specs.make_specs`.
- :func:`simulation_rngs`, :func:`seeded_rng`: the task RNGs (start pose, wiggle torques).

It imports numpy but neither torch nor MuJoCo: the controller emulator uses it too.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Optional

import numpy as np

from peg_torchrl.envs.config import ActionConfig, TaskConfig

#: Raw observation key -> shape, in the order the env writes them.
RAW_OBS_SHAPES: dict[str, tuple[int, ...]] = OrderedDict(
    pose=(6,), wrench=(6,), depth=(1,), commanded_wrench=(6,), penetration_um=(1,), physics_error=(1,))
RAW_KEYS = tuple(RAW_OBS_SHAPES)


class EpisodeRules:
    """The episode of a :class:`~peg_torchrl.envs.config.TaskConfig` (or a
    :class:`~peg_torchrl.envs.config.SimTaskConfig`: only its contract part is read).

    Attributes:
        dt: control period, s.
        max_steps: control steps in the time limit (``time_limit_s / dt``, up to rounding).
        success_depth_mm: insertion depth that counts as success, mm.
    """

    def __init__(self, config: TaskConfig):
        e = config.episode
        self.dt = e.control_timestep_s
        self.time_limit_s = e.time_limit_s
        self.max_steps = e.max_steps
        self.success_depth_mm = config.geometry.hole_depth_mm - e.success_tolerance_mm
        self.max_penetration_um = e.max_penetration_um
        self.step_reward = -e.time_cost_per_s * e.control_timestep_s
        self.success_bonus = e.success_bonus

    # Every rule takes scalars or arrays (one entry per simulation of a batch) and applies
    # the same IEEE operations to either: the dm_control task, the batched simulations
    # and the robot env get bit-identical results.
    def failed(self, fault, penetration_um=0.0):
        """A physics failure ends the episode: ``fault`` (solver failure, controller fault,
        safety stop) or a wall penetration above ``max_penetration_um``."""
        return np.logical_or(fault, np.greater(penetration_um, self.max_penetration_um))

    def succeeded(self, depth_mm, failed):
        """Success: the tip at ``success_depth_mm`` or deeper, without a failure."""
        return np.logical_and(np.logical_not(failed), np.greater_equal(depth_mm, self.success_depth_mm))

    def reward(self, success):
        """Task reward of one step: ``-time_cost_per_s * dt``, plus the bonus on success."""
        return self.step_reward + np.where(success, self.success_bonus, 0.0)

    def end(self, steps, success, failed):
        """``(terminated, truncated)`` after ``steps`` control steps: truncated at the time
        limit (also when it coincides with success, as dm_control does), terminated on
        success, truncated on a failure."""
        at_limit = np.greater_equal(steps, self.max_steps)
        terminated = np.logical_and(np.logical_not(at_limit), success)
        truncated = np.logical_or(at_limit, np.logical_and(np.logical_not(success), failed))
        return terminated, truncated

    def insertion_time_s(self, steps):
        """Time to success after ``steps`` control steps, s."""
        return steps * self.dt


def depth_mm(z_mm):
    """Insertion depth of the tip at height ``z_mm`` (hole frame), mm: 0 while above
    (a scalar, or an array of them)."""
    depth = np.negative(z_mm)
    return np.where(depth > 0.0, depth, 0.0)  # what max(0.0, -z) gives, -0.0 included


def raw_observation(pose, wrench, commanded_wrench, penetration_um: float,
                    physics_error: bool) -> OrderedDict:
    """The raw observation (float64 arrays, :data:`RAW_OBS_SHAPES`); ``depth`` from the
    pose's z."""
    pose = np.asarray(pose, dtype=np.float64)
    obs = OrderedDict()
    obs["pose"] = pose
    obs["wrench"] = np.asarray(wrench, dtype=np.float64)
    obs["depth"] = np.array([depth_mm(float(pose[2]))])
    obs["commanded_wrench"] = np.asarray(commanded_wrench, dtype=np.float64)
    obs["penetration_um"] = np.array([float(penetration_um)])
    obs["physics_error"] = np.array([1.0 if physics_error else 0.0])
    return obs


def wrench_bounds(actions: ActionConfig) -> np.ndarray:
    """Upper bounds of a wrench action [Fx, Fy, Fz (N), Mx, My, Mz (N·m)] (lower: minus)."""
    f, t = actions.max_force_n, actions.max_torque_nm
    return np.array([f, f, f, t, t, t], dtype=np.float64)


def simulation_rngs(seed: Optional[int], n: int) -> list[np.random.RandomState]:
    """The task RNGs of ``n`` simulations seeded together: independent streams spawned
    from ``SeedSequence(seed)`` (simulation ``i`` gets stream ``i``)."""
    return [np.random.RandomState(np.random.MT19937(s)) for s in np.random.SeedSequence(seed).spawn(n)]


def seeded_rng(seed: Optional[int]) -> np.random.RandomState:
    """The task RNG of one env seeded ``seed`` (the first of :func:`simulation_rngs`): the
    sim and the robot draw the same starts and wiggle torques from it."""
    return simulation_rngs(seed, 1)[0]
