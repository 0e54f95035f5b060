"""One task contract for sim and robot: the dm_control task, the batched TorchRL env and the
robot env (against the controller emulator over UDP) replay the same recorded actions and
agree on specs, termination/truncation flags and insertion times — for a success, a time
limit and a physics failure; the config split between the task and the simulator."""

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module
from hydra.errors import ConfigCompositionException
from torchrl.envs.utils import step_mdp

from peg_torchrl.conf_schema import register
from peg_torchrl.emulator import EmulatorConfig, RobotEmulator
from peg_torchrl.envs import ScriptedExpert, load, make_env
from peg_torchrl.envs.config import SIMULATOR_GROUPS, SimTaskConfig, TaskConfig
from peg_torchrl.envs.contract import RAW_OBS_SHAPES, EpisodeRules, seeded_rng
from peg_torchrl.envs.hardware import make_hardware_env
from peg_torchrl.envs.specs import make_specs

register()
torch.set_num_threads(1)

TASK = dict(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)
LOOSE = dict(realtime=False, watchdog_periods=100, reply_timeout_s=0.5)

#: name -> (extra task settings, how the actions are recorded, expected ending)
SCENARIOS = {
    "success": ({}, "expert", "terminated"),
    "time_limit": ({"time_limit_s": 0.4}, "idle", "truncated"),
    # a penetration limit below what any contact gives: the first contact is a physics failure
    "physics_failure": ({"max_penetration_um": 1e-3}, "push", "truncated"),
}


def dm_env(seed: int, extra: dict):
    """The dm_control task on the task RNG of a TorchRL env seeded ``seed`` (``load(seed=int)``
    seeds a ``RandomState`` directly, as dm_control.suite does)."""
    return load(seed=seeded_rng(seed), **{**TASK, **extra})


def recorded_actions(extra: dict, how: str, seed: int) -> list[int]:
    """The action indices of one episode on the dm_control task (the recording)."""
    env = dm_env(seed, extra)
    expert = ScriptedExpert(seed=seed, epsilon=0.2)
    ts, actions = env.reset(), []
    while not ts.last():
        a = expert.act(ts) if how == "expert" else {"idle": 3, "push": 1}[how]
        actions.append(int(a))
        ts = env.step(a)
    return actions


def replay_dm_control(actions, extra, seed):
    env = dm_env(seed, extra)
    env.reset()
    flags = []
    for a in actions:
        ts = env.step(a)
        flags.append((ts.last() and ts.discount == 0, ts.last() and ts.discount == 1))
    return flags, env.task.insertion_time_s


def replay_torchrl(env, actions):
    td, flags = env.reset(), []
    for a in actions:
        td["action"] = torch.nn.functional.one_hot(torch.tensor(a), 4)
        td = env.step(td)
        flags.append((bool(td["next", "terminated"]), bool(td["next", "truncated"])))
        td = step_mdp(td)
    return flags


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_three_envs_replay_a_recording_with_the_same_flags_and_insertion_time(scenario):
    extra, how, ending = SCENARIOS[scenario]
    seed = 4
    actions = recorded_actions(extra, how, seed)
    dm_flags, dm_time = replay_dm_control(actions, extra, seed)

    sim = make_env(seed, transforms=False, **{**TASK, **extra})
    sim_flags = replay_torchrl(sim, actions)
    sim_time = float(sim.simulations.insertion_time_s[0])
    sim_time = None if np.isnan(sim_time) else sim_time

    task = SimTaskConfig.from_overrides(**{**TASK, **extra})
    with RobotEmulator(task, EmulatorConfig(port=0, watchdog_periods=100)) as emu:
        hw = make_hardware_env(seed, host="127.0.0.1", port=emu.address[1], task=task.task(), link=LOOSE,
                               transforms=False)
        try:
            assert hw.observation_spec == sim.observation_spec and hw.action_spec == sim.action_spec
            assert hw.full_done_spec == sim.full_done_spec and hw.reward_spec == sim.reward_spec
            hw_flags = replay_torchrl(hw, actions)
            hw_time = hw.insertion_time_s
        finally:
            hw.close()

    assert dm_flags == sim_flags == hw_flags
    assert dm_time == sim_time == hw_time
    assert not any(t or tr for t, tr in dm_flags[:-1])  # only the last step ends the episode
    last = dm_flags[-1]
    assert last == ((True, False) if ending == "terminated" else (False, True))
    if ending == "terminated":
        assert dm_time == pytest.approx(len(actions) * 0.01)
    else:
        assert dm_time is None
    if scenario == "time_limit":
        assert len(actions) == EpisodeRules(task).max_steps == 40
    if scenario == "physics_failure":  # ended by the failure rule, long before the time limit
        assert 0 < len(actions) < EpisodeRules(task).max_steps // 2


