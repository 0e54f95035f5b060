"""PC-side safety: every commanded wrench passes :class:`SafetyFilter` before it is sent.

Per command, in this order: refuse a non-finite wrench (``ValueError``); stop if the last
measured wrench, pose or tilt is beyond its limit (:class:`SafetyStop`, the caller sends
safe-stop); clamp each axis to its limit; rate-limit each axis against the previous command
(a step towards zero is never limited); scale the lateral force down to its norm limit;
zero the force that pushes the tip further out of the workspace box when it is on or beyond
a face. Every step after the clamp only moves components towards zero, so the invariants
hold by construction, whatever the sequence of requests: no component above its limit
and no lateral force above the norm limit; no step away from zero larger than the rate
limit; no force pushing further out of the box. Each clamp is counted in
:attr:`SafetyFilter.counts`, logged at DEBUG with its values and at WARNING the first time
per episode per kind (the episode's totals are logged at WARNING by
:meth:`SafetyFilter.reset`); each stop is logged at ERROR.

Standard library only (no MuJoCo, no torch).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Sequence

from peg_torchrl.robot.config import SafetyConfig

log = logging.getLogger("peg_torchrl.hardware.safety")

AXES = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")


class SafetyStop(RuntimeError):
    """A measured value beyond its limit: the robot must be stopped. ``reason`` names it."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


