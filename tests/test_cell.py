"""The non-ideal cell (peg_torchrl.envs.cell): each part does what its definition says, the
ideal cell changes nothing, the dm_control task and the batched simulations agree bit for
bit, the simulation, peg-robot-emulator and the compiled controller give one trajectory, and
bad values are refused before any episode."""

import dataclasses
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
import yaml

from peg_torchrl.emulator import EmulatorConfig, RobotEmulator
from peg_torchrl.envs import ScriptedExpert, make_env
from peg_torchrl.envs.cell import (
    EPISODE_FIELDS,
    ROBOT_PRESETS,
    CellModel,
    RandomizeConfig,
    RobotModelConfig,
    episode_key,
    normals,
    uniforms,
)
from peg_torchrl.envs.config import SimTaskConfig, TaskConfig
from peg_torchrl.envs.contract import RAW_KEYS, EpisodeRules, seeded_rng
from peg_torchrl.envs.model import CLEARANCE_FIELDS, build_mjcf
from peg_torchrl.envs.simulations import OBS_COLUMNS, PegInHoleSimulations
from peg_torchrl.envs.task import load

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
TASK = dict(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)


def sims(robot=None, randomize=None, n=1, seed=0, **task):
    config = SimTaskConfig.from_overrides(**{**TASK, **task}, robot=robot or {}, randomize=randomize or {})
    s = PegInHoleSimulations(config, n, 1)
    s.rngs = [seeded_rng(seed + i) for i in range(n)]
    return s


def run(s, actions, **reset):
    s.reset(**reset)
    out = [s.observation.copy()]
    for a in actions:
        s.step(np.full(s.n, a))
        out.append(s.observation.copy())
    return np.array(out)


# --- the generator ------------------------------------------------------------------------------
def test_the_counter_based_numbers_are_uniform_normal_and_keyed():
    keys = np.arange(1, 2001, dtype=np.uint64)
    u = uniforms(keys, np.zeros(2000, dtype=np.uint64), 8)
    assert 0.0 <= u.min() and u.max() < 1.0 and abs(u.mean() - 0.5) < 0.01
    z = normals(keys, np.ones(2000, dtype=np.uint64), 8)
    assert abs(z.mean()) < 0.02 and abs(z.std() - 1.0) < 0.02
    assert np.array_equal(u, uniforms(keys, np.zeros(2000, dtype=np.uint64), 8))  # a function of its inputs
    assert not np.array_equal(u[:, 0], uniforms(keys, np.ones(2000, dtype=np.uint64), 1)[:, 0])
    assert episode_key(0, 0) != episode_key(0, 1) != episode_key(1, 0)


# --- the ideal cell -----------------------------------------------------------------------------
def test_the_ideal_cell_is_the_default_and_changes_nothing():
    config = SimTaskConfig()
    assert config.robot.is_ideal() and not config.randomize.ranges()
    assert not CellModel(config.robot, config.randomize, 1, 0.01, 6.0, 0.06).active
    assert build_mjcf(config).find("actuator", "wrench_slide_x").tag == "motor"  # no lag dynamics
    env = make_env(0, **TASK)
    assert "cell" not in env.observation_spec.keys()


def test_the_robot_presets_in_python_and_yaml_are_equal():
    for name, preset in ROBOT_PRESETS.items():
        values = yaml.safe_load((ROOT / "conf" / "env" / "robot" / f"{name}.yaml").read_text()) or {}
        values.pop("defaults", None)
        assert RobotModelConfig(**values) == preset, name


# --- each part ----------------------------------------------------------------------------------
def test_latency_applies_the_command_of_latency_periods_ago():
    s = sims({"latency_periods": 2})
    s.reset()
    sent = []
    for a in (1, 3, 2, 0, 1):
        s.step(np.array([a]))
        sent.append(s._commanded[0].copy())
        applied = s._wrench_ctrl[0]
        expected = sent[-3] if len(sent) >= 3 else np.zeros(6)
        assert np.array_equal(applied, expected)
        assert np.array_equal(s.observation[0, OBS_COLUMNS["commanded_wrench"]], sent[-1])


