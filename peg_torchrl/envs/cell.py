"""The cell around the task when it is not ideal: the robot controller's latency and lag, the
force/torque sensor's errors, the pose reading's resolution and the hole pose's estimate,
part-to-part variation and link jitter (``env/robot: ideal | yrc1000``), and domain
randomisation over the same parameters (``env.randomize``).

One definition, applied at the control period (never inside the physics substeps):

- **Command** (:meth:`CellModel.command`): the commanded wrench, expressed in the estimated
  hole frame, is rotated into the true one (the hole's angle error), queued, and the
  controller applies command ``k - latency_periods - late`` in period ``k``, where ``late``
  is 1 with probability ``late_probability`` (a late command: the controller still holds the
  previous one; the next supersedes it). Before the first, it applies zero.
- **Lag**: the applied wrench follows the controller's target through a first-order lag of
  time constant ``wrench_lag_s``, integrated exactly inside every MuJoCo substep (the wrench
  actuators' ``filterexact`` dynamics, :func:`~peg_torchrl.envs.model.build_mjcf`).
- **Sensor** (:meth:`CellModel.observe`): wrench reading = true + bias (per episode) + drift
  (a random walk) + white noise + the payload-compensation error (a force along the world z,
  seen in the tilted sensor frame), rounded to the sensor's resolution; pose reading = true
  pose minus the hole estimate's error (position, angles), rounded to the pose resolution.
  The start pose is commanded in the estimated frame: the true start is the drawn one plus
  the error. Success is judged on the true depth.
- **Parts** (:class:`ModelVariation`): clearance and friction drawn per episode; the
  clearance moves the hole's geoms (every geometry field of the compiled model is affine in
  the clearance: the model at the nominal clearance plus the gradient from a second one).

Every random number comes from a counter-based generator (:func:`uniforms`, SplitMix64) of
an episode key, so the emulator and the compiled controller (``controller/linux/sim_cell.c``)
draw the same numbers as the simulation without sharing state. The simulation draws each
episode's key from the task's seeded RNG, only when the cell is not ideal: an ideal cell
leaves every random stream, and so every figure, as it was.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from peg_torchrl.bounds import bounded, require, validate

_M64 = np.uint64(0xFFFFFFFFFFFFFFFF)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_TWO_PI = 2.0 * math.pi


def splitmix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64's output function of ``x`` (uint64 arrays, wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = x + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _MIX1
        z = (z ^ (z >> np.uint64(27))) * _MIX2
        return z ^ (z >> np.uint64(31))


def uniforms(keys: np.ndarray, stream: np.ndarray, count: int) -> np.ndarray:
    """``(k, count)`` uniforms in [0, 1) of episode ``keys`` ``(k,)`` (uint64) in ``stream``
    ``(k,)``: number ``i`` is ``splitmix64(key ^ splitmix64(stream << 16 | i)) >> 11`` over
    2^53 (``peg_uniform`` in ``controller/linux/sim_cell.c``)."""
    stream = np.asarray(stream, dtype=np.uint64)[:, None]
    counter = (stream << np.uint64(16)) | np.arange(count, dtype=np.uint64)
    bits = splitmix64(np.asarray(keys, dtype=np.uint64)[:, None] ^ splitmix64(counter))
    return (bits >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def normals(keys: np.ndarray, stream: np.ndarray, count: int) -> np.ndarray:
    """``(k, count)`` standard normals (Box–Muller of uniforms ``2i``, ``2i + 1``)."""
    u = uniforms(keys, stream, 2 * count)
    return np.sqrt(-2.0 * np.log(1.0 - u[:, 0::2])) * np.cos(_TWO_PI * u[:, 1::2])


def episode_key(seed: int, episode: int) -> int:
    """The key of episode ``episode`` of a controller emulator seeded ``seed`` (its RESETs
    count the episodes): ``splitmix64(splitmix64(seed) ^ episode)``."""
    s = splitmix64(np.array([seed], dtype=np.uint64))
    return int(splitmix64(s ^ np.array([episode], dtype=np.uint64))[0])


def draw_episode_keys(rngs) -> np.ndarray:
    """One episode key per task RNG (``(k,)`` uint64): the draw a non-ideal cell adds to an
    episode's reset, after the start pose and the wiggle state."""
    return np.array([r.randint(0, 2**63 - 1, dtype=np.int64) for r in rngs], dtype=np.int64).astype(np.uint64)


