"""The TorchRL env: specs on every configuration, batching, partial resets, expert policy."""

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from peg_torchrl.envs import PegInHoleEnv, ScriptedExpert, make_env
from peg_torchrl.envs.config import TaskConfig

CONFIGS = {
    "default": {},
    "wrench_mode": {"mode": "wrench"},
    "round_hole": {"hole_shape": "round"},
    "no_chamfer": {"chamfer_mm": 0.0},
    "batched": {"num_envs": 3},
    "window_8_all_keys": {"window": 8, "history": 2, "obs_keys": ("pose", "wrench", "depth")},
    "raw": {"transforms": False},
    "raw_batched_wrench": {"transforms": False, "num_envs": 2, "mode": "wrench"},
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_check_env_specs(name):
    env = make_env(seed=0, time_limit_s=0.2, **CONFIGS[name])
    check_env_specs(env, seed=0)


def test_expert_module_inserts_the_peg():
    env = make_env(seed=0, clearance_um=50.0)
    rollout = env.rollout(3000, ScriptedExpert().as_module())
    assert rollout["next", "terminated"][-1].item()
    assert not rollout["next", "truncated"].any()
    assert rollout["next", "depth"][-1].item() >= 19.5
    insertion_time = rollout["next", "step_count"][-1].item() * 0.01
    assert 6.0 < insertion_time < 15.0


def test_batched_env_partial_reset_keeps_the_others():
    env = make_env(seed=0, num_envs=2, clearance_um=50.0, time_limit_s=0.1)
    td = env.reset()
    policy = ScriptedExpert().as_module()
    for _ in range(10):
        td = policy(td)
        td, td_next = env.step_and_maybe_reset(td)
        td = td_next
    assert td["is_init"].all()  # both hit the 0.1 s limit together and were reset
    # Now force one env to reset alone.
    before = td["pose"].clone()
    reset = torch.tensor([[True], [False]])
    out = env.reset(td.clone().set("_reset", reset))
    torch.testing.assert_close(out["pose"][1], before[1])
    assert out["step_count"][0].item() == 0


def test_seeding_is_deterministic_and_streams_differ():
    a = make_env(seed=5, num_envs=2, transforms=False).reset()
    b = make_env(seed=5, num_envs=2, transforms=False).reset()
    torch.testing.assert_close(a["pose"], b["pose"])
    assert not torch.allclose(a["pose"][0], a["pose"][1])


def test_physics_is_the_live_mujoco_data():
    env = make_env(seed=0, transforms=False)
    td = env.reset()
    td["action"] = env.action_spec.zero()
    td["action"][1] = 1
    out = env.step(td)["next"]
    tip_mm = 1e3 * env.physics.data.ptr.site_xpos[env.physics.model.ptr.site("tip").id]
    torch.testing.assert_close(out["pose"][:3], torch.as_tensor(tip_mm, dtype=torch.float32))


def test_bad_arguments():
    with pytest.raises(ValueError, match="obs_keys entry 'velocity'"):
        make_env(obs_keys=("pose", "velocity"))
    with pytest.raises(ValueError, match="num_envs=0"):
        PegInHoleEnv(TaskConfig(), num_envs=0)
    with pytest.raises(ValueError, match="window=1"):
        make_env(window=1)


def test_same_seed_same_rollout():
    rollouts = []
    for _ in range(2):
        env = make_env(seed=7, clearance_um=25.0, time_limit_s=0.3)
        rollouts.append(env.rollout(40, ScriptedExpert(epsilon=0.3, seed=2).as_module(),
                                    break_when_any_done=False))
    torch.testing.assert_close(rollouts[0]["next", "pose"], rollouts[1]["next", "pose"])
    torch.testing.assert_close(rollouts[0]["action"], rollouts[1]["action"])


def test_expert_validates_arguments():
    with pytest.raises(ValueError, match="epsilon=1.5"):
        ScriptedExpert(epsilon=1.5)
    with pytest.raises(ValueError, match="backoff_s=0"):
        ScriptedExpert(backoff_s=0)
