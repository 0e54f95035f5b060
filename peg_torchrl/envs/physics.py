"""``PegInHolePhysics``: named accessors in task units (mm, deg, N, N·m, µm)."""

from __future__ import annotations

import math

import numpy as np
from dm_control import mujoco
from mujoco import mjtWarning

from peg_torchrl.envs.contract import depth_mm
from peg_torchrl.envs.model import JOINTS

#: The MuJoCo warnings that mean the physics failed (MuJoCo resets the state after them).
FAILURE_WARNINGS = np.array(
    [int(mjtWarning.mjWARN_BADQACC), int(mjtWarning.mjWARN_BADQPOS), int(mjtWarning.mjWARN_BADQVEL)]
)


def rpy_deg(xmat) -> tuple[float, float, float]:
    """Roll, pitch, yaw (R = Rz·Ry·Rx), degrees, of a row-major rotation matrix (9,).
    Scalar math: ~5x faster than numpy on one matrix, and the one definition both the
    dm_control task and the batched simulations use (bit-identical poses)."""
    r = xmat.tolist()
    return (math.degrees(math.atan2(r[7], r[8])),
            math.degrees(math.asin(min(1.0, max(-1.0, -r[6])))),
            math.degrees(math.atan2(r[3], r[0])))


def penetration_from_contacts_um(contacts: np.ndarray) -> np.ndarray:
    """Deepest contact penetration, µm (0 without contacts), from ``peg_contacts`` sensor
    readings ``(..., slots, 5)`` (:data:`~peg_torchrl.envs.model.CONTACT_SLOT`)."""
    found, dist = contacts[..., 0, 0], contacts[..., 0, 4]
    depth = -1e6 * dist
    return np.where((found > 0) & (depth > 0.0), depth, 0.0)  # max(0, -1e6 dist) when found


def normal_force_from_contacts_n(contacts: np.ndarray) -> np.ndarray:
    """Total normal force of the peg's contacts, N, from ``peg_contacts`` readings
    ``(..., slots, 5)`` (the slots hold the first ``found`` contacts, deepest first)."""
    slots = contacts.shape[-2]
    found = contacts[..., 0, 0]
    used = np.arange(slots) < found[..., None]
    return np.where(used, np.abs(contacts[..., 1]), 0.0).sum(-1)


def state_failed(warning_counts: np.ndarray, previous_counts: np.ndarray, qpos: np.ndarray) -> np.ndarray:
    """The physics failed since the last check: a :data:`FAILURE_WARNINGS` count rose, or
    the state is not finite (MuJoCo resets the state on such warnings: its values are
    garbage). Per simulation over the last axis (``(..., warnings)``, ``(..., nq)``); one
    sum is finite iff every entry is (an overflow to inf only errs on the safe side)."""
    return (warning_counts > previous_counts).any(axis=-1) | ~np.isfinite(qpos.sum(axis=-1))