def test_specs_come_from_the_contract():
    dm = load(seed=0, **TASK)
    assert {k: tuple(v.shape) for k, v in dm.observation_spec().items()} == dict(RAW_OBS_SHAPES)
    for mode in ("discrete", "wrench"):
        sim = make_env(0, transforms=False, mode=mode, **TASK)
        specs = make_specs(sim.config.actions)
        assert sim.observation_spec == specs["observation_spec"] and sim.action_spec == specs["action_spec"]
        batched = make_env(0, transforms=False, mode=mode, num_envs=3, **TASK)
        assert batched.action_spec == make_specs(sim.config.actions, (3,))["action_spec"]


def test_episode_rules():
    rules = EpisodeRules(TaskConfig.from_overrides(hole_depth_mm=3.0, time_limit_s=2.5))
    assert rules.max_steps == 250 and rules.success_depth_mm == 2.5
    assert rules.end(250, True, False) == (False, True)  # the time limit first, as dm_control
    assert rules.end(10, True, False) == (True, False)
    assert rules.end(10, False, True) == (False, True)
    assert rules.end(10, False, False) == (False, False)
    assert rules.failed(False, 25.0) and not rules.failed(False, 1.0) and rules.failed(True)
    assert not rules.succeeded(2.6, failed=True) and rules.succeeded(2.5, failed=False)
    assert rules.reward(False) == pytest.approx(-0.01) and rules.reward(True) == pytest.approx(9.99)


def test_task_config_is_the_contract_and_the_simulator_adds_its_groups():
    assert set(TaskConfig.groups()) == {"geometry", "actions", "start", "episode"}
    assert set(SIMULATOR_GROUPS) == {"contact", "controller", "robot", "randomize"}
    sim = SimTaskConfig.from_overrides(friction=0.1, tilt_range_deg=1.0)
    assert sim.task() == TaskConfig.from_overrides(tilt_range_deg=1.0)
    with pytest.raises(ValueError, match=r"'friction' is a simulator setting \(contact.friction\)"):
        TaskConfig.from_overrides(friction=0.1)
    with pytest.raises(ValueError, match=r"'contact' is a simulator setting"):
        TaskConfig.from_overrides(contact={"friction": 0.1})
    # a plain task contract runs in simulation with the default simulator
    env = make_env(0, task=TaskConfig.from_overrides(clearance_um=50.0), transforms=False)
    assert env.config.contact == SimTaskConfig().contact


def compose_eval(overrides):
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        return compose(config_name="eval", overrides=overrides)


def test_a_simulator_key_under_env_hardware_is_a_composition_error_naming_it():
    cfg = compose_eval(["env=sim", "env.task.contact.friction=0.1"])
    assert cfg.env.task.contact.friction == 0.1
    for key in ("env.task.contact.friction=0.1", "env.task.controller.rotational_stiffness_nm_per_rad=2"):
        with pytest.raises(ConfigCompositionException) as info:
            compose_eval(["env=hardware", key])
        message = str(info.value) + str(info.value.__cause__)
        assert key.split("=")[0] in message and key.split(".")[2] in message
    cfg = compose_eval(["env=hardware", "env.task.episode.time_limit_s=5"])
    assert cfg.env.task.episode.time_limit_s == 5.0 and "contact" not in cfg.env.task
    assert np.isfinite(cfg.env.task.geometry.clearance_um)