# --- the configuration --------------------------------------------------------------------------
@dataclass
class RobotModelConfig:
    """The cell as the robot's controller and sensors make it (``env/robot``); all zero (and no
    ranges) is the ideal cell of the simulated task. Stds are of a normal distribution.

    Controller and link: ``latency_periods`` control periods between a command and its
    application (at most the episode's control steps less one, 2999 for 30 s at 10 ms: the
    task refuses a latency at which no command is applied); ``late_probability`` that a
    command is one period late (link jitter); ``wrench_lag_s`` the time constant of the
    applied wrench's first-order lag.
    F/T sensor: ``force_noise_n``/``torque_noise_nm`` white noise per reading;
    ``force_bias_n``/``torque_bias_nm`` a bias per episode; ``force_drift_n_per_sqrt_s`` /
    ``torque_drift_nm_per_sqrt_s`` a random walk (std after 1 s); ``force_resolution_n`` /
    ``torque_resolution_nm`` the reading's step (0: none); ``compensation_error_n`` the error
    of the gravity and payload compensation per episode (a force along the world z).
    Pose: ``pose_resolution_um`` / ``angle_resolution_deg`` the reading's step;
    ``hole_position_error_um`` / ``hole_angle_error_deg`` the error of the hole pose's
    estimate per episode (per axis: x, y, z and roll, pitch, yaw).
    Parts: ``clearance_range_um`` and ``friction_range``, ``[low, high]`` uniform per episode
    (``None``: the task's ``geometry.clearance_um`` and ``contact.friction``).
    """

    latency_periods: int = bounded(0, ge=0, integer=True, unit="control periods")
    late_probability: float = bounded(0.0, ge=0, le=1, note="per command")
    wrench_lag_s: float = bounded(0.0, ge=0, unit="s")
    force_noise_n: float = bounded(0.0, ge=0, unit="N")
    torque_noise_nm: float = bounded(0.0, ge=0, unit="N·m")
    force_bias_n: float = bounded(0.0, ge=0, unit="N")
    torque_bias_nm: float = bounded(0.0, ge=0, unit="N·m")
    force_drift_n_per_sqrt_s: float = bounded(0.0, ge=0, unit="N/√s")
    torque_drift_nm_per_sqrt_s: float = bounded(0.0, ge=0, unit="N·m/√s")
    force_resolution_n: float = bounded(0.0, ge=0, unit="N")
    torque_resolution_nm: float = bounded(0.0, ge=0, unit="N·m")
    compensation_error_n: float = bounded(0.0, ge=0, unit="N")
    pose_resolution_um: float = bounded(0.0, ge=0, unit="µm")
    angle_resolution_deg: float = bounded(0.0, ge=0, unit="degrees")
    hole_position_error_um: float = bounded(0.0, ge=0, unit="µm")
    hole_angle_error_deg: float = bounded(0.0, ge=0, lt=5, unit="degrees", note="small angles")
    clearance_range_um: Optional[list] = None
    friction_range: Optional[list] = None

    def __post_init__(self) -> None:
        validate(self, "robot")
        for name in RANGE_FIELDS:
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, check_range(f"robot.{name}", value, gt=0))

    def is_ideal(self) -> bool:
        return self == RobotModelConfig()


#: The robot model's scalar parameters, in the order of their per-episode draws.
SCALAR_FIELDS = tuple(f.name for f in dataclasses.fields(RobotModelConfig) if not f.name.endswith("_range")
                      and not f.name.endswith("_range_um"))