def test_a_late_command_holds_the_previous_one():
    s = sims({"late_probability": 1.0})  # every command late: always the previous one
    s.reset()
    previous = np.zeros(6)
    for a in (1, 3, 0, 2):
        s.step(np.array([a]))
        assert np.array_equal(s._wrench_ctrl[0], previous)
        previous = s._commanded[0].copy()


def test_the_lag_is_a_first_order_filter_of_the_target():
    tau = 0.05
    s = sims({"wrench_lag_s": tau})
    s.reset()
    s.step(np.array([1]))  # push: a step of -10 N in z
    force = s.batch.bind("actuator_force")[0, s.model.actuator("wrench_slide_z").id]
    t = s.config.episode.control_timestep_s
    assert force == pytest.approx(-10.0 * (1 - np.exp(-t / tau)), rel=1e-9)


def test_the_sensor_reading_has_its_bias_drift_noise_compensation_and_resolution():
    n, steps = 100, 60
    base = run(sims(n=n), [3] * steps)  # action 3: no push, no wiggle: the peg retracts, free
    noisy = sims({"force_noise_n": 0.5, "torque_noise_nm": 0.01}, n=n)
    diff = run(noisy, [3] * steps)[:, :, OBS_COLUMNS["wrench"]] - base[:, :, OBS_COLUMNS["wrench"]]
    assert diff[..., :3].std() == pytest.approx(0.5, rel=0.05)
    assert diff[..., 3:].std() == pytest.approx(0.01, rel=0.05)
    biased = sims({"force_bias_n": 1.0}, n=n)
    diff = run(biased, [3] * steps)[:, :, OBS_COLUMNS["wrench"]] - base[:, :, OBS_COLUMNS["wrench"]]
    assert np.allclose(diff, diff[:1], atol=1e-9)  # one bias per episode
    assert diff[0, :, :3].std() == pytest.approx(1.0, rel=0.15)
    assert np.allclose(diff[..., 3:], 0.0, atol=1e-12)
    drift = sims({"force_drift_n_per_sqrt_s": 1.0}, n=n)
    diff = run(drift, [3] * steps)[:, :, OBS_COLUMNS["wrench"]] - base[:, :, OBS_COLUMNS["wrench"]]
    assert np.all(diff[0] == 0.0)  # it starts at zero
    t = steps * 0.01
    assert diff[-1, :, :3].std() == pytest.approx(np.sqrt(t), rel=0.15)  # a random walk: std √t
    quantised = sims({"force_resolution_n": 0.25, "torque_resolution_nm": 0.01}, n=4)
    w = run(quantised, [1, 0, 2, 3] * 10)[:, :, OBS_COLUMNS["wrench"]]
    assert np.allclose(w[..., :3] / 0.25, np.round(w[..., :3] / 0.25), atol=1e-9)
    assert np.allclose(w[..., 3:] / 0.01, np.round(w[..., 3:] / 0.01), atol=1e-9)
    comp = sims({"compensation_error_n": 2.0}, n=n)
    diff = run(comp, [3])[0, :, OBS_COLUMNS["wrench"]] - base[0, :, OBS_COLUMNS["wrench"]]
    assert diff[:, 2].std() == pytest.approx(2.0, rel=0.15)  # along the (nearly vertical) peg axis
    assert np.abs(diff[:, :2]).max() < 2.0 * 6.0 * np.sin(np.radians(2.5))  # the tilt's share only


def test_the_pose_is_read_against_the_hole_estimate_and_at_its_resolution():
    s = sims({"hole_position_error_um": 50.0, "hole_angle_error_deg": 0.1, "pose_resolution_um": 1.0,
              "angle_resolution_deg": 0.001}, n=50)
    ideal = sims(n=50)
    ideal.reset()
    s.reset()
    drawn = ideal.observation[:, OBS_COLUMNS["pose"]]  # the start the task drew (estimated frame)
    read = s.observation[:, OBS_COLUMNS["pose"]]
    assert np.allclose(read[:, :3], drawn[:, :3], atol=0.5e-3 + 1e-9)  # read as drawn, to the µm
    # the angles add as joint angles, read back as roll-pitch-yaw: equal up to products of angles
    assert np.allclose(read[:, 3:], drawn[:, 3:], atol=0.01)
    assert np.allclose(read[:, :3] * 1e3, np.round(read[:, :3] * 1e3), atol=1e-6)
    true_tip = 1e3 * s._tip_xpos  # mm: the true start is the drawn one plus the estimate's error
    error = s.cell_values[:, [EPISODE_FIELDS.index(f"hole_error_{a}_um") for a in "xyz"]] * 1e-3
    assert np.allclose(true_tip, drawn[:, :3] + error, atol=1e-9)
    assert error.std() == pytest.approx(0.05, rel=0.3)


