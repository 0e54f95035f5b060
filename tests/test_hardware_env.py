"""HardwareEnv against the controller emulator through real UDP sockets on 127.0.0.1:
specs, the simulated trajectory reproduced, a real-time episode, clamping, refused actions,
the watchdog on both ends, each fault type through the proxy, spoofed and fuzzed packets,
teleop and peg-train on the emulator."""

import random
import socket
import time

import numpy as np
import pytest
import torch
from realtime_peers import counters, emulator_process, proxy_process, watchdog_trips_ms
from torchrl.envs.utils import check_env_specs

from peg_torchrl.emulator import EmulatorConfig, RobotEmulator
from peg_torchrl.envs import ScriptedExpert, make_env
from peg_torchrl.envs.config import TaskConfig
from peg_torchrl.envs.hardware import HardwareEnv, make_hardware_env
from peg_torchrl.robot import ControllerRefused, FaultConfig, FaultProxy, LinkLost
from peg_torchrl.robot.protocol import Command, ControllerState, Mode, encode_command

torch.set_num_threads(1)

# 50 µm, a 3 mm deep hole, 2.5 s episodes: the scripted expert inserts in about 1.2 s.
TASK = dict(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)
#: Lock-step with a watchdog loose enough for a loaded 2-core machine (the watchdog tests
#: set their own).
LOOSE = dict(realtime=False, watchdog_periods=100, reply_timeout_s=0.5)


