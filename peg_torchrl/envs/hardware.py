"""``HardwareEnv``: the robot behind the UDP link as a TorchRL env, and ``make_hardware_env``.

It has the simulated env's observation, action, reward and done specs
(:class:`~peg_torchrl.envs.torchrl_env.PegInHoleEnv`), so the same transforms, policies,
``peg-eval`` and ``peg-collect`` run on it unchanged. Per step: the action goes through
the same :class:`~peg_torchrl.envs.actions.WrenchMapping` (wiggle torques from the env's
seeded RNG), then :class:`~peg_torchrl.robot.safety.SafetyFilter`, then one
``RUN`` packet; the reply's state is the observation. Reset draws the start pose from the
same RNG as the simulated task and sends ``RESET`` with it: the controller moves the peg
there (the emulator places it). With the emulator on a perfect link, a seed gives the
simulated env's trajectory.

Observations: ``pose`` (mm, deg) and ``wrench`` (N, N·m) as the controller reports them;
``depth`` = max(0, -z) (mm); ``commanded_wrench`` the wrench sent this step (after the
safety filter); ``penetration_um`` the emulator's diagnostic (0 from a real controller);
``physics_error`` 1.0 when the controller reported a fault or the PC stopped the robot for
safety (the episode then ends, truncated, as a physics error ends a simulated one). Only the
controller's own stops of an episode (:data:`EPISODE_FAULTS`: its box, tilt and
measured-force stops, a physics failure) end it so; any other FAULT reason (the sensor, the
robot's servo power or alarm, the force scale, the impedance settings, a move off target),
and any reply with ``SENSOR_FAULT`` (its pose and wrench are not measurements), raise
``ControllerRefused`` naming the reason and what to check.
"""

from __future__ import annotations

import logging
import time
from typing import Any, Optional

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from peg_torchrl.bounds import from_mapping
from peg_torchrl.envs.actions import N_ACTIONS, WrenchMapping
from peg_torchrl.envs.config import TaskConfig
from peg_torchrl.envs.contract import EpisodeRules, depth_mm, raw_observation, seeded_rng, wrench_bounds
from peg_torchrl.envs.factory import ENV_BOUNDS, TaskEnvConfig, build_task_env
from peg_torchrl.envs.specs import make_specs
from peg_torchrl.robot.config import ControllerLimits, LinkConfig, SafetyConfig
from peg_torchrl.robot.link import ControllerLink, ControllerRefused, LinkLost, fault_message, fault_reason_of
from peg_torchrl.robot.protocol import ControllerState, Mode, State, Status
from peg_torchrl.robot.safety import SafetyFilter, SafetyStop
from peg_torchrl.schema import signature_config

log = logging.getLogger("peg_torchrl.hardware.env")

#: The controller's own stops of an episode (its reason in a FAULT reply): the episode ends as
#: a physics error ends a simulated one; any other reason (a sensor, the robot's servo power or
#: alarm, the force scale or the impedance settings, a move off target) raises ControllerRefused.
EPISODE_FAULTS = ("none", "workspace", "tilt", "measured_force", "measured_torque", "platform")