def test_the_hole_angle_error_tilts_the_push():
    s = sims({"hole_angle_error_deg": 1.0})
    s.reset()
    s.step(np.array([1]))
    columns = [EPISODE_FIELDS.index(f"hole_error_{a}_deg") for a in ("roll", "pitch", "yaw")]
    roll, pitch, yaw = s.cell_values[0, columns]
    applied = s._wrench_ctrl[0, :3]
    assert np.linalg.norm(applied) == pytest.approx(10.0)
    # R = Rz Ry Rx applied to (0, 0, -10): its x and y follow the pitch and the roll
    assert applied[0] == pytest.approx(-10.0 * np.cos(np.radians(roll)) * np.sin(np.radians(pitch))
                                       * np.cos(np.radians(yaw)) - 10.0 * np.sin(np.radians(roll))
                                       * np.sin(np.radians(yaw)), rel=1e-9)


def test_the_parts_vary_per_episode_as_if_built_at_the_drawn_clearance_and_friction():
    s = sims({"clearance_range_um": [40.0, 60.0], "friction_range": [0.02, 0.3]}, n=3)
    s.reset()
    for i in range(3):
        c = s.cell_values[i, EPISODE_FIELDS.index("clearance_um")]
        f = s.cell_values[i, EPISODE_FIELDS.index("friction")]
        assert 40.0 <= c <= 60.0 and 0.02 <= f <= 0.3
        config = SimTaskConfig.from_overrides(**{**TASK, "clearance_um": c})
        built = mujoco.MjModel.from_xml_string(build_mjcf(config).to_xml_string())
        model = s.batch.get_model(i)
        for name in CLEARANCE_FIELDS:  # rbound (a bounding radius) is not affine: off by under 1 nm
            atol = 1e-9 if name == "geom_rbound" else 1e-12
            assert np.allclose(getattr(model, name), getattr(built, name), rtol=0, atol=atol), name
        assert np.all(model.geom_friction[:, 0] == f)
    assert len(set(s.cell_values[:, EPISODE_FIELDS.index("clearance_um")])) == 3


# --- one definition: dm_control, the batch, the emulators --------------------------------------
def test_the_dm_control_task_and_the_batch_agree_bit_for_bit_with_the_cell():
    config = SimTaskConfig.from_overrides(**TASK, robot="yrc1000",
                                          randomize={"latency_periods": [0, 2], "wrench_lag_s": [0.01, 0.1]})
    env = load(config=config)
    env.task._random = seeded_rng(4)
    batch = PegInHoleSimulations(config, 1, 1)
    batch.rngs = [seeded_rng(4)]
    batch.reset()
    ts = env.reset()
    for a in [0, 1, 1, 2, 0, 3, 1] * 20:
        batch.step(np.array([a]))
        ts = env.step(a)
        observation = np.concatenate([np.ravel(ts.observation[k]) for k in RAW_KEYS])
        assert np.array_equal(batch.observation[0], observation)
    assert np.array_equal(batch.cell_values[0], env.task.cell.values[0])


def emulated_episode(port, seed=3):
    """An env=hardware episode of a noisy expert and every exchange of it (the packets' numbers)."""
    from test_controller_c import recorded_episode

    return recorded_episode(port, seed, TaskConfig.from_overrides(**TASK),
                            ScriptedExpert(epsilon=0.3, seed=0).as_module())


def replayed(td, robot, seed=3, cell_seed=0) -> np.ndarray:
    """The hardware rollout's actions replayed in the simulation with the emulator's episode
    key: its float64 observations after the reset and after each step ``(steps + 1, 21)``."""
    s = sims(robot, seed=seed)
    s.rngs = [seeded_rng(seed)]
    return run(s, td["action"].argmax(-1).numpy().tolist(), cell_keys=[episode_key(cell_seed, 0)])[:, 0]