def wait_for(condition, timeout_s=2.0):
    """Poll ``condition`` until true (packets in flight land within milliseconds)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.002)
    return True


def task_config(**extra):
    return TaskConfig.from_overrides(**{**TASK, **extra})


@pytest.fixture
def emulator():
    with RobotEmulator(task_config(), EmulatorConfig(port=0, watchdog_periods=100)) as emu:
        yield emu


def hw_env(port, seed=0, link=None, transforms=True, **kw):
    return make_hardware_env(seed, host="127.0.0.1", port=port, task=task_config(**kw.pop("task", {})),
                             link={**LOOSE, **(link or {})}, transforms=transforms, **kw)


def expert(epsilon=0.0, seed=0):
    return ScriptedExpert(epsilon=epsilon, seed=seed).as_module()


def test_specs_are_the_simulated_envs_and_check_env_specs(emulator):
    env = hw_env(emulator.address[1])
    sim = make_env(0, task=task_config())
    try:
        assert env.observation_spec == sim.observation_spec
        assert env.action_spec == sim.action_spec
        assert env.full_done_spec == sim.full_done_spec and env.reward_spec == sim.reward_spec
        check_env_specs(env, seed=0)
    finally:
        env.close()
    wrench = hw_env(emulator.address[1], mode="wrench", transforms=False)
    try:
        sim_wrench = make_env(0, task=task_config(), mode="wrench", transforms=False)
        assert wrench.action_spec == sim_wrench.action_spec
        check_env_specs(wrench, seed=0)
    finally:
        wrench.close()


def test_same_seed_same_trajectory_as_the_simulated_env(emulator):
    # a noisy expert (30 % random actions) exercises every action and the wiggle torques
    env = hw_env(emulator.address[1], seed=3)
    sim = make_env(3, task=task_config())
    try:
        for episode in range(2):  # the second episode checks the reset path and the RNG stream
            hw = env.rollout(400, expert(0.3, seed=episode), break_when_any_done=True)
            ref = sim.rollout(400, expert(0.3, seed=episode), break_when_any_done=True)
            assert hw.shape == ref.shape, (hw.shape, ref.shape)
            for key in ("pose", "wrench", "depth", "commanded_wrench", "penetration_um", "observation"):
                assert torch.equal(hw["next", key], ref["next", key]), key
                assert torch.equal(hw[key], ref[key]), key
            for key in ("action", ("next", "reward"), ("next", "terminated"), ("next", "truncated")):
                assert torch.equal(hw[key], ref[key]), key
        assert bool(hw["next", "terminated"][-1])  # the expert inserted
        assert env.base_env.link.stats.missed == 0 and env.base_env.link.stats.dropped() == 0
    finally:
        env.close()


#: The emulator's task as peg-robot-emulator overrides (TASK).
EMULATOR_TASK = ("clearance_um=50", "task.geometry.hole_depth_mm=3", "task.episode.time_limit_s=2.5")


@pytest.mark.realtime
def test_a_full_episode_in_real_time():
    # The emulator as its own process, as on the robot: an emulator thread in this process
    # would share the interpreter lock with the PC's 100 Hz loop that this test times.
    with emulator_process(*EMULATOR_TASK[:2], "task.episode.time_limit_s=0.4") as emu:
        # A loose watchdog: pacing is what this test checks; the 30 ms watchdog is checked by
        # the cut-link tests.
        env = hw_env(emu.port, link={"realtime": True, "watchdog_periods": 100}, task={"time_limit_s": 0.4})
        try:
            t = time.monotonic()
            td = env.rollout(1000, expert(), break_when_any_done=True)
            wall = time.monotonic() - t
            assert td.shape[0] == 40 and bool(td["next", "truncated"][-1])
            stats = env.base_env.stats()["link"]
            assert 0.38 <= wall <= 1.0, wall
            assert 80.0 <= stats["loop_rate_hz"] <= 102.0, stats
            assert env.base_env.link.stats.missed <= 2
        finally:
            env.close()
    assert emu.returncode == 0, emu.stderr


def test_ten_times_the_force_limit_is_clamped_before_sending(emulator):
    # wrench mode with the robot's range as action space; the safety limit is 5 N down
    env = hw_env(emulator.address[1], mode="wrench", transforms=False, task={"max_force_n": 100.0},
                 safety={"max_down_force_n": 5.0, "max_lateral_force_n": 1.0})
    sent = []
    try:
        td = env.reset()
        for _ in range(30):
            td.set("action", torch.tensor([10.0, -10.0, -50.0, 0.0, 0.0, 0.0]))
            td = env.step(td)
            sent.append(env.link.last_state.applied_wrench)  # what the controller applied
            td = td["next"]
        applied = np.array(sent)
        assert applied[:, 2].min() == pytest.approx(-5.0) and np.abs(applied[:, 2]).max() <= 5.0 + 1e-12
        assert np.abs(applied[:, :2]).max() <= 1.0 + 1e-12
        assert env.safety.counts["clamp_Fz"] == 30 and env.safety.counts["clamp_Fx"] == 30
        assert float(td["commanded_wrench"][2]) == pytest.approx(-5.0)
        assert emulator.counts["limit_hit"] == 0  # nothing above the controller's own limit arrived
    finally:
        env.close()


def test_discrete_push_above_the_limit_is_clamped(emulator):
    env = hw_env(emulator.address[1], task={"push_force_n": 50.0}, safety={"max_down_force_n": 5.0})
    try:
        env.rollout(20, expert())
        assert env.base_env.safety.max_abs_sent[2] == pytest.approx(5.0)
        assert env.base_env.safety.counts["clamp_Fz"] >= 19
    finally:
        env.close()


def test_actions_outside_the_action_space_are_refused_before_sending(emulator):
    env = hw_env(emulator.address[1], transforms=False)
    # the second env links once the first one's session has lapsed (one owner at a time)
    wrench = hw_env(emulator.address[1], mode="wrench", transforms=False, link={"connect_timeout_s": 3.0})
    try:
        td = env.reset()
        runs = emulator.counts["run"]
        for bad in ([1, 1, 0, 0], [0, 0, 0, 0], [2, 0, 0, 0]):
            with pytest.raises(ValueError, match="action=.*expected a one-hot of 4.*nothing was sent"):
                env.step(td.clone().set("action", torch.tensor(bad)))
        td = wrench.reset()
        for bad in ([0, 0, -250.0, 0, 0, 0], [0, 0, float("nan"), 0, 0, 0], [0, 0, 0, 0, 0, 0.6]):
            with pytest.raises(ValueError, match="expected 6 finite numbers within"):
                wrench.step(td.clone().set("action", torch.tensor(bad)))
        assert emulator.counts["run"] == runs
    finally:
        env.close()
        wrench.close()


@pytest.mark.realtime
def test_cut_link_trips_both_watchdogs_then_reset_rearms():
    # the emulator and the proxy in their own processes: the watchdog times measured here are
    # the link's, not this process's scheduling of their threads
    with emulator_process(*EMULATOR_TASK) as emu, proxy_process(emu.port) as proxy:
        env = make_hardware_env(0, host="127.0.0.1", port=proxy.port, task=task_config(),
                                link={"realtime": True})
        try:
            td = env.reset()
            policy = expert()
            for _ in range(5):
                td = env.step(policy(td))["next"]
            cut_at_ns = int(proxy.command("cut"))
            with pytest.raises(LinkLost, match="no valid reply.*safe-stop sent"):
                for _ in range(50):
                    td = env.step(policy(td))["next"]
            link = env.base_env.link
            cut_to_stop_ms = (link.lost_at_ns - cut_at_ns) / 1e6
            assert cut_to_stop_ms <= 45.0, cut_to_stop_ms  # 30 ms watchdog + scheduling slack
            time.sleep(0.1)  # the emulator's watchdog trips meanwhile (the safe-stop cannot arrive)
            assert proxy.command("restore").strip() == "restored"
            td = env.reset()  # re-arms the controller
            td = env.step(policy(td))["next"]
            assert link.last_state.state == ControllerState.RUNNING and not bool(td["done"])
        finally:
            env.close()
    trips = watchdog_trips_ms(emu.stderr)
    assert len(trips) == 1 and 25.0 <= trips[0] <= 60.0, emu.stderr
    assert "holding, wrench zeroed" in emu.stderr and counters(emu.stdout)["watchdog_trips"] == 1


@pytest.mark.realtime
def test_controller_watchdog_when_the_pc_stalls():
    with emulator_process(*EMULATOR_TASK) as emu:
        env = make_hardware_env(0, host="127.0.0.1", port=emu.port, task=task_config(),
                                link={"realtime": True})
        try:
            td = env.reset()
            policy = expert()
            for _ in range(5):
                td = env.step(policy(td))["next"]
            time.sleep(0.1)  # the PC stalls for 10 periods
            with pytest.raises(LinkLost, match="controller's watchdog tripped"):
                env.step(policy(td))
        finally:
            env.close()
    assert "SAFE-STOP from the PC" in emu.stderr  # the PC's safe-stop landed
    assert counters(emu.stdout)["watchdog_trips"] == 1


FAULTS = {
    "drop": (FaultConfig(drop=0.1), FaultConfig(drop=0.1)),
    "delay": (FaultConfig(delay=0.2, delay_s=0.015), FaultConfig(delay=0.2, delay_s=0.015)),
    "duplicate": (FaultConfig(duplicate=0.3), FaultConfig(duplicate=0.3)),
    # held until the next packet passes it (the retry 10 ms later), however loaded the machine
    "reorder": (FaultConfig(reorder=0.3, reorder_hold_s=0.5), FaultConfig(reorder=0.3, reorder_hold_s=0.5)),
    "corrupt": (FaultConfig(corrupt=0.2), FaultConfig(corrupt=0.2)),
    "truncate": (FaultConfig(truncate=0.2), FaultConfig(truncate=0.2)),
}


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_each_fault_type_through_the_proxy(emulator, fault):
    up, down = FAULTS[fault]
    with FaultProxy(emulator.address, to_controller=up, to_pc=down, seed=1) as proxy:
        env = hw_env(proxy.address[1], link={"reply_timeout_s": 0.01},
                     safety={"max_down_force_n": 8.0})
        try:
            td = env.rollout(150, expert(), break_when_any_done=True)
            assert td.shape[0] >= 20 and bool(td["next", "done"][-1]) or td.shape[0] == 150
            base = env.base_env
            link, counts = base.link.stats, emulator.counts
            assert base.safety.max_abs_sent[2] <= 8.0
            if fault == "drop":
                assert link.missed > 0 and proxy.counts["up_dropped"] + proxy.counts["down_dropped"] > 0
            elif fault == "delay":
                assert link.missed > 0 and link.stale + link.out_of_order > 0
            elif fault == "duplicate":
                assert link.duplicate > 0 and counts["old_seq"] > 0
            elif fault == "reorder":
                assert link.missed > 0 and link.out_of_order + link.stale > 0 and counts["old_seq"] > 0
            elif fault == "corrupt":
                assert link.malformed["crc"] > 0 and counts["malformed_crc"] > 0
            elif fault == "truncate":
                assert link.malformed["length"] + link.malformed["short"] > 0
                assert counts["malformed_length"] + counts["malformed_short"] > 0
        finally:
            env.close()


def test_spoofed_commands_do_not_change_the_trajectory(emulator):
    spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    spoofer.bind(("127.0.0.1", 0))
    env = hw_env(emulator.address[1], seed=5)
    sim = make_env(5, task=task_config())
    policy = expert()
    try:
        td = env.reset()
        ref = sim.reset()
        for i in range(60):
            # a foreign sender pushes hard with ever higher sequence numbers
            bogus = Command(10**6 + i, Mode.RUN, (0.0, 0.0, -90.0, 0.0, 0.0, 0.0))
            spoofer.sendto(encode_command(bogus), emulator.address)
            td = env.step(policy(td))
            ref = sim.step(policy(ref.clone()).set("action", td["action"]))
            assert torch.equal(td["next", "pose"], ref["next", "pose"])
            td, ref = td["next"], ref["next"]
        assert wait_for(lambda: emulator.counts["foreign"] == 60)
    finally:
        env.close()
        spoofer.close()


def test_fuzzed_packets_never_crash_the_emulator():
    rng = random.Random(3)
    with RobotEmulator(task_config(), EmulatorConfig(port=0, watchdog_periods=100)) as emu:
        fuzz = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        fuzz.bind(("127.0.0.1", 0))
        good = encode_command(Command(5, Mode.RUN))
        try:
            for i in range(10_000):
                if i % 2:
                    data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
                else:
                    data = good[: rng.randrange(len(good))]
                fuzz.sendto(data, emu.address)
                if i % 50 == 49:
                    time.sleep(0.001)  # let it drain: loopback drops what overflows its buffer
            deadline = time.monotonic() + 5
            while emu.counts["received"] < 10_000 and time.monotonic() < deadline:
                time.sleep(0.01)
            malformed = sum(v for k, v in emu.counts.items() if k.startswith("malformed_"))
            assert malformed == emu.counts["received"] >= 9_000
            env = hw_env(emu.address[1])
            try:  # still serving
                td = env.rollout(10, expert())
                assert td.shape[0] == 10
            finally:
                env.close()
        finally:
            fuzz.close()


def test_unreachable_controller_at_reset_is_a_clear_error_in_bounded_time():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    env = hw_env(probe.getsockname()[1], link={"connect_timeout_s": 0.5})
    try:
        t = time.monotonic()
        with pytest.raises(LinkLost, match=r"did not answer within 0.5 s .*peg-robot-emulator port="):
            env.reset()
        assert time.monotonic() - t < 1.5
    finally:
        env.close()
        probe.close()


def test_controller_with_another_period_is_refused():
    with RobotEmulator(task_config(control_timestep_s=0.02), EmulatorConfig(port=0)) as emu:
        env = hw_env(emu.address[1])
        try:
            with pytest.raises(ControllerRefused, match="period 20000 µs is invalid: expected 10000 µs"):
                env.reset()
        finally:
            env.close()


def test_one_robot_only_and_bad_link_settings():
    with pytest.raises(ValueError, match="num_envs=4 is invalid: expected None or 1"):
        make_hardware_env(0, host="127.0.0.1", port=10040, num_envs=4)
    with pytest.raises(ValueError, match="link.watchdog_periods=0"):
        make_hardware_env(0, host="127.0.0.1", port=10040, link={"watchdog_periods": 0})
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['watchdog'\] in link"):
        make_hardware_env(0, host="127.0.0.1", port=10040, link={"watchdog": 3})
    assert isinstance(make_hardware_env(0, host="127.0.0.1", port=10040, transforms=False), HardwareEnv)


def test_measured_force_limit_ends_the_episode_with_a_safe_stop(emulator):
    # pushing 6 N down and 4 N sideways: once in the hole its wall and bottom push back with
    # more than the 6 N measured-force limit (the down-force limit may not exceed that limit)
    env = hw_env(emulator.address[1], mode="wrench", transforms=False,
                 safety={"max_measured_force_n": 6.0, "max_down_force_n": 6.0})
    try:
        push = torch.tensor([4.0, 0.0, -6.0, 0.0, 0.0, 0.0], dtype=env.action_spec.dtype)
        td = env.reset()
        for _ in range(400):
            td = env.step(td.set("action", push))
            if bool(td["next", "done"]):
                break
            td = td["next"]
        base = env
        assert bool(td["next", "truncated"]) and float(td["next", "physics_error"]) == 1.0
        assert len(base.safety_stops) == 1 and "measured force" in base.safety_stops[0]
        assert wait_for(lambda: emulator.state == ControllerState.SAFE_STOPPED)
        td = env.reset()  # the next episode re-arms
        assert emulator.state == ControllerState.READY
    finally:
        env.close()


def test_emergency_stop_is_reported_and_refuses_until_released(emulator):
    env = hw_env(emulator.address[1])
    try:
        td = env.reset()
        policy = expert()
        td = env.step(policy(td))["next"]
        emulator.press_estop()
        with pytest.raises(ControllerRefused, match="emergency stop during the episode"):
            env.step(policy(td))
        with pytest.raises(ControllerRefused, match="emergency stop during reset"):
            env.reset()
        assert emulator.counts["refused_estop"] >= 2
        emulator.release_estop()
        td = env.step(policy(env.reset()))
        assert emulator.state == ControllerState.RUNNING and not bool(td["next", "done"])
    finally:
        env.close()


def test_the_sequence_wrap_continues_the_link_at_both_ends(emulator):
    """The PC's 2³² − 1 → 1 and the emulator's own reply counter wrapping: every RUN after
    the wrap is answered, and the emulator keeps serving. (Both ends are moved to just
    before the wrap together, as 497 days at 100 Hz would bring them.)"""
    from peg_torchrl.robot import ControllerLink, LinkConfig
    from peg_torchrl.robot.protocol import MAX_SEQ

    with ControllerLink("127.0.0.1", emulator.address[1], 0.01, LinkConfig(**LOOSE)) as link:
        link.start()
        link.exchange(Mode.RESET, start_pose=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
        link._seq = emulator._last_cmd_seq = MAX_SEQ - 3     # next commands: 2³² − 3 ... 2³² − 1, 1, 2 ...
        link._last_reply_seq = emulator._seq = MAX_SEQ - 2   # next replies: 2³² − 2, 2³² − 1, 1, 2 ...
        answered = [link.exchange(Mode.RUN, (0.0, 0.0, -1.0, 0.0, 0.0, 0.0)) for _ in range(6)]
        assert [st.echo_seq for st in answered] == [MAX_SEQ - 2, MAX_SEQ - 1, MAX_SEQ, 1, 2, 3]
        assert [st.seq for st in answered] == [MAX_SEQ - 1, MAX_SEQ, 1, 2, 3, 4]
        assert link.stats.summary()["missed"] == 0
    assert emulator.counts["old_seq"] == 0


def test_a_reset_target_outside_the_pcs_workspace_never_leaves(emulator):
    from peg_torchrl.robot.safety import SafetyStop

    env = hw_env(emulator.address[1])
    try:
        env.reset()
        resets = emulator.counts["reset"]
        with pytest.raises(SafetyStop, match=r"RESET target \[-130.0, 119.0, 500.0.*refused before it was "
                                             r"sent"):
            env._move_to_start([-130.0, 119.0, 500.0, 0.0, 0.0, 0.0])
        assert emulator.counts["reset"] == resets
    finally:
        env.close()


def test_a_start_distribution_beyond_the_workspace_is_refused_at_load():
    with pytest.raises(ValueError, match=r"task.start.xy_range_mm=200.0 is invalid: expected <= "
                                         r"safety.workspace_xy_mm=5 mm"):
        hw_env(10040, task={"xy_range_mm": 200.0})


def test_the_controller_refuses_a_reset_outside_its_own_box_and_the_pc_stops():
    from peg_torchrl.robot import ControllerLink, LinkConfig
    from peg_torchrl.robot.protocol import Status

    config = EmulatorConfig(port=0, watchdog_periods=100, workspace_xy_mm=0.5)
    with RobotEmulator(task_config(), config) as emu:
        with ControllerLink("127.0.0.1", emu.address[1], 0.01, LinkConfig(**LOOSE)) as link:
            link.start()
            st = link.exchange(Mode.RESET, start_pose=(0.0, 0.0, 1.0e3, 0.0, 0.0, 0.0))
            assert st.status & Status.LIMIT_HIT and st.state != ControllerState.READY
            assert emu.counts["reset_refused"] == 1
        env = hw_env(emu.address[1])  # the PC allows ±5 mm, the controller ±0.5 mm
        try:
            with pytest.raises(ControllerRefused, match=r"refused the RESET target .*\(LIMIT_HIT\)"):
                for _ in range(20):  # a start beyond 0.5 mm comes within a few draws
                    env.reset()
        finally:
            env.close()


def test_a_controller_that_clamps_the_command_stops_the_pc_at_once():
    """The controller's own limit (5 N) below the PC's (20 N): its first LIMIT_HIT reply ends
    the episode with a safe-stop naming it, instead of running on."""
    config = EmulatorConfig(port=0, watchdog_periods=100, robot_max_force_n=5.0)
    with RobotEmulator(task_config(), config) as emu:
        env = hw_env(emu.address[1], mode="wrench", transforms=False)
        try:
            td, steps = env.reset(), 0
            while steps < 40:
                td.set("action", torch.tensor([0.0, 0.0, -10.0, 0.0, 0.0, 0.0]))
                td, steps = env.step(td), steps + 1
                if td["next", "done"].item():
                    break
                td = td["next"]
            assert steps < 10, "the PC ran on after the controller's LIMIT_HIT"
            assert any("LIMIT_HIT" in s for s in env.safety_stops), env.safety_stops
            assert wait_for(lambda: emu.counts["safe_stop"] >= 1)  # the stop packets land within ms
            assert env.safety.counts["stop_controller_limit"] == 1
        finally:
            env.close()


def test_a_flood_of_junk_cannot_hold_the_emulators_watchdog():
    """300 junk datagrams queued at a running emulator whose PC fell silent: one receive
    pass handles at most RECEIVE_BUDGET of them and checks the watchdog between them, so the
    hold comes on time however long the flood lasts (real sockets, the emulator's loop driven
    by hand)."""
    from peg_torchrl.robot.protocol import RECEIVE_BUDGET, Command

    emu = RobotEmulator(task_config(), EmulatorConfig(port=0))  # not serving: driven by hand
    pc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pc.bind(("127.0.0.1", 0))
    try:
        for seq, mode in enumerate((Mode.START_LINK, Mode.RESET, Mode.RUN), start=1):
            pose = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0) if mode == Mode.RESET else (0.0,) * 6
            pc.sendto(encode_command(Command(seq=seq, mode=mode, start_pose=pose)), emu.address)
            time.sleep(0.02)
            emu._drain()
        assert emu.state == ControllerState.RUNNING
        for _ in range(300):
            pc.sendto(bytes(132), emu.address)
        time.sleep(0.05)
        emu.events.last_command_ns = time.monotonic_ns() - 10 * emu.watchdog_ns  # the PC fell silent
        received = emu.counts["received"]
        emu._drain()
        assert emu.counts["received"] - received == RECEIVE_BUDGET  # a bounded pass
        assert emu.state == ControllerState.WATCHDOG_HOLD and emu.counts["watchdog_trips"] == 1
    finally:
        pc.close()
        emu.sock.close()


def test_one_session_owner_a_newcomer_is_refused_and_any_sender_may_stop():
    """A second local sender mid-episode: its START_LINK is refused with REFUSED (readable),
    its RUN at -100 N is dropped, the owner's RUNs go on; its SAFE_STOP is honoured (and the
    session stays the owner's); once the owner has been silent for the session timeout the
    newcomer may link."""
    from peg_torchrl.robot import ControllerLink, ControllerRefused, LinkConfig

    config = EmulatorConfig(port=0, watchdog_periods=20, session_timeout_s=0.2)  # a 200 ms session window
    with RobotEmulator(task_config(), config) as emu:
        owner = ControllerLink("127.0.0.1", emu.address[1], 0.01, LinkConfig(**LOOSE))
        newcomer = ControllerLink("127.0.0.1", emu.address[1], 0.01,
                                  LinkConfig(**LOOSE, connect_timeout_s=0.1))  # 0.1 s < the 0.2 s window
        with owner, newcomer:
            owner.start()
            owner.exchange(Mode.RESET, start_pose=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
            owner.exchange(Mode.RUN, (0.0, 0.0, -5.0, 0.0, 0.0, 0.0))
            with pytest.raises(ControllerRefused, match="refused the link for 0.1 s: a live session belongs"):
                newcomer.start()
            assert emu.counts["start_link_refused"] >= 1
            raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            raw.bind(("127.0.0.1", 0))
            raw.sendto(encode_command(Command(seq=99, mode=Mode.RUN, wrench=(0, 0, -100.0, 0, 0, 0))),
                       emu.address)
            st = owner.exchange(Mode.RUN, (0.0, 0.0, -5.0, 0.0, 0.0, 0.0))
            assert st.state == ControllerState.RUNNING and emu.max_abs_applied[2] <= 5.0
            raw.sendto(encode_command(Command(seq=100, mode=Mode.SAFE_STOP)), emu.address)  # stop: allowed
            time.sleep(0.05)
            raw.close()
            assert emu.state == ControllerState.SAFE_STOPPED and emu.counts["foreign_safe_stop"] == 1
            time.sleep(0.3)  # the owner silent for more than the session timeout
            assert newcomer.start().state != ControllerState.RUNNING  # linked now


def test_the_emulator_answers_reply_delay_s_after_each_command():
    from peg_torchrl.robot import ControllerLink, LinkConfig

    with pytest.raises(ValueError, match=r"reply_delay_s=-0.001 is invalid: expected >= 0 s"):
        EmulatorConfig(reply_delay_s=-0.001)
    config = EmulatorConfig(port=0, watchdog_periods=100, reply_delay_s=0.006)
    with RobotEmulator(task_config(), config) as emu:
        with ControllerLink("127.0.0.1", emu.address[1], 0.01, LinkConfig(**LOOSE)) as link:
            link.start()
            link.exchange(Mode.RESET, start_pose=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
            for _ in range(5):
                link.exchange(Mode.RUN, (0.0, 0.0, -5.0, 0.0, 0.0, 0.0))
            assert min(link.stats.rtt_ns) >= 6_000_000  # never before the delay


def test_a_reply_delay_counts_from_when_the_command_reached_the_socket():
    """A command read late (the emulator busy with the previous one) is not answered later
    still: the delay starts at the kernel's receive time (SO_TIMESTAMPNS on Linux)."""
    from peg_torchrl.emulator import _SO_TIMESTAMPNS

    if _SO_TIMESTAMPNS is None:
        pytest.skip("no SO_TIMESTAMPNS on this platform")
    emu = RobotEmulator(task_config(), EmulatorConfig(port=0, reply_delay_s=0.02))  # driven by hand
    pc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pc.bind(("127.0.0.1", 0))
    try:
        sent = time.monotonic_ns()
        pc.sendto(encode_command(Command(seq=1, mode=Mode.START_LINK)), emu.address)
        time.sleep(0.05)  # the command waits in the socket for 50 ms
        read = time.monotonic_ns()
        emu._drain()
        assert emu._kernel_stamps and sent <= emu._arrived_ns < read - 40_000_000
        assert emu.counts["replies"] == 1
    finally:
        pc.close()
        emu.sock.close()
