"""Windowed LayerNorm and action history against a numpy reference, online and offline."""

import numpy as np
import pytest
import torch

from peg_torchrl.envs import ScriptedExpert, make_env, make_transforms
from peg_torchrl.envs.transforms import WindowNorm

T, EPS, K = 5, 0.1, 3


def reference_windows(features: np.ndarray, starts: np.ndarray, window: int, eps: float):
    """Per step t: the last `window` rows of the episode up to t, the episode's first row
    repeated before it (CatFrames' "same" padding), normalised per column with the
    population std."""
    out, raws = [], []
    first = 0
    for t in range(len(features)):
        if starts[t]:
            first = t
        idx = [max(first, t - window + 1 + j) for j in range(window)]
        w = features[idx]
        raws.append(w)
        out.append((w - w.mean(0)) / (eps + w.std(0)))
    return np.stack(out), np.stack(raws)


def reference_history(actions: np.ndarray, starts: np.ndarray, k: int):
    hist = []
    for t in range(len(actions)):
        h = np.zeros((k, actions.shape[1]), dtype=actions.dtype)
        first = t
        while not starts[first]:
            first -= 1
        prev = actions[first:t]  # actions taken before step t in this episode
        if len(prev):
            take = prev[-k:]
            h[k - len(take):] = take
        hist.append(h)
    return np.stack(hist)


@pytest.fixture(scope="module")
def rollout():
    # Short episodes (0.25 s) so the rollout crosses resets; random actions mixed in.
    env = make_env(seed=0, clearance_um=50.0, time_limit_s=0.25, window=T, eps=EPS, history=K)
    policy = ScriptedExpert(epsilon=0.5, seed=1).as_module()
    return env.rollout(70, policy, break_when_any_done=False)


def test_online_window_matches_numpy_reference(rollout):
    features = torch.cat([rollout["pose"], rollout["wrench"]], -1).double().numpy()
    starts = rollout["is_init"].squeeze(-1).numpy()
    assert starts.sum() >= 3  # the rollout crosses resets
    expected, raw = reference_windows(features, starts, T, EPS)
    np.testing.assert_allclose(rollout["observation_raw"].numpy(), raw, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(rollout["observation"].numpy(), expected, rtol=1e-4, atol=1e-4)
    # Right after a reset the window is the first frame repeated: all zeros after norm.
    first = np.flatnonzero(starts)
    assert np.allclose(rollout["observation"].numpy()[first], 0.0)


def test_online_action_history_matches_reference(rollout):
    actions = rollout["action"].numpy()
    starts = rollout["is_init"].squeeze(-1).numpy()
    expected = reference_history(actions, starts, K)
    np.testing.assert_array_equal(rollout["action_history"].numpy(), expected)
    # After the first step, the most recent entry is the previous action.
    i = int(np.flatnonzero(starts)[1]) + 1
    np.testing.assert_array_equal(rollout["action_history"][i, -1].numpy(), actions[i - 1])
    np.testing.assert_array_equal(rollout["next", "action_history"][:, -1].numpy(), actions)


def test_offline_transforms_reproduce_online(rollout):
    raw_keys = ["pose", "wrench", "action", "is_init", "done", "terminated", "truncated"]
    stored = rollout.select(*raw_keys, *[("next", k) for k in raw_keys if k not in ("action", "is_init")])
    out = make_transforms(window=T, eps=EPS, history=K, offline=True)(stored.clone())
    for key in ["observation", ("next", "observation"), "action_history",
                ("next", "action_history")]:
        torch.testing.assert_close(out[key], rollout[key], msg=str(key))
    # Without is_init the episode starts come from ("next", "done").
    out2 = make_transforms(window=T, eps=EPS, history=K, offline=True)(stored.exclude("is_init"))
    torch.testing.assert_close(out2["action_history"], rollout["action_history"])


def test_window_norm_formula_and_eps():
    x = torch.tensor([[0.0, 5.0], [1.0, 5.0], [2.0, 5.0], [3.0, 5.0]])
    out = WindowNorm(in_keys=["x"], eps=0.1)._apply_transform(x)
    std = np.std([0, 1, 2, 3])
    np.testing.assert_allclose(out[:, 0].numpy(), (np.arange(4) - 1.5) / (0.1 + std), rtol=1e-6)
    assert torch.all(out[:, 1] == 0)  # a constant feature maps to 0, not to noise / tiny std
    with pytest.raises(ValueError, match="eps=0"):
        WindowNorm(in_keys=["x"], eps=0)
