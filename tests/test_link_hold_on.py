"""The link's hold-on thread (env.link.hold_periods, real time): a caller late by more than
the controller's watchdog time keeps the robot running on its last wrench, for a bounded
number of periods; a caller that stalls longer is stopped by the controller's watchdog. The
controller runs in its own process (peg-robot-emulator), so the times are the link's."""

import time

import pytest
import torch
from realtime_peers import counters, emulator_process

from peg_torchrl.envs import ScriptedExpert
from peg_torchrl.envs.config import TaskConfig
from peg_torchrl.envs.hardware import make_hardware_env
from peg_torchrl.robot import LinkConfig, LinkLost

torch.set_num_threads(1)
TASK = TaskConfig.from_overrides(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)
EMULATOR_TASK = ("clearance_um=50", "task.geometry.hole_depth_mm=3", "task.episode.time_limit_s=2.5")


def late_steps(port, link, late_s, steps=8):
    """Reset, then ``steps`` steps with the caller ``late_s`` late before each."""
    env = make_hardware_env(0, host="127.0.0.1", port=port, task=TASK, link=link)
    try:
        policy = ScriptedExpert(seed=0).as_module()
        td = env.reset()
        for _ in range(steps):
            time.sleep(late_s)
            td = env.step(policy(td))["next"]
        return env.base_env.link.stats.summary()
    finally:
        env.close()


@pytest.mark.realtime
def test_a_late_caller_keeps_the_robot_running_with_the_hold_on_thread():
    with emulator_process(*EMULATOR_TASK) as emu:
        # without it: 45 ms between commands trips the controller's 30 ms watchdog
        with pytest.raises(LinkLost, match="controller's watchdog tripped"):
            late_steps(emu.port, {"realtime": True}, 0.045)
        stats = late_steps(emu.port, {"realtime": True, "hold_periods": 10}, 0.045)
        assert stats["links_lost"] == 0 and stats["repeats"] >= 8 * 3  # about 4 repeats per late step
    c = counters(emu.stdout)
    assert c["watchdog_trips"] == 1 and c["run"] >= 8 + 8 * 3


@pytest.mark.realtime
def test_a_caller_stalled_beyond_hold_periods_is_stopped_by_the_controllers_watchdog():
    with emulator_process(*EMULATOR_TASK) as emu:
        with pytest.raises(LinkLost, match="controller's watchdog tripped"):
            late_steps(emu.port, {"realtime": True, "hold_periods": 3}, 0.12, steps=3)
    c = counters(emu.stdout)
    assert c["watchdog_trips"] == 1


def test_hold_periods_is_bounded_and_off_by_default():
    assert LinkConfig().hold_periods == 0
    with pytest.raises(ValueError, match="link.hold_periods=51 is invalid"):
        LinkConfig(hold_periods=51)
    with pytest.raises(ValueError, match="link.hold_periods=-1 is invalid"):
        LinkConfig(hold_periods=-1)


@pytest.mark.realtime
def test_the_links_thread_runs_under_sched_fifo_when_permitted(caplog):
    import os

    from peg_torchrl.robot import ControllerLink
    from peg_torchrl.robot.protocol import Mode

    with emulator_process(*EMULATOR_TASK, "watchdog_periods=100") as emu:
        link = ControllerLink("127.0.0.1", emu.port, 0.01,
                              LinkConfig(realtime=True, hold_periods=2, thread_priority=5))
        with link, caplog.at_level("WARNING", logger="peg_torchrl.hardware.link"):
            link.start()
            link.exchange(Mode.RESET, start_pose=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
            link.exchange(Mode.RUN, (0.0, 0.0, -5.0, 0.0, 0.0, 0.0))
            tid = link._pump.native_id
            policy = os.sched_getscheduler(tid)
            main_policy = os.sched_getscheduler(0)
    assert main_policy == os.SCHED_OTHER  # the caller's thread keeps the normal scheduler
    permitted = policy == os.SCHED_FIFO
    assert permitted or "cannot run the link's thread under SCHED_FIFO" in caplog.text


def test_a_link_lost_during_a_repeat_reaches_the_callers_next_command_and_it_is_not_sent():
    """The controller falls silent while the caller is late: the thread's repeat loses the
    link (safe-stop sent); the caller's next RUN raises that LinkLost instead of being sent."""
    from realtime_peers import fake_controller_process

    from peg_torchrl.robot import ControllerLink
    from peg_torchrl.robot.protocol import Mode

    with fake_controller_process(silent_after=3) as ctl:
        link = ControllerLink("127.0.0.1", ctl.port, 0.01, LinkConfig(realtime=True, hold_periods=50))
        with link:
            link.start()
            link.exchange(Mode.RUN)  # answer 2; the thread repeats it (answer 3), then silence
            time.sleep(0.2)  # late: the repeats go unanswered and the watchdog fires
            sent = link.stats.sent
            with pytest.raises(LinkLost, match="no valid reply"):
                link.exchange(Mode.RUN)
            assert link.stats.sent == sent and link.stats.links_lost == 1  # not sent after the loss
            assert link.lost_at_ns > link.last_good_ns
