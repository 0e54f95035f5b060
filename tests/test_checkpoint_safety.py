"""Checkpoints that cannot run code: loading unpickles tensors and plain data only, a
crafted or damaged newest checkpoint is passed over with a warning naming it, and a run
stopped before its first checkpoint says there is nothing to resume."""

import os
import pickle
import random

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module

from peg_torchrl.artifacts.checkpoint import (
    CheckpointError,
    DamagedCheckpointError,
    load_checkpoint,
    load_resumable,
)
from peg_torchrl.conf_schema import register
from peg_torchrl.trainers import train
from peg_torchrl.trainers.common import rng_state, set_rng_state

register()
TINY = ["experiment=smoke", "env.task.episode.time_limit_s=1.5", "algo.episodes=2", "algo.ppo_epochs=1",
        "algo.bc_warm_start_epochs=0", "eval.episodes=0", "n_demos=2", "progress=false", "plots=false",
        "algo.policy_buffer=500"]


class _RunsCode:
    """A pickle whose loading would run ``touch <marker>``."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("safe")
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=[*TINY, f"demos.path={root / 'demos'}"])
    torch.set_num_threads(1)
    train(cfg, root / "run")
    return root / "run"


def test_a_checkpoint_loads_as_tensors_and_plain_data(run):
    payload = load_checkpoint(run)
    assert payload["iteration"] == 2 and payload["state"]["algo"]["policy_buffer"] is not None
    torch.load(payload["path"], weights_only=True)  # what load_checkpoint does


def test_a_crafted_checkpoint_never_runs_and_the_newest_good_one_is_used(run, tmp_path):
    marker = tmp_path / "ran"
    crafted = run / "checkpoints" / "ckpt_999999.pt"
    with open(crafted, "wb") as f:
        pickle.dump({"format": "peg-torchrl-checkpoint", "state": _RunsCode(marker)}, f)
    try:
        with pytest.raises(DamagedCheckpointError, match="ckpt_999999.pt: holds more than tensors"):
            load_checkpoint(crafted)
        with pytest.warns(UserWarning, match="ckpt_999999.pt.*resuming from the older ckpt_000002.pt"):
            payload = load_resumable(run)
        assert payload["iteration"] == 2
        assert not marker.exists()
    finally:
        crafted.unlink()


def test_peg_eval_never_runs_a_crafted_file_either(tmp_path):
    from peg_torchrl.artifacts.loading import PolicyLoadError, load_eval_policy

    marker, crafted = tmp_path / "ran", tmp_path / "policy.pt"
    with open(crafted, "wb") as f:
        pickle.dump({"format": "peg-torchrl-policy", "state_dict": _RunsCode(marker)}, f)
    with pytest.raises(PolicyLoadError, match="cannot be read as a policy or checkpoint"):
        load_eval_policy(crafted)
    assert not marker.exists()


def test_a_truncated_newest_checkpoint_falls_back_to_the_previous(run):
    newest = sorted((run / "checkpoints").glob("ckpt_*.pt"))[-1]
    data = newest.read_bytes()
    try:
        newest.write_bytes(data[: len(data) // 3])
        with pytest.warns(UserWarning, match=f"{newest.name}: cannot be read as a checkpoint"):
            payload = load_resumable(run)
        assert payload["iteration"] == 1
        with pytest.raises(DamagedCheckpointError):  # a file named explicitly gets no fallback
            load_resumable(newest)
    finally:
        newest.write_bytes(data)


def test_a_run_stopped_before_its_first_checkpoint_has_nothing_to_resume(tmp_path):
    (tmp_path / ".hydra").mkdir()
    (tmp_path / "config.yaml").write_text("seed: 0\n")
    with pytest.raises(CheckpointError, match="holds no checkpoint yet .*nothing to resume; start it again"):
        load_resumable(tmp_path)


def test_the_rng_state_round_trips_through_a_safe_load(tmp_path):
    random.seed(3)
    np.random.seed(4)
    torch.manual_seed(5)
    np.random.normal()  # a cached gaussian in numpy's state
    state = rng_state()
    torch.save(state, tmp_path / "rng.pt")
    expected = (random.random(), np.random.normal(), torch.rand(1).item())
    set_rng_state(torch.load(tmp_path / "rng.pt", weights_only=True))
    assert (random.random(), np.random.normal(), torch.rand(1).item()) == expected