#: the yrc1000 cell with this task's clearance varying: every part of the model at work
CELL = {**dataclasses.asdict(ROBOT_PRESETS["yrc1000"]), "clearance_range_um": [45.0, 55.0]}
CELL_ARGS = ("robot=yrc1000", "task.robot.clearance_range_um=[45,55]")


def assert_same(td, exchanges, obs):
    """The emulated episode is the simulation's, bit for bit: the packets' float64 numbers
    (each reply's pose and measured wrench, at the reset and after each step; each RUN's
    wrench, which the reply reports as applied, and each step's penetration) equal the
    simulation's ``obs``, and so do the env's observations at the reset and after each step;
    each step's reward, done, terminated and truncated are the task's rules on them."""
    from test_controller_c import assert_bitwise_equal

    assert bool(td["next", "terminated"][-1])  # the expert inserted through the cell
    modes = [m.name for m, *_ in exchanges]
    assert modes == ["RESET", *["RUN"] * td.shape[0], "HOLD"], modes
    states = [st for *_, st in exchanges[:-1]]  # the reset's reply, then each RUN's
    for key in ("pose", "wrench"):
        got = np.array([getattr(st, key) for st in states], dtype=np.float64)
        assert_bitwise_equal(got, obs[:, OBS_COLUMNS[key]], f"the replies' {key}")
    sent = np.array([w for _, w, _, _ in exchanges[1:-1]], dtype=np.float64)
    assert_bitwise_equal(sent, obs[1:, OBS_COLUMNS["commanded_wrench"]], "the RUN wrenches")
    applied = np.array([st.applied_wrench for st in states[1:]], dtype=np.float64)
    assert_bitwise_equal(applied, sent, "the replies' applied wrench")
    penetration = np.array([st.penetration_um for st in states[1:]], dtype=np.float64)
    assert_bitwise_equal(penetration, obs[1:, OBS_COLUMNS["penetration_um"].start], "the penetration")
    for key, columns in OBS_COLUMNS.items():  # the env's observations: float32 by the specs
        got = torch.cat([td[key][:1], td["next", key]]).numpy().reshape(len(obs), -1)
        assert_bitwise_equal(got, obs[:, columns].astype(np.float32).reshape(len(obs), -1), key)
    # Reward and flags: the env judges success on the depth the controller reports (all a PC
    # has), the simulation on the true depth (docs/robustness.md), so with the hole
    # estimate's error the two may end on different steps. Expected: the task's rules
    # applied to the simulated readings.
    rules = EpisodeRules(TaskConfig.from_overrides(**TASK))
    failed = rules.failed(obs[1:, OBS_COLUMNS["physics_error"].start] > 0)
    success = rules.succeeded(obs[1:, OBS_COLUMNS["depth"].start], failed)
    expected = dict(zip(("terminated", "truncated"), rules.end(np.arange(1, len(obs)), success, failed)),
                    reward=rules.reward(success).astype(np.float32))
    expected["done"] = expected["terminated"] | expected["truncated"]
    for key in ("reward", "done", "terminated", "truncated"):
        assert_bitwise_equal(td["next", key].numpy()[:, 0], expected[key], key)


def test_the_python_emulator_is_the_simulated_cell():
    config = SimTaskConfig.from_overrides(**TASK, robot=CELL)
    with RobotEmulator(config, EmulatorConfig(port=0, watchdog_periods=100)) as emu:
        td, exchanges = emulated_episode(emu.address[1])
    assert_same(td, exchanges, replayed(td, CELL))


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                    reason="no C toolchain (.ci/run installs gcc and make)")
def test_the_compiled_controller_is_the_simulated_cell():
    from realtime_peers import emulator_process

    overrides = ("clearance_um=50", "task.geometry.hole_depth_mm=3", "task.episode.time_limit_s=2.5",
                 "watchdog_periods=100", "backend=c", *CELL_ARGS)
    with emulator_process(*overrides) as peer:
        td, exchanges = emulated_episode(peer.port)
    assert_same(td, exchanges, replayed(td, CELL))