class PegInHolePhysics(mujoco.Physics):
    """Physics of the peg-in-hole task.

    The hole frame is the world frame: its top surface is z = 0 and its axis is z, so the
    tip's z is negative once the peg is in. Solver warnings do not raise: the task reads
    :meth:`solver_failed` after each control step and ends the episode with a flag.
    """

    def _reload_from_data(self, data):
        super()._reload_from_data(data)
        model = self.model.ptr
        self._tip_id = model.site("tip").id
        self._wrist_force_adr = model.sensor("wrist_force").adr[0]
        self._wrist_torque_adr = model.sensor("wrist_torque").adr[0]
        self._qpos_adr = np.array([model.joint(j).qposadr[0] for j in JOINTS])
        self._target_ctrl = np.array([model.actuator(f"impedance_{j}").id for j in JOINTS])
        self._wrench_ctrl = np.array([model.actuator(f"wrench_{j}").id for j in JOINTS])
        sensor = model.sensor("peg_contacts")
        self._contacts = slice(sensor.adr[0], sensor.adr[0] + sensor.dim[0])
        self._warnings_cause_exception = False
        self._warning_count = np.zeros(len(FAILURE_WARNINGS), dtype=np.int64)

    # --- pose -----------------------------------------------------------------------
    def tip_position_mm(self) -> np.ndarray:
        """Peg tip (bottom face centre) in the hole frame, mm."""
        return 1e3 * self.data.ptr.site_xpos[self._tip_id]

    def peg_rpy_deg(self) -> np.ndarray:
        """Roll, pitch, yaw of the peg relative to the hole (R = Rz·Ry·Rx), degrees."""
        return np.array(self._rpy_deg())

    def _rpy_deg(self) -> tuple[float, float, float]:
        return rpy_deg(self.data.ptr.site_xmat[self._tip_id])

    def tip_rotation(self) -> np.ndarray:
        """The peg's rotation in the hole frame, a row-major matrix (9,) (a live view)."""
        return self.data.ptr.site_xmat[self._tip_id]

    def peg_pose(self) -> np.ndarray:
        """[x, y, z (mm), roll, pitch, yaw (deg)] of the tip in the hole frame."""
        x, y, z = self.data.ptr.site_xpos[self._tip_id].tolist()
        return np.array((1e3 * x, 1e3 * y, 1e3 * z, *self._rpy_deg()))

    def insertion_depth_mm(self) -> float:
        """How far the tip is below the hole's top surface, mm (0 while above)."""
        return float(depth_mm(1e3 * float(self.data.ptr.site_xpos[self._tip_id, 2])))

    # --- wrench ---------------------------------------------------------------------
    def wrist_wrench(self) -> np.ndarray:
        """[Fx, Fy, Fz (N), Mx, My, Mz (N·m)] at the wrist sensor, in the sensor frame.

        Sign: the load the peg puts on the wrist, as a force/torque sensor reports it;
        pushing the peg down onto the hole bottom reads Fz > 0.
        """
        s = self.data.ptr.sensordata
        f, t = self._wrist_force_adr, self._wrist_torque_adr
        return -np.concatenate([s[f:f + 3], s[t:t + 3]])

    def set_wrench_command(self, wrench: np.ndarray) -> None:
        """Commanded wrench [Fx, Fy, Fz (N), Mx, My, Mz (N·m)] added to the impedance law."""
        self.data.ptr.ctrl[self._wrench_ctrl] = wrench

    def wrench_command(self) -> np.ndarray:
        return self.data.ptr.ctrl[self._wrench_ctrl].copy()

    # --- joints and impedance targets -----------------------------------------------
    def joint_positions(self) -> np.ndarray:
        """[x, y, z (m), roll, pitch, yaw (rad)] joint coordinates of the compliant wrist."""
        return self.data.ptr.qpos[self._qpos_adr].copy()

    def set_joint_positions(self, q: np.ndarray) -> None:
        self.data.ptr.qpos[self._qpos_adr] = q

    def set_impedance_target(self, q: np.ndarray) -> None:
        """Spring set-points in joint coordinates (the z spring has zero stiffness)."""
        self.data.ptr.ctrl[self._target_ctrl] = q

    # --- contact health -------------------------------------------------------------
    def contact_readings(self) -> np.ndarray:
        """The ``peg_contacts`` sensor: ``(slots, 5)`` rows of
        :data:`~peg_torchrl.envs.model.CONTACT_SLOT`, deepest contact first."""
        return self.data.ptr.sensordata[self._contacts].reshape(-1, 5)

    def max_penetration_um(self) -> float:
        """Deepest contact penetration right now, µm (0 without contacts)."""
        return float(penetration_from_contacts_um(self.contact_readings()))

    def contact_normal_force_n(self) -> float:
        """Total normal force of the peg's contacts right now, N."""
        return float(normal_force_from_contacts_n(self.contact_readings()))

    def reset_failure_monitor(self) -> None:
        self._warning_count[:] = self.data.ptr.warning.number[FAILURE_WARNINGS]

    def solver_failed(self) -> bool:
        """True if the physics failed since the last check (:func:`state_failed`)."""
        counts = self.data.ptr.warning.number[FAILURE_WARNINGS]
        failed = bool(state_failed(counts, self._warning_count, self.data.ptr.qpos))
        self._warning_count[:] = counts
        return failed