RANGE_FIELDS = ("clearance_range_um", "friction_range")


def check_range(name: str, value, *, ge: Optional[float] = None, gt: Optional[float] = None,
                integer: bool = False) -> list:
    """``[low, high]`` as floats (ints when ``integer``), checked: two finite numbers,
    ``low <= high``, both within the bound (``ge``/``gt``)."""
    bound = f" >= {ge:g}" if ge is not None else (f" > {gt:g}" if gt is not None else "")
    what = f"[low, high] with low <= high{', both' + bound if bound else ''}"
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is invalid: expected {what}") from None
    require(math.isfinite(lo) and math.isfinite(hi), name, [lo, hi], what)
    require(ge is None or lo >= ge, name, [lo, hi], what)
    require(gt is None or lo > gt, name, [lo, hi], what)
    require(lo <= hi, name, [lo, hi], what)
    if integer:
        require(lo.is_integer() and hi.is_integer(), name, [lo, hi], f"{what}, whole numbers")
        return [int(lo), int(hi)]
    return [lo, hi]


@dataclass
class RandomizeConfig:
    """Domain randomisation (``env.randomize``): ``[low, high]`` ranges over the robot model's
    parameters (:class:`RobotModelConfig`, same names and units) and the parts'
    ``clearance_um`` and ``friction``, each drawn uniformly per episode from the task's seeded
    RNG (``latency_periods``: a whole number in ``low..high``) in place of the robot model's
    value. ``None``: the robot model's value. The values an episode ran with are in its data
    (the ``cell`` entries)."""

    latency_periods: Optional[list] = None
    late_probability: Optional[list] = None
    wrench_lag_s: Optional[list] = None
    force_noise_n: Optional[list] = None
    torque_noise_nm: Optional[list] = None
    force_bias_n: Optional[list] = None
    torque_bias_nm: Optional[list] = None
    force_drift_n_per_sqrt_s: Optional[list] = None
    torque_drift_nm_per_sqrt_s: Optional[list] = None
    force_resolution_n: Optional[list] = None
    torque_resolution_nm: Optional[list] = None
    compensation_error_n: Optional[list] = None
    pose_resolution_um: Optional[list] = None
    angle_resolution_deg: Optional[list] = None
    hole_position_error_um: Optional[list] = None
    hole_angle_error_deg: Optional[list] = None
    clearance_um: Optional[list] = None
    friction: Optional[list] = None

    def __post_init__(self) -> None:
        for name in SCALAR_FIELDS:
            value = getattr(self, name)
            if value is None:
                continue
            lo, hi = check_range(f"randomize.{name}", value, ge=0, integer=name == "latency_periods")
            for end in (lo, hi):  # each end must be a valid robot model value
                RobotModelConfig(**{name: end})
            setattr(self, name, [lo, hi])
        for name in ("clearance_um", "friction"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, check_range(f"randomize.{name}", value, gt=0))

    def ranges(self) -> dict[str, list]:
        """The ranges set: parameter -> ``[low, high]``."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {name: value for name, value in values.items() if value is not None}


#: Named robot models: ``env/robot=<name>``, ``load(robot="yrc1000")``. The sources of the
#: ``yrc1000`` values, and which are assumptions, are in docs/robustness.md.
ROBOT_PRESETS = {
    "ideal": RobotModelConfig(),
    "yrc1000": RobotModelConfig(
        latency_periods=1, late_probability=0.01, wrench_lag_s=0.08,
        force_noise_n=0.1, torque_noise_nm=0.005, force_bias_n=0.2, torque_bias_nm=0.01,
        force_drift_n_per_sqrt_s=0.02, torque_drift_nm_per_sqrt_s=0.001,
        force_resolution_n=0.02, torque_resolution_nm=0.001, compensation_error_n=0.1,
        pose_resolution_um=1.0, angle_resolution_deg=0.0001,
        hole_position_error_um=50.0, hole_angle_error_deg=0.05,
        clearance_range_um=[4.0, 8.0], friction_range=[0.04, 0.1]),
}


def robot_model(value) -> RobotModelConfig:
    """A :class:`RobotModelConfig` from a preset name (:data:`ROBOT_PRESETS`), a mapping, an
    instance or ``None`` (ideal)."""
    if value is None:
        return RobotModelConfig()
    if isinstance(value, RobotModelConfig):
        return value
    if isinstance(value, str):
        if value not in ROBOT_PRESETS:
            raise ValueError(f"robot={value!r} is invalid: expected a mapping or one of "
                             f"{sorted(ROBOT_PRESETS)}")
        return dataclasses.replace(ROBOT_PRESETS[value])
    from peg_torchrl.bounds import from_mapping

    return from_mapping(RobotModelConfig, value, "robot")


# --- one episode's values, per simulation -------------------------------------------------------
#: What an episode ran with (the ``cell`` entries of its data), in this order: the scalar
#: parameters, the parts, then the draws (bias, compensation error, hole pose error).
EPISODE_FIELDS = (*SCALAR_FIELDS, "clearance_um", "friction",
                  "force_bias_x_n", "force_bias_y_n", "force_bias_z_n",
                  "torque_bias_x_nm", "torque_bias_y_nm", "torque_bias_z_nm", "compensation_n",
                  "hole_error_x_um", "hole_error_y_um", "hole_error_z_um",
                  "hole_error_roll_deg", "hole_error_pitch_deg", "hole_error_yaw_deg")
_DRAW = {name: i for i, name in enumerate(SCALAR_FIELDS)}  # uniform i of stream 0
_PARTS = {"clearance_um": 30, "friction": 31}
_NORMAL0 = 16  # normals 16.. of stream 0 (uniforms 32..): bias (6), compensation (1), hole (6)
#: per-observation normals: noise (6), drift increments (6); uniform 24: the late command
_LATE = 24


def _rot_rpy(rpy_deg: np.ndarray) -> np.ndarray:
    """``(k, 3, 3)`` rotations R = Rz·Ry·Rx of roll, pitch, yaw ``(k, 3)`` in degrees (the
    C library's sin and cos, as ``sim_cell.c``: once per episode)."""
    out = np.empty((len(rpy_deg), 3, 3))
    for i, (r, p, y) in enumerate(np.asarray(rpy_deg, dtype=np.float64).tolist()):
        r, p, y = math.radians(r), math.radians(p), math.radians(y)
        cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
        out[i] = ((cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
                  (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
                  (-sp, cp * sr, cp * cr))
    return out


def _rotate(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``rot @ v`` per row, ``(k, 3, 3)`` and ``(k, 3)``, summed left to right (as ``sim_cell.c``)."""
    return (rot[:, :, 0] * v[:, None, 0] + rot[:, :, 1] * v[:, None, 1]) + rot[:, :, 2] * v[:, None, 2]


def _quantise(x: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``x`` rounded to multiples of ``step`` (half up; a step of 0 keeps ``x``)."""
    safe = np.where(step > 0, step, 1.0)
    return np.where(step > 0, np.floor(x / safe + 0.5) * safe, x)


class CellModel:
    """The non-ideal cell for ``n`` simulations (one episode each at a time).

    Args:
        robot: the robot model (:class:`RobotModelConfig`).
        randomize: ranges drawn per episode (:class:`RandomizeConfig`).
        n: simulations.
        period_s: control period, s.
        clearance_um, friction: the task's nominal values (when no range is set).

    After :meth:`start`, ``values`` holds each simulation's episode values ``(n, len(EPISODE_FIELDS))``.
    """

    def __init__(self, robot: RobotModelConfig, randomize: RandomizeConfig, n: int, period_s: float,
                 clearance_um: float, friction: float):
        self.n, self.period_s = n, period_s
        ranges = randomize.ranges()
        self.ranges = ranges
        self.active = not robot.is_ideal() or bool(ranges)
        hi = ranges.get("latency_periods", [0, robot.latency_periods])[1]
        self.history = max(int(hi), robot.latency_periods) + 2
        base = np.array([float(getattr(robot, name)) for name in SCALAR_FIELDS])
        self._base = np.broadcast_to(base, (n, len(SCALAR_FIELDS))).copy()
        self.nominal = {"clearance_um": clearance_um, "friction": friction}
        self.part_ranges = {"clearance_um": ranges.get("clearance_um", robot.clearance_range_um),
                            "friction": ranges.get("friction", robot.friction_range)}
        self.varies = {name: r is not None for name, r in self.part_ranges.items()}
        self.lags = robot.wrench_lag_s > 0 or "wrench_lag_s" in ranges
        self.values = np.zeros((n, len(EPISODE_FIELDS)))
        self.keys = np.zeros(n, dtype=np.uint64)
        self.params = self._base.copy()
        self._index = np.arange(n)
        self._sqrt_period = math.sqrt(period_s)
        # per axis, from params at start(): F/T noise, drift (per sqrt s), resolution; pose steps (mm, deg)
        self._noise = np.zeros((n, 6))
        self._drift_scale = np.zeros((n, 6))
        self._resolution = np.zeros((n, 6))
        self._pose_steps = np.zeros((n, 6))
        self.bias = np.zeros((n, 6))
        self.compensation = np.zeros(n)
        self.hole_error = np.zeros((n, 6))  # x, y, z (mm), roll, pitch, yaw (deg)
        self.rotation = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        self.drift = np.zeros((n, 6))
        self.queue = np.zeros((n, self.history, 6))
        self.commands = np.zeros(n, dtype=np.int64)
        self.observations = np.zeros(n, dtype=np.int64)
        col = {name: i for i, name in enumerate(SCALAR_FIELDS)}
        self._col = col

    def param(self, name: str, rows) -> np.ndarray:
        return self.params[rows, self._col[name]]

    # --- an episode -------------------------------------------------------------------------
    def start(self, rows, keys: np.ndarray) -> None:
        """New episodes in ``rows`` with episode ``keys`` ``(k,)``: draw their values."""
        keys = np.asarray(keys, dtype=np.uint64).reshape(-1)
        k = keys.size
        stream0 = np.zeros(k, dtype=np.uint64)
        u = uniforms(keys, stream0, 32)
        z = normals(keys, stream0, _NORMAL0 + 13)[:, _NORMAL0:]
        params = self._base[rows].copy()
        for name, (lo, hi) in self.ranges.items():
            if name in self._col:
                i = self._col[name]
                if name == "latency_periods":
                    params[:, i] = np.minimum(np.floor(lo + u[:, _DRAW[name]] * (hi - lo + 1)), hi)
                else:
                    params[:, i] = lo + u[:, _DRAW[name]] * (hi - lo)
        self.params[rows] = params
        self.keys[rows] = keys
        col = self._col

        def per_axis(force: str, torque: str, force_scale: float = 1.0) -> np.ndarray:
            return np.repeat(np.stack([params[:, col[force]] * force_scale, params[:, col[torque]]], 1), 3, 1)

        self._noise[rows] = per_axis("force_noise_n", "torque_noise_nm")
        self._drift_scale[rows] = per_axis("force_drift_n_per_sqrt_s", "torque_drift_nm_per_sqrt_s")
        self._resolution[rows] = per_axis("force_resolution_n", "torque_resolution_nm")
        self._pose_steps[rows] = per_axis("pose_resolution_um", "angle_resolution_deg", 1e-3)
        parts = {}
        for name, r in self.part_ranges.items():
            parts[name] = (np.full(k, float(self.nominal[name])) if r is None
                           else r[0] + u[:, _PARTS[name]] * (r[1] - r[0]))
        scale = np.concatenate([np.repeat(params[:, [col["force_bias_n"]]], 3, 1),
                                np.repeat(params[:, [col["torque_bias_nm"]]], 3, 1)], 1)
        bias = z[:, 0:6] * scale
        compensation = z[:, 6] * params[:, col["compensation_error_n"]]
        hole = np.concatenate([z[:, 7:10] * params[:, [col["hole_position_error_um"]]] * 1e-3,
                               z[:, 10:13] * params[:, [col["hole_angle_error_deg"]]]], 1)
        self.bias[rows], self.compensation[rows], self.hole_error[rows] = bias, compensation, hole
        self.rotation[rows] = _rot_rpy(hole[:, 3:])
        self.drift[rows] = 0.0
        self.queue[rows] = 0.0
        self.commands[rows] = 0
        self.observations[rows] = 0
        self.values[rows] = np.concatenate(
            [params, parts["clearance_um"][:, None], parts["friction"][:, None], bias, compensation[:, None],
             hole[:, :3] * 1e3, hole[:, 3:]], 1)

    def episode_values(self, rows, name: str) -> np.ndarray:
        return self.values[rows, EPISODE_FIELDS.index(name)]

    def true_start(self, rows, start: np.ndarray) -> np.ndarray:
        """The true start pose ``(k, 6)`` (mm, deg) of a start commanded in the estimated hole
        frame."""
        return start + self.hole_error[rows]

    # --- every control period ---------------------------------------------------------------
    def command(self, rows, wrench: np.ndarray) -> np.ndarray:
        """The controller's target this period ``(k, 6)`` (N, N·m, hole frame) for the
        commanded ``wrench`` ``(k, 6)`` (estimated hole frame)."""
        r = self._index[rows]
        rot = self.rotation[r]
        w = np.empty_like(wrench)
        w[:, :3] = _rotate(rot, wrench[:, :3])
        w[:, 3:] = _rotate(rot, wrench[:, 3:])
        count = self.commands[r]
        h = self.history
        self.queue[r, count % h] = w
        late = np.zeros(r.size, dtype=np.int64)
        p = self.param("late_probability", r)
        if np.any(p > 0):  # uniform _LATE of the period's stream (the period's observation follows it)
            u = uniforms(self.keys[r], (count + 1).astype(np.uint64), _LATE + 1)[:, _LATE]
            late = (u < p).astype(np.int64)
        j = count - self.param("latency_periods", r).astype(np.int64) - late
        target = np.where((j >= 0)[:, None], self.queue[r, j % h], 0.0)
        self.commands[r] = count + 1
        return target

    def observe(self, rows, pose: np.ndarray, wrench: np.ndarray, xmat: np.ndarray) -> None:
        """The readings, in place: ``pose`` ``(k, 6)`` (mm, deg) and ``wrench`` ``(k, 6)``
        (N, N·m, sensor frame) of the true state, with the peg's rotation ``xmat`` ``(k, 9)``."""
        count = self.observations[rows]
        noise, drift = self._noise[rows], self._drift_scale[rows]
        if np.any(noise > 0) or np.any(drift > 0):
            z = normals(self.keys[rows], count.astype(np.uint64) + np.uint64(1), 12)
            step = np.where((count > 0)[:, None], z[:, 6:] * drift * self._sqrt_period, 0.0)
            d = self.drift[rows] + step
            self.drift[rows] = d
            wrench += d + z[:, :6] * noise
        wrench += self.bias[rows]
        # R^T e_z: the world z in the sensor frame
        wrench[:, :3] += self.compensation[rows, None] * xmat[:, 6:9]
        wrench[:] = _quantise(wrench, self._resolution[rows])
        pose -= self.hole_error[rows]
        pose[:] = _quantise(pose, self._pose_steps[rows])
        self.observations[rows] = count + 1
