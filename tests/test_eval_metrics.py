"""Evaluation metrics against hand-computed cases: Wilson interval, insertion times with
failures at the time limit, outcomes (jam / slow / not engaged), the summary, and the
episode loop on the real env (time limit, contact and wrist forces)."""

import math

import numpy as np
import pytest
import torch

from peg_torchrl.envs import ScriptedExpert, make_env
from peg_torchrl.evaluation import (
    EpisodeResult,
    contact_normal_force_n,
    episode_outcome,
    insertion_time,
    run_episodes,
    summarize,
    wilson_interval,
)
from peg_torchrl.evaluation.policies import make_policy
from peg_torchrl.evaluation.run import evaluate_policy
from peg_torchrl.trainers.common import evaluate

torch.set_num_threads(1)


def test_wilson_interval_hand_computed():
    # 50/100, z = 1.959964: centre 0.5, half-width z*sqrt(0.0025 + z^2/40000)/(1 + z^2/100)
    z = 1.959964
    half = z * math.sqrt(0.25 / 100 + z * z / 40000) / (1 + z * z / 100)
    lo, hi = wilson_interval(50, 100)
    assert (lo, hi) == (pytest.approx(0.5 - half, abs=1e-12), pytest.approx(0.5 + half, abs=1e-12))
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    # 97/100 (docs/DESIGN: 91.5-99.0 %)
    lo, hi = wilson_interval(97, 100)
    assert lo == pytest.approx(0.9155, abs=1e-4) and hi == pytest.approx(0.9897, abs=1e-4)
    # 1/1: lower bound z^2-free hand value 1/(1 + z^2) = 0.2065
    assert wilson_interval(1, 1)[0] == pytest.approx(1 / (1 + z * z), abs=1e-9)
    with pytest.raises(ValueError, match="successes=11 is invalid: expected 0..10"):
        wilson_interval(11, 10)


@pytest.mark.parametrize("n", [1, 4, 10, 50, 100])
def test_wilson_interval_holds_the_rate_at_the_ends(n):
    # k/k once gave an upper bound of 0.9999999999999999: below the rate, a negative error bar
    assert wilson_interval(n, n)[1] == 1.0 and wilson_interval(0, n)[0] == 0.0
    for k in range(n + 1):
        lo, hi = wilson_interval(k, n)
        assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_failures_count_at_the_time_limit():
    assert insertion_time(True, 123, 0.01, 30.0) == pytest.approx(1.23)
    assert insertion_time(False, 123, 0.01, 30.0) == 30.0       # e.g. a physics error at 1.23 s
    assert insertion_time(False, 123, 0.01, None) == pytest.approx(1.23)  # limit unknown


def _ep(success, t, outcome, pen=0.5, force=None):
    return EpisodeResult(success=success, duration_s=t, max_penetration_um=pen,
                         physics_error=outcome == "physics_error", final_depth_mm=3.0 if success else 1.0,
                         outcome=outcome, max_contact_force_n=force)


def test_summary_hand_computed():
    eps = [_ep(True, 5.0, "success", 0.4, 12.0), _ep(True, 7.0, "success", 0.9, 30.0),
           _ep(False, 30.0, "jam", 0.7, 80.0), _ep(False, 30.0, "not_engaged", 0.1, None)]
    s = summarize(eps)
    assert s.success_rate == 0.5 and s.success_ci95 == wilson_interval(2, 4)
    assert s.insertion_time_mean_s == pytest.approx(18.0)          # (5 + 7 + 30 + 30) / 4
    assert s.insertion_time_median_s == pytest.approx(18.5)        # (7 + 30) / 2
    assert s.insertion_time_p90_s == pytest.approx(30.0)
    assert s.success_time_median_s == pytest.approx(6.0)
    assert s.jam_rate == 0.25 and s.outcomes["jam"] == 1 and s.outcomes["not_engaged"] == 1
    assert s.max_contact_force_n == 80.0 and s.max_penetration_um == 0.9
    md = s.markdown("hand")
    assert "| success rate (Wilson 95 % CI) | 50.0 % (2/4;" in md and "| jam rate | 25.0 % |" in md
    assert "18.00 / 18.50 / 30.00" in md
    with pytest.raises(ValueError, match="expected at least one episode"):
        summarize([])


def test_episode_outcomes():
    dt = 0.01
    assert episode_outcome(True, False, [0, 1, 3], dt) == "success"
    assert episode_outcome(False, True, [0, 1, 1], dt) == "physics_error"
    assert episode_outcome(False, False, np.zeros(300), dt) == "not_engaged"
    # in, then pulled out again: ends above the hole
    assert episode_outcome(False, False, np.r_[np.linspace(0, 1, 100), np.zeros(200)], dt) == "not_engaged"
    # stuck at 1.5 mm: < 0.02 mm of descent in the last second (100 steps)
    stuck = np.r_[np.linspace(0, 1.5, 200), np.full(150, 1.5) + np.linspace(0, 0.019, 150)]
    assert episode_outcome(False, False, stuck, dt) == "jam"
    # still moving: 0.05 mm in the last second
    slow = np.r_[np.linspace(0, 1.5, 200), 1.5 + np.linspace(0, 0.075, 150)]
    assert episode_outcome(False, False, slow, dt) == "slow"
    # a 0.5 s episode: progress over its whole length
    assert episode_outcome(False, False, np.full(50, 0.3), dt) == "jam"