# --- data and bad input -------------------------------------------------------------------------
def test_each_episode_records_the_cell_it_ran_with():
    env = make_env(0, num_envs=2, robot={"latency_periods": 1}, randomize={"friction": [0.05, 0.2]}, **TASK)
    td = env.rollout(5, ScriptedExpert().as_module())
    cell = td["next", "cell"]
    assert cell.shape == (2, 5, len(EPISODE_FIELDS)) and cell.dtype == torch.float64
    friction = cell[..., EPISODE_FIELDS.index("friction")]
    assert torch.all(friction == friction[:, :1]) and friction[0, 0] != friction[1, 0]
    assert torch.all(cell[..., EPISODE_FIELDS.index("latency_periods")] == 1)


def test_randomised_values_come_from_the_task_rng_and_cover_their_range():
    s = sims(randomize={"latency_periods": [0, 3], "force_noise_n": [0.0, 0.4]}, n=400)
    s.reset()
    latency = s.cell_values[:, EPISODE_FIELDS.index("latency_periods")]
    assert set(latency) == {0, 1, 2, 3}
    noise = s.cell_values[:, EPISODE_FIELDS.index("force_noise_n")]
    assert 0.0 <= noise.min() < 0.05 and 0.35 < noise.max() <= 0.4
    again = sims(randomize={"latency_periods": [0, 3], "force_noise_n": [0.0, 0.4]}, n=400)
    again.reset()
    assert np.array_equal(again.cell_values, s.cell_values)  # seeded


@pytest.mark.parametrize("bad, message", [
    ({"robot": {"latency_periods": -1}}, "robot.latency_periods=-1 is invalid"),
    ({"robot": {"force_noise_n": -0.1}}, "robot.force_noise_n=-0.1 is invalid"),
    ({"robot": {"wrench_lag_s": -0.01}}, "robot.wrench_lag_s=-0.01 is invalid"),
    ({"robot": {"friction_range": [0.3, 0.1]}},
     "robot.friction_range=[0.3, 0.1] is invalid: expected [low, high] with low <= high"),
    ({"randomize": {"force_bias_n": [-1, 1]}}, "randomize.force_bias_n=[-1.0, 1.0] is invalid"),
    ({"randomize": {"late_probability": [0.5, 2]}}, "robot.late_probability=2.0 is invalid"),
    ({"randomize": {"clearance_um": [8, 4]}}, "randomize.clearance_um=[8.0, 4.0] is invalid"),
    ({"randomize": {"latency_periods": [0, 1.5]}}, "whole numbers"),
    ({"robot": "abb"}, "robot='abb' is invalid: expected a mapping or one of ['ideal', 'yrc1000']"),
])
def test_bad_cell_values_are_refused_by_name(bad, message):
    with pytest.raises(ValueError) as info:
        SimTaskConfig.from_overrides(**bad)
    assert message in str(info.value)


def test_the_contract_of_the_robot_refuses_a_cell():
    with pytest.raises(ValueError, match="simulator setting"):
        TaskConfig.from_overrides(latency_periods=1)


def test_a_latency_at_the_watchdog_time_is_refused_by_the_emulator():
    late = SimTaskConfig.from_overrides(**TASK, robot={"latency_periods": 3})
    with pytest.raises(ValueError, match=r"robot.latency_periods=3 is invalid: expected 0..2 control"):
        RobotEmulator(late, EmulatorConfig(port=0, watchdog_periods=3))
    jitter = SimTaskConfig.from_overrides(**TASK, robot={"latency_periods": 2, "late_probability": 0.01})
    with pytest.raises(ValueError, match=r"expected 0..1 control periods"):
        RobotEmulator(jitter, EmulatorConfig(port=0, watchdog_periods=3))
    randomized = SimTaskConfig.from_overrides(**TASK, randomize={"latency_periods": [0, 5]})
    with pytest.raises(ValueError, match=r"randomize.latency_periods=5 is invalid"):
        RobotEmulator(randomized, EmulatorConfig(port=0, watchdog_periods=4))