class HardwareEnv(EnvBase):
    """The peg-in-hole task on the robot (or the emulator) through the UDP link.

    Args:
        config: the task contract (:class:`TaskConfig`): actions, start distribution,
            episode rules, hole depth (for success) and control period (a
            :class:`SimTaskConfig` works too: its simulator part is not read).
        host, port: the controller (an IPv4 address).
        link: :class:`LinkConfig` (or a mapping); safety: :class:`SafetyConfig`.
        seed: seeds the start poses and wiggle torques (the simulated env's stream).
        device: device of the output tensors.

    Each reset opens the link (START_LINK, then RESET). Raises :class:`LinkLost` when the link is lost
    (safe-stop already sent), :class:`ControllerRefused` when the controller refuses, and
    ``ValueError`` for an action outside the action space (nothing is sent).
    """

    def __init__(self, config: TaskConfig, *, host: str = "127.0.0.1", port: int = 10040,
                 link: Optional[LinkConfig | dict] = None, safety: Optional[SafetyConfig | dict] = None,
                 controller: Optional[ControllerLimits | dict] = None, seed: Optional[int] = None,
                 device: str = "cpu"):
        super().__init__(device=device, batch_size=torch.Size([]))
        self.config = config
        dt = config.episode.control_timestep_s
        self.link = ControllerLink(host, port, dt, from_mapping(LinkConfig, link, "link"))
        self.safety = SafetyFilter(from_mapping(SafetyConfig, safety, "safety"), dt)
        self.controller_limits = from_mapping(ControllerLimits, controller, "controller")
        self.safety.config.check_start_distribution(config.start.xy_range_mm, config.start.height_mm)
        self.wrench_mapping = WrenchMapping(config.actions, dt)
        self._discrete = config.actions.mode == "discrete"
        self.rules = EpisodeRules(config)
        self._steps = 0
        self._state: Optional[State] = None
        self._episode_open = False
        self.episodes = 0
        self.safety_stops: list[str] = []  #: messages of the PC's safety stops
        self.controller_faults = 0
        self.insertion_time_s: Optional[float] = None
        for name, spec in make_specs(config.actions, self.batch_size, self.device).items():
            setattr(self, name, spec)
        self._set_seed(seed)

    def _set_seed(self, seed: Optional[int]) -> None:
        self._rng = seeded_rng(seed)  # an unbatched simulated env's stream

    # --- link helpers --------------------------------------------------------------
    def _check_reply(self, st: State, what: str) -> None:
        if st.status & Status.ESTOP:
            raise ControllerRefused(f"the controller reports an emergency stop during {what}: "
                                    "clear it on the robot, then reset")
        if st.state == ControllerState.WATCHDOG_HOLD or st.status & Status.WATCHDOG:
            self.link.safe_stop()
            raise LinkLost(f"the controller's watchdog tripped during {what} (no command reached it within "
                           "its watchdog time, 3 periods on the emulator): it holds; safe-stop sent")

    @staticmethod
    def _check_fault(st: State, episode: bool) -> None:
        """Raise :class:`ControllerRefused` naming the reason (:func:`fault_message`) when the
        reply ``st`` reports a fault, but for one of :data:`EPISODE_FAULTS` in an episode
        (which ends it). A ``SENSOR_FAULT`` reply always raises: its pose and wrench are not
        measurements, never an observation."""
        reason = fault_reason_of(st)
        if reason is not None and not (episode and reason in EPISODE_FAULTS):
            raise ControllerRefused(fault_message(st))

    def _move_to_start(self, pose: list) -> State:
        outside = self.safety.config.pose_outside(pose)
        if outside is not None:  # a RESET is a planned motion: never outside the guarded box
            raise SafetyStop("reset_target", f"RESET target {np.round(pose, 3).tolist()} (mm, deg) refused "
                             f"before it was sent: {outside}")
        timeout = self.link.config.reset_timeout_s
        deadline = time.monotonic() + timeout
        while True:
            st = self.link.exchange(Mode.RESET, start_pose=pose)
            if st.status & Status.ESTOP:
                self._check_reply(st, "reset")
            if st.status & Status.LIMIT_HIT and st.state != ControllerState.READY:
                self.link.safe_stop()
                target = np.round(pose, 3).tolist()
                raise ControllerRefused(f"the controller refused the RESET target {target} (mm, deg) as "
                                        "outside its own limits (LIMIT_HIT): check env.task.start against "
                                        "the cell; safe-stop sent")
            self._check_fault(st, episode=False)
            if st.state == ControllerState.READY and st.status & Status.AT_START:
                return st
            if time.monotonic() > deadline:
                raise ControllerRefused(
                    f"the controller did not reach the start pose {np.round(pose, 3).tolist()} (mm, deg) "
                    f"within link.reset_timeout_s={timeout:g} s: state {st.state.name}, status {st.status!r}")

    def _hold(self) -> None:
        """End of episode: the robot holds with zero wrench until the next reset."""
        self._episode_open = False
        self.link.exchange(Mode.HOLD)

    # --- EnvBase ------------------------------------------------------------------
    def _reset(self, tensordict: Optional[TensorDictBase] = None, **kwargs) -> TensorDictBase:
        self.link.start()  # (re)open: another env on this controller may have linked since
        if self.controller_limits.configure:
            self.link.configure(self.controller_limits.values())
        self.safety.reset()
        pose = self.config.start.draw(self._rng)
        self.wrench_mapping.reset(self._rng)
        st = self._move_to_start(pose)
        self._state = st
        self._steps = 0
        self._episode_open = True
        self.episodes += 1
        self.insertion_time_s = None
        return self._td(st, np.zeros(6), 0.0, physics_error=False, extra={})

    def _td(self, st: State, commanded, penetration: float, physics_error: bool,
            extra: dict) -> TensorDictBase:
        obs = raw_observation(st.pose, st.wrench, commanded, penetration, physics_error)
        out = {k: torch.tensor(v, dtype=torch.float32) for k, v in obs.items()}
        false = torch.zeros(1, dtype=torch.bool)
        out.update(done=extra.get("done", false), terminated=extra.get("terminated", false.clone()),
                   truncated=extra.get("truncated", false.clone()))
        if "reward" in extra:
            out["reward"] = extra["reward"]
        td = TensorDict._new_unsafe(out, batch_size=torch.Size([]))
        return td.to(self.device) if self.device.type != "cpu" else td

    def _action(self, action: torch.Tensor):
        """The action as the mapping takes it; ``ValueError`` if outside the action space."""
        a = action.detach().cpu()
        if self._discrete:
            flat = a.reshape(-1)
            ok = (flat.numel() == N_ACTIONS and bool(((flat == 0) | (flat == 1)).all())
                  and int(flat.sum()) == 1)
            if not ok:
                raise ValueError(f"action={a.tolist()!r} is invalid: expected a one-hot of {N_ACTIONS} "
                                 "(nothing was sent to the robot)")
            return int(flat.argmax())
        w = a.double().reshape(-1).numpy()
        bound = wrench_bounds(self.config.actions)
        if w.size != 6 or not np.isfinite(w).all() or (np.abs(w) > bound * (1 + 1e-6)).any():
            raise ValueError(f"action={a.tolist()!r} is invalid: expected 6 finite numbers within "
                             f"±{bound.tolist()} (N, N·m; actions.max_force_n/max_torque_nm); nothing was "
                             "sent to the robot")
        return w

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self._episode_open or self._state is None:
            raise RuntimeError("step() before reset(), or after the episode ended: reset the env first")
        action = self._action(tensordict.get("action"))
        wrench = self.wrench_mapping(action, self._rng)
        last = self._state
        stopped = None
        try:
            sent = self.safety(wrench, last.pose, last.wrench)
        except SafetyStop as e:
            self.link.safe_stop()
            self.safety_stops.append(str(e))
            stopped, sent, st = str(e), [0.0] * 6, last
        if stopped is None:
            st = self.link.exchange(Mode.RUN, sent)
            self._check_reply(st, "the episode")
            self._check_fault(st, episode=True)
            if st.state not in (ControllerState.RUNNING, ControllerState.FAULT):
                raise ControllerRefused(f"the controller refused RUN (state {st.state.name}, status "
                                        f"{st.status!r}); reset to re-arm it")
            # the controller's own warnings stop the PC too (in FAULT it already holds, its
            # applied wrench zeroed)
            if st.state != ControllerState.FAULT and not st.status & Status.FAULT:
                try:
                    self.safety.check_reply(sent, st.applied_wrench, bool(st.status & Status.LIMIT_HIT))
                except SafetyStop as e:
                    self.link.safe_stop()
                    self.safety_stops.append(str(e))
                    stopped = str(e)
        fault = stopped is not None or bool(st.status & Status.FAULT) or st.state == ControllerState.FAULT
        if fault and stopped is None:
            self.controller_faults += 1
            log.warning("hardware env: controller fault (%s) at step %d: the episode ends",
                        fault_reason_of(st), self._steps + 1)
        self._state = st
        self._steps += 1
        rules = self.rules
        failed = bool(rules.failed(fault))
        success = bool(rules.succeeded(depth_mm(st.pose[2]), failed))
        if success:
            self.insertion_time_s = rules.insertion_time_s(self._steps)
        reward = float(rules.reward(success))
        terminated, truncated = (bool(v) for v in rules.end(self._steps, success, failed))
        if terminated or truncated:
            if stopped is None:
                self._hold()
            else:
                self._episode_open = False
        penetration = st.penetration_um if stopped is None else 0.0
        t, tr = torch.tensor([terminated]), torch.tensor([truncated])
        return self._td(st, sent, penetration, failed, {
            "reward": torch.tensor([reward], dtype=torch.float32), "terminated": t, "truncated": tr,
            "done": t | tr})

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Hold the robot, close the link (STOP_LINK) and the socket."""
        link = self.__dict__.get("link")
        if link is not None:
            link.close()
        super().close(raise_if_closed=raise_if_closed)

    def stats(self) -> dict:
        """Link and safety counters (JSON-ready)."""
        return {"episodes": self.episodes, "safety_stops": len(self.safety_stops),
                "controller_faults": self.controller_faults, "link": self.link.stats.summary(),
                "safety": self.safety.stats()}


def make_hardware_env(
    seed: Optional[int] = None,
    *,
    host: str = "192.168.255.1",
    port: int = 10040,
    link: Optional[LinkConfig | dict] = None,
    safety: Optional[SafetyConfig | dict] = None,
    controller: Optional[ControllerLimits | dict] = None,
    num_envs: Optional[int] = None,
    **kwargs: Any,
) -> EnvBase:
    """``env=hardware``: the robot at ``host:port`` with the transforms of
    :func:`~peg_torchrl.envs.make_env` (a ``TransformedEnv`` unless ``transforms=False``).

    ``**kwargs`` are ``make_env``'s task and input arguments (``clearance_um``, ``task``,
    ``window``, ``eps``, ``history``, ``obs_keys``, ``transforms``, ``device`` and task
    field overrides); the task is the contract (:class:`TaskConfig`: a simulator field
    such as ``friction`` is refused). ``link``/``safety``/``controller`` are
    :class:`LinkConfig`/:class:`SafetyConfig`/:class:`ControllerLimits` or mappings.
    ``num_envs`` must be ``None`` or 1: there is one robot.

    Example (with ``peg-robot-emulator port=10040`` running)::

        env = make_hardware_env(0, host="127.0.0.1", port=10040, clearance_um=50.0)
        td = env.rollout(100)
    """
    if num_envs not in (None, 1):
        raise ValueError(f"num_envs={num_envs!r} is invalid: expected None or 1 (env=hardware drives "
                         "one robot; train with episodes_per_iter=1 and parallel=false)")

    def make_raw(config: TaskConfig, device: str) -> HardwareEnv:
        return HardwareEnv(config, host=host, port=port, link=link, safety=safety, controller=controller,
                           seed=seed, device=device)

    return build_task_env(make_raw, TaskConfig, **kwargs)


#: ``env=hardware``: the arguments of :func:`make_hardware_env` (its defaults; the task is the
#: contract, :class:`TaskConfig`: a simulator key such as ``task.contact`` is refused at
#: composition). ``conf/env/hardware.yaml`` points it at ``peg-robot-emulator`` on loopback.
HardwareEnvConfig = signature_config(
    make_hardware_env, name="HardwareEnvConfig", path="peg_torchrl.envs.hardware.make_hardware_env",
    fields=("host", "port", "link", "safety", "controller", "num_envs"),
    types={"link": LinkConfig, "safety": SafetyConfig, "controller": ControllerLimits},
    bases=(TaskEnvConfig,),
    bounds={"num_envs": dict(ENV_BOUNDS["num_envs"], le=1, note="None or 1: one robot")})