def test_run_episodes_counts_failures_at_the_limit_and_measures_forces():
    # 0.3 s episodes on the 50 µm smoke hole: pushing cannot reach the bottom in time
    env = make_env(seed=0, clearance_um=50.0, num_envs=2, task={"geometry": {"hole_depth_mm": 3.0},
                                                               "episode": {"time_limit_s": 0.3}})
    results = run_episodes(env, make_policy("push", env), 3, traces=2)
    assert len(results) == 3
    for r in results:
        assert not r.success and r.duration_s == 0.3 and r.steps == 30
        assert r.outcome in ("slow", "jam", "not_engaged")
        assert r.max_wrist_force_n is not None and r.max_wrist_force_n > 0
        assert r.max_contact_force_n is not None and r.max_contact_force_n >= 0
    traced = [r for r in results if r.trace is not None]
    assert len(traced) == 2 and traced[0].trace["pose"].shape == (30, 6)
    assert (traced[0].trace["action"] == 1).all()  # plain push
    assert np.allclose(traced[0].trace["t"][:2], [0.01, 0.02])


def test_batched_evaluation_runs_the_starts_of_the_sequential_one():
    # The deterministic expert on 3 starts of the 50 µm smoke hole: one episode at a time, or
    # the 3 in one batch of 4 simulations (the 4th is ignored) - the same episodes.
    task = {"geometry": {"hole_depth_mm": 3.0}, "episode": {"time_limit_s": 2.5}}
    expert = ScriptedExpert(seed=0).as_module()
    one = evaluate(make_env(seed=0, clearance_um=50.0, task=task), expert, 3, 1000)
    env = make_env(seed=0, clearance_um=50.0, task=task, num_envs=4)
    batched = evaluate(env, expert, 3, 1000)
    assert [e["duration_s"] for e in one.episodes] == [e["duration_s"] for e in batched.episodes]
    assert len({e["duration_s"] for e in one.episodes}) > 1  # different starts
    assert one.to_dict() == batched.to_dict()


def test_first_per_sim_keeps_first_episodes_in_sim_order_and_stops_stepping_them():
    # Sims 0 and 1 run to the 0.3 s limit; sim 2 is not needed.
    env = make_env(seed=0, clearance_um=50.0, num_envs=3, task={"geometry": {"hole_depth_mm": 3.0},
                                                               "episode": {"time_limit_s": 0.3}})
    sims = env.base_env.simulations
    results = run_episodes(env, make_policy("push", env), 2, first_per_sim=True)
    assert [r.steps for r in results] == [30, 30]  # sims 0 and 1, in that order; sim 2 ignored
    time_s = sims.time_s()
    assert time_s[0] == pytest.approx(0.3) and time_s[1] == pytest.approx(0.3)
    assert time_s[2] == 0.0  # not stepped beyond its reset: it was not needed
    with pytest.raises(ValueError, match="n_episodes=4 is invalid with first_per_sim"):
        run_episodes(env, make_policy("push", env), 4, first_per_sim=True)


def test_peg_eval_episodes_do_not_depend_on_num_envs():
    # Episode j runs on the start of seed + j whatever the batch: the scripted expert (its
    # own seeded wiggle) gives the same episodes, in start order, traces on the first two.
    task = {"geometry": {"hole_depth_mm": 3.0}, "episode": {"time_limit_s": 2.5}}
    runs = []
    for num_envs in (None, 2):
        env = make_env(seed=0, clearance_um=50.0, task=task, num_envs=num_envs)
        _, episodes = evaluate_policy(env, make_policy("scripted", env), 3, seed=7, traces=2)
        runs.append(episodes)
    assert [e.duration_s for e in runs[0]] == [e.duration_s for e in runs[1]]
    assert [e.trace is not None for e in runs[1]] == [True, True, False]
    assert np.array_equal(runs[0][1].trace["pose"], runs[1][1].trace["pose"])


def test_seed_simulations_gives_the_unbatched_starts():
    batched = make_env(seed=0, clearance_um=50.0, num_envs=3, transforms=False)
    batched.seed_simulations([5, 6, 7])
    poses = batched.reset()["pose"]
    for i, seed in enumerate((5, 6, 7)):
        assert torch.equal(make_env(seed=seed, clearance_um=50.0, transforms=False).reset()["pose"], poses[i])
    with pytest.raises(ValueError, match="seeds has 2 entries: expected one per simulation"):
        batched.seed_simulations([1, 2])


def test_contact_force_matches_the_constraint_forces():
    # elliptic cones: a contact's normal force is its first constraint row
    env = make_env(seed=1, clearance_um=50.0, task={"geometry": {"hole_depth_mm": 3.0}})
    policy = make_policy("push", env)
    td = env.reset()
    seen = 0
    for _ in range(150):
        td = env.step(policy(td))
        physics = env.base_env.physics  # the simulation's MjData now
        data = physics.data.ptr
        if data.ncon:
            expected = float(np.abs(data.efc_force[data.contact.efc_address[:data.ncon]]).sum())
            assert contact_normal_force_n(physics) == pytest.approx(expected, rel=1e-9)
            # the contact sensor the batched simulations read gives the same force
            assert env.base_env.simulations.contact_normal_force_n()[0] == pytest.approx(expected, rel=1e-9)
            assert physics.contact_normal_force_n() == pytest.approx(expected, rel=1e-9)
            seen += 1
        td = td["next"]
    assert seen > 0