def test_the_compiled_controller_refuses_randomisation_and_motoplus_a_cell(tmp_path):
    from peg_torchrl.compiled_controller import cell_arguments, motoplus_command

    task = SimTaskConfig.from_overrides(randomize={"friction": [0.05, 0.1]})
    with pytest.raises(ValueError, match="randomize=.* is invalid with backend=c"):
        cell_arguments(task, EmulatorConfig(), tmp_path / "m.mjb")
    with pytest.raises(ValueError, match="invalid with backend=motoplus"):
        motoplus_command(Path("x"), tmp_path / "m.mjb", SimTaskConfig.from_overrides(robot="yrc1000"),
                         EmulatorConfig())
    assert cell_arguments(SimTaskConfig(), EmulatorConfig(), tmp_path / "m.mjb") == []


def test_randomize_ranges_name_the_robot_model_fields():
    names = {f.name for f in dataclasses.fields(RandomizeConfig)}
    assert names == {f.name for f in dataclasses.fields(RobotModelConfig) if "range" not in f.name} | {
        "clearance_um", "friction"}


# --- domain randomisation in training -----------------------------------------------------------
def test_randomised_demos_and_gail_bc_ppo_runs_record_their_cells(tmp_path):
    """Demos recorded, and GAIL, BC and PPO trained and evaluated, with env.randomize: each
    demo episode and each held-out episode keeps the cell values it ran with."""
    import json

    from hydra import compose, initialize_config_module

    from peg_torchrl.conf_schema import register
    from peg_torchrl.data import read_demos
    from peg_torchrl.trainers import build_env, train

    register()
    common = ["experiment=smoke", "env.task.episode.time_limit_s=2.5", f"demos.path={tmp_path / 'demos'}",
              "n_demos=2", "eval.episodes=2", "progress=false", "plots=false",
              "env.randomize.friction=[0.04,0.1]", "env.randomize.latency_periods=[0,1]"]
    sizes = {"gail": ["algo.episodes=1", "algo.discriminator_iters=2"], "bc": ["algo.epochs=2"],
             "ppo": ["algo.episodes=1", "algo.ppo_epochs=1"]}
    for algo, extra in sizes.items():
        with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
            cfg = compose(config_name="config", overrides=[*common, f"algo={algo}", *extra])
        train(cfg, tmp_path / algo)
        episodes = json.loads((tmp_path / algo / "metrics.json").read_text())["eval"]["episodes"]
        frictions = [e["cell"]["friction"] for e in episodes]
        assert all(0.04 <= f <= 0.1 for f in frictions) and len(set(frictions)) == 2, algo
    meta = read_demos(tmp_path / "demos", env=build_env(cfg)).meta  # each episode's record has its cell
    frictions = [e["cell"]["friction"] for e in meta["episodes"]]
    assert all(0.04 <= f <= 0.1 for f in frictions) and len(set(frictions)) == 2


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                    reason="no C toolchain (.ci/run installs gcc and make)")
@pytest.mark.parametrize("bad, named", [
    ("latency_periods=-1", "--cell latency_periods is invalid"),
    ("latency_periods=1.5", "--cell latency_periods is invalid"),
    ("friction_range=0.3:0.1", "--cell friction_range is invalid"),
    ("force_noise_n=lots", "--cell force_noise_n=lots is invalid"),
    ("colour=blue", "--cell colour=blue is invalid"),
])
def test_the_compiled_controller_names_a_bad_cell_argument(tmp_path, bad, named):
    import subprocess

    from peg_torchrl.compiled_controller import build, write_model

    model = write_model(SimTaskConfig.from_overrides(**TASK), tmp_path / "m.mjb")
    out = subprocess.run([str(build("c")), "--model", str(model), "--port", "0", "--cell", bad,
                          "--duration-s", "0.01"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and named in out.stderr, out.stderr


@pytest.mark.parametrize("override", ["env/robot=yrc1000", "env.robot.latency_periods=1",
                                      "env.randomize.friction=[0.1,0.2]"])
def test_a_cell_with_env_hardware_is_refused_naming_the_emulator(override, capsys):
    from peg_torchrl.cli import check_renamed

    with pytest.raises(SystemExit) as info:
        check_renamed("peg-eval", ["env=hardware", override])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"{override} is invalid with env=hardware" in err and "peg-robot-emulator robot=" in err
