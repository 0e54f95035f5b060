"""The batched simulations on MuJoCo's thread pool: bit-identical to the dm_control env and
at any number of workers, a failing simulation ends only its own episode, and bad
``workers`` values are refused with the field and the range."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from mujoco import batch as mj_batch
from torchrl.envs.utils import step_mdp

from peg_torchrl.envs import ScriptedExpert, SimTaskConfig, load, make_env
from peg_torchrl.envs.contract import RAW_KEYS, seeded_rng
from peg_torchrl.envs.simulations import PegInHoleSimulations, available_cores, resolve_workers

TASK = dict(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=1.5)


def dm_control_episode(seed: int, steps: int):
    """Observations (flattened float64) and actions of the expert on a dm_control env
    seeded as simulation ``seed`` of ``seed_simulations``."""
    env = load(config=SimTaskConfig.from_overrides(**TASK))
    env.task._random = seeded_rng(seed)
    expert = ScriptedExpert()
    ts = env.reset()
    obs, actions, flags = [np.concatenate([np.ravel(ts.observation[k]) for k in RAW_KEYS])], [], []
    while len(actions) < steps:
        a = expert.act(ts)
        actions.append(a)
        ts = env.step(a)
        obs.append(np.concatenate([np.ravel(ts.observation[k]) for k in RAW_KEYS]))
        flags.append((env.task.terminated, env.task.truncated, float(ts.reward)))
        if ts.last():
            break
    return np.array(obs), actions, flags


@pytest.mark.parametrize("workers", [1, 2])
def test_each_simulation_is_the_dm_control_episode_bit_for_bit(workers):
    seeds = [3, 4, 5]
    episodes = [dm_control_episode(s, 120) for s in seeds]
    sims = PegInHoleSimulations(SimTaskConfig.from_overrides(**TASK), len(seeds), workers)
    sims.rngs = [seeded_rng(s) for s in seeds]
    sims.reset()
    for i, (obs, _, _) in enumerate(episodes):
        assert np.array_equal(sims.observation[i], obs[0])
    for t in range(max(len(a) for _, a, _ in episodes)):
        ids = [i for i, (_, a, _) in enumerate(episodes) if t < len(a)]
        sims.step(np.array([episodes[i][1][t] for i in ids]), ids)
        for i in ids:
            obs, _, flags = episodes[i]
            assert np.array_equal(sims.observation[i], obs[t + 1]), (i, t)
            assert (sims.terminated[i], sims.truncated[i], sims.reward[i]) == flags[t], (i, t)


def rollout_trace(workers: int, seed: int = 11, steps: int = 160):
    """Every output of a batched env with partial resets, driven by the expert module."""
    env = make_env(seed, num_envs=4, workers=workers, **TASK)
    assert env.base_env.workers == workers
    policy = ScriptedExpert().as_module()
    td = env.reset()
    out = []
    for _ in range(steps):
        td = env.step(policy(td))
        out.append(td["next"].select(*RAW_KEYS, "observation", "reward", "done", "terminated",
                                     "truncated").clone())
        td = env.maybe_reset(step_mdp(td, keep_other=True))
    return torch.stack(out)


def test_results_do_not_depend_on_the_number_of_workers():
    one, two = rollout_trace(1), rollout_trace(2)
    assert bool(one["done"].any())  # episodes ended and the batch reset them partially
    for key in one.keys():
        assert torch.equal(one[key], two[key]), key


def test_a_simulation_that_raises_ends_its_own_episode_only(monkeypatch):
    config = SimTaskConfig.from_overrides(**TASK)
    reference = PegInHoleSimulations(config, 3, 1)
    sims = PegInHoleSimulations(config, 3, 2)
    for s in (reference, sims):
        s.rngs = [seeded_rng(k) for k in range(3)]
        s.reset()
    real_step = sims.batch.step

    def step_failing_sim_1(ids=None, nstep=1, stage=0):
        # MuJoCo's batch contract: the failing simulation keeps its state, the others run
        real_step(np.array([0, 2]), nstep, stage)
        raise mj_batch.SimulationError(np.array([1]), "injected error", 3)

    push = np.array([1, 1, 1])
    reference.step(push)
    monkeypatch.setattr(sims.batch, "step", step_failing_sim_1)
    before = sims.observation[1].copy()
    sims.step(push)
    assert sims.physics_error.tolist() == [False, True, False]
    assert sims.truncated.tolist() == [False, True, False] and not sims.terminated.any()
    for i in (0, 2):  # the other simulations' steps are kept
        assert np.array_equal(sims.observation[i], reference.observation[i])
    assert np.array_equal(sims.observation[1, :6], before[:6])  # its pose: the state before the call


def test_a_non_finite_state_is_a_physics_failure_of_that_simulation():
    sims = PegInHoleSimulations(SimTaskConfig.from_overrides(**TASK), 2, 2)
    sims.rngs = [seeded_rng(k) for k in range(2)]
    sims.reset()
    sims.batch.bind("qvel")[1, 0] = np.nan  # what a diverging solver leaves behind
    sims.step(np.array([1, 1]))
    assert sims.physics_error.tolist() == [False, True]
    assert sims.truncated.tolist() == [False, True]
    assert sims.observation[1, -1] == 1.0 and sims.observation[0, -1] == 0.0


def test_docstring_examples_run():
    import doctest

    from peg_torchrl.envs import simulations

    result = doctest.testmod(simulations, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_workers_resolve_and_bad_values_are_refused():
    assert resolve_workers("auto", 1) == 1
    assert resolve_workers("auto", 64) == min(64, available_cores())
    assert resolve_workers(2, 4) == 2
    for bad in (0, -1, 5, "two", 1.5, True):
        with pytest.raises(ValueError, match=r"workers=.* is invalid: expected 'auto' or an int in 1\.\.4"):
            resolve_workers(bad, 4)
    with pytest.raises(ValueError, match=r"workers=2 is invalid: expected 'auto' or an int in 1\.\.1"):
        make_env(0, workers=2)


def test_physics_snapshot_is_the_observed_simulation():
    env = make_env(0, num_envs=2, transforms=False, **TASK)
    td = env.reset()
    td["action"] = torch.nn.functional.one_hot(torch.tensor([1, 1]), 4)
    td = env.step(td)
    physics = env.physics
    pose = td["next", "pose"][0].double().numpy()
    assert np.allclose(physics.peg_pose(), pose, atol=1e-4)
    assert physics.data.time == pytest.approx(0.01)
    with pytest.raises(ValueError, match="i=2 is invalid"):
        env.simulations.physics(2)


def test_training_is_the_same_at_any_number_of_workers(tmp_path):
    # a smoke GAIL run with two simulations per iteration and a batched held-out evaluation
    from hydra import compose, initialize_config_module

    from peg_torchrl.conf_schema import register
    from peg_torchrl.trainers import train

    register()
    tiny = ["experiment=smoke", "algo.episodes=2",
            "algo.episodes_per_iter=2", "algo.ppo_epochs=1", "eval.episodes=2", "n_demos=2",
            "progress=false", "plots=false",
            f"demos.path={tmp_path / 'demos'}"]
    runs = []
    for workers in (1, 2):
        with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
            cfg = compose(config_name="config", overrides=[*tiny, f"env.workers={workers}"])
        run_dir = tmp_path / f"w{workers}"
        result = train(cfg, run_dir)
        history = json.loads((run_dir / "metrics.json").read_text())["history"]
        for row in history:
            row.pop("wall_s")
        policy = torch.load(run_dir / "policy.pt", weights_only=False)["state_dict"]
        runs.append((history, result["eval"], policy))
    (h1, e1, p1), (h2, e2, p2) = runs
    assert h1 == h2 and e1 == e2
    assert p1.keys() == p2.keys() and all(torch.equal(p1[k], p2[k]) for k in p1)