class SafetyFilter:
    """Clamps and rate-limits commanded wrenches to :class:`SafetyConfig` (N, N·m, mm).

    Args:
        config: the limits.
        period_s: the control period (s) the rate limits are applied over.
    """

    def __init__(self, config: SafetyConfig, period_s: float):
        if not period_s > 0:
            raise ValueError(f"period_s={period_s!r} is invalid: expected > 0 s")
        self.config = config
        self.period_s = float(period_s)
        c = config
        self.low = (-c.max_lateral_force_n, -c.max_lateral_force_n, -c.max_down_force_n,
                    -c.max_torque_nm, -c.max_torque_nm, -c.max_torque_nm)
        self.high = (c.max_lateral_force_n, c.max_lateral_force_n, c.max_up_force_n,
                     c.max_torque_nm, c.max_torque_nm, c.max_torque_nm)
        df, dt = c.max_force_rate_n_per_s * period_s, c.max_torque_rate_nm_per_s * period_s
        self.max_delta = (df, df, df, dt, dt, dt)
        self.counts: Counter = Counter()  #: clamps and stops since construction, by kind
        self.episode_counts: Counter = Counter()  #: the same since the last reset
        self.stops: list[str] = []  #: stop messages since construction
        self.max_abs_sent = [0.0] * 6  #: largest |component| ever sent, per axis
        self.episode = 0
        self._last = [0.0] * 6

    def reset(self) -> None:
        """New episode: the rate limit restarts from a zero wrench (the robot holds with none)."""
        if self.episode_counts:
            total = sum(self.episode_counts.values())
            log.warning("safety: episode %d: %d clamp(s)/stop(s): %s", self.episode, total,
                        dict(self.episode_counts))
        self.episode += 1
        self.episode_counts = Counter()
        self._last = [0.0] * 6

    def _event(self, kind: str, message: str, level: int = logging.DEBUG) -> None:
        first = self.episode_counts[kind] == 0
        self.counts[kind] += 1
        self.episode_counts[kind] += 1
        if level == logging.DEBUG and first:
            level = logging.WARNING
        log.log(level, "safety: %s", message)

    def check_measurement(self, pose: Sequence[float], wrench: Sequence[float]) -> None:
        """Raise :class:`SafetyStop` if the measured wrench (N, N·m) or the pose (mm) is
        beyond its stop limit."""
        c = self.config
        force = math.sqrt(sum(w * w for w in wrench[:3]))
        torque = math.sqrt(sum(w * w for w in wrench[3:6]))
        if not force <= c.max_measured_force_n:  # also catches NaN
            self._stop("measured_force", f"measured force {force:.2f} N is above the limit "
                                         f"max_measured_force_n={c.max_measured_force_n:g} N")
        if not torque <= c.max_measured_torque_nm:
            self._stop("measured_torque", f"measured torque {torque:.3f} N·m is above the limit "
                                          f"max_measured_torque_nm={c.max_measured_torque_nm:g} N·m")
        roll, pitch = pose[3], pose[4]
        if not (abs(roll) <= c.max_tilt_deg and abs(pitch) <= c.max_tilt_deg):  # also catches NaN
            self._stop("tilt", f"tip tilted roll {roll:.3f} deg, pitch {pitch:.3f} deg: beyond the limit "
                               f"max_tilt_deg={c.max_tilt_deg:g} deg")
        m = c.workspace_stop_margin_mm
        x, y, z = pose[0], pose[1], pose[2]
        box = (-c.workspace_xy_mm - m <= x <= c.workspace_xy_mm + m
               and -c.workspace_xy_mm - m <= y <= c.workspace_xy_mm + m
               and c.workspace_z_min_mm - m <= z <= c.workspace_z_max_mm + m)
        if not box:
            self._stop("workspace", f"tip at ({x:.3f}, {y:.3f}, {z:.3f}) mm is more than {m:g} mm outside "
                                    f"the workspace box x, y in ±{c.workspace_xy_mm:g} mm, z in "
                                    f"[{c.workspace_z_min_mm:g}, {c.workspace_z_max_mm:g}] mm")

    def check_reply(self, sent: Sequence[float], applied: Sequence[float], limit_hit: bool) -> None:
        """Raise :class:`SafetyStop` when the controller says it did not apply what was sent:
        ``LIMIT_HIT`` (it clamped the command to its own limits), or an applied wrench that
        differs from the sent one by more than ``applied_force_tolerance_n`` /
        ``applied_torque_tolerance_nm`` on an axis (a controller that is not doing what the
        PC's safety argument assumes)."""
        c = self.config
        if limit_hit:
            self._stop("controller_limit", "the controller reports LIMIT_HIT: it clamped the command "
                                           f"{[round(v, 4) for v in sent]} to its own limits")
        for i in range(6):
            tolerance = c.applied_force_tolerance_n if i < 3 else c.applied_torque_tolerance_nm
            if not abs(applied[i] - sent[i]) <= tolerance:  # also catches NaN
                self._stop("applied_wrench", f"the controller applied {AXES[i]} {applied[i]:+.4g} where "
                                             f"{sent[i]:+.4g} was sent (tolerance {tolerance:g})")

    def _stop(self, kind: str, message: str) -> None:
        self._event(f"stop_{kind}", f"SAFE-STOP: {message}", logging.ERROR)
        self.stops.append(message)
        raise SafetyStop(kind, message)

    def __call__(self, wrench: Sequence[float], pose: Sequence[float], measured: Sequence[float]) -> list:
        """The wrench to send (N, N·m) for the requested ``wrench``, given the last measured
        ``pose`` (mm, deg) and wrench ``measured`` (N, N·m). Raises :class:`SafetyStop`."""
        w = [float(v) for v in wrench]
        if len(w) != 6 or not all(math.isfinite(v) for v in w):
            raise ValueError(f"wrench={list(wrench)!r} is invalid: expected 6 finite numbers (N, N·m)")
        self.check_measurement(pose, measured)
        for i in range(6):
            if w[i] < self.low[i] or w[i] > self.high[i]:
                clamped = min(max(w[i], self.low[i]), self.high[i])
                self._event(f"clamp_{AXES[i]}", f"{AXES[i]} {w[i]:+.4g} clamped to {clamped:+.4g} "
                                                f"(limits [{self.low[i]:+g}, {self.high[i]:+g}])")
                w[i] = clamped
        for i in range(6):
            last, delta = self._last[i], w[i] - self._last[i]
            towards_zero = min(0.0, last) <= w[i] <= max(0.0, last)
            if not towards_zero and abs(delta) > self.max_delta[i]:
                limited = last + math.copysign(self.max_delta[i], delta)
                self._event(f"rate_{AXES[i]}", f"{AXES[i]} step {delta:+.4g} rate-limited to "
                                               f"{limited - last:+.4g} per {self.period_s:g} s")
                w[i] = limited
        c = self.config
        lateral = math.hypot(w[0], w[1])
        if lateral > c.max_lateral_force_n:
            scale = c.max_lateral_force_n / lateral
            self._event("clamp_lateral", f"lateral force {lateral:.4g} N scaled to its limit "
                                         f"max_lateral_force_n={c.max_lateral_force_n:g} N")
            w[0], w[1] = w[0] * scale, w[1] * scale
        xy, zlo, zhi = c.workspace_xy_mm, c.workspace_z_min_mm, c.workspace_z_max_mm
        outward = ((pose[0] >= xy and w[0] > 0) or (pose[0] <= -xy and w[0] < 0),
                   (pose[1] >= xy and w[1] > 0) or (pose[1] <= -xy and w[1] < 0),
                   (pose[2] >= zhi and w[2] > 0) or (pose[2] <= zlo and w[2] < 0))
        for i, out in enumerate(outward):
            if out:
                self._event(f"workspace_{AXES[i]}", f"{AXES[i]} {w[i]:+.4g} zeroed: tip at "
                                                    f"{pose[i]:+.3f} mm is on the workspace face")
                w[i] = 0.0
        self._last = w
        for i in range(6):
            self.max_abs_sent[i] = max(self.max_abs_sent[i], abs(w[i]))
        return w

    def stats(self) -> dict:
        return {"clamps": {k: v for k, v in self.counts.items() if not k.startswith("stop_")},
                "stops": {k[5:]: v for k, v in self.counts.items() if k.startswith("stop_")},
                "max_abs_sent": dict(zip(AXES, self.max_abs_sent))}
