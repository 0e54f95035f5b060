"""Minari export/import: round trip, Minari's own reader, TorchRL's MinariExperienceReplay."""

import pytest
import torch

from peg_torchrl.collection import record_scripted
from peg_torchrl.data import export_minari, import_minari, read_demos
from peg_torchrl.data.layout import OBSERVATION_FIELDS

minari = pytest.importorskip("minari")
pytest.importorskip("h5py")
pytest.importorskip("PIL")

DATASET_ID = "peg-torchrl/scripted-50um-v0"


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    base = tmp_path_factory.mktemp("minari")
    path = base / "demos"
    record_scripted(path, 2, seed=0, progress=False, clearance_um=50.0, hole_depth_mm=3.0)
    folder = export_minari(path, DATASET_ID, root=base / "minari")
    return base, path, folder


def test_round_trip_through_minari_gives_the_same_tensors_and_metadata(exported, tmp_path):
    base, path, folder = exported
    assert (folder / "data" / "main_data.hdf5").is_file()
    store = import_minari(DATASET_ID, tmp_path / "back", root=base / "minari")
    original, back = read_demos(path), read_demos(store.path)
    assert set(original.steps.keys(True, True)) == set(back.steps.keys(True, True))
    for key in original.steps.keys(True, True):
        assert torch.equal(original.steps[key], back.steps[key]), key
    for name in ("source", "clearance_um", "control_timestep_s", "task", "seed"):
        assert back.meta[name] == original.meta[name], name
    for a, b in zip(original.meta["episodes"], back.meta["episodes"]):
        assert (a["seed"], a["length"], a["success"], a["attempt"]) == (b["seed"], b["length"], b["success"],
                                                                         b["attempt"])
        assert b["imported_from"] == f"minari:{DATASET_ID}"


def test_minari_reads_the_export_with_its_own_api(exported, monkeypatch):
    base, path, _ = exported
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(base / "minari"))
    dataset = minari.load_dataset(DATASET_ID)
    demos = read_demos(path)
    assert dataset.total_episodes == 2 and dataset.total_steps == demos.meta["n_steps"]
    episode = next(iter(dataset.iterate_episodes()))
    steps = demos.episode(0)
    n = steps.shape[0]
    assert set(episode.observations) == set(OBSERVATION_FIELDS)
    assert episode.observations["pose"].shape == (n + 1, 6)
    assert torch.equal(torch.as_tensor(episode.observations["pose"][:-1]), steps["pose"])
    assert torch.equal(torch.as_tensor(episode.observations["pose"][-1]), steps["next", "pose"][-1])
    assert episode.actions.tolist() == steps["action"].argmax(-1).tolist()
    assert episode.terminations[-1] and not episode.terminations[:-1].any()
    assert torch.equal(torch.as_tensor(episode.infos["command"][1:]), steps["command"])
    assert dataset.spec.action_space.n == 4


def test_torchrl_minari_experience_replay_opens_the_export(exported, tmp_path, monkeypatch):
    from torchrl.data.datasets import MinariExperienceReplay

    base, path, _ = exported
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(base / "minari"))
    rb = MinariExperienceReplay(DATASET_ID, batch_size=8, load_from_local_minari=True, download=False,
                                root=tmp_path / "torchrl")
    n = read_demos(path).meta["n_steps"]
    assert len(rb) == n
    data = rb[:]
    assert data["observation", "pose"].shape == (n, 6)
    assert data["next", "observation", "wrench"].shape == (n, 6)
    assert data["action"].shape == (n,) and data["next", "done"].shape == (n, 1)
    assert data["next", "info", "command"].shape == (n, 6)
    assert rb.sample()["observation", "pose"].shape == (8, 6)


@pytest.mark.xfail(strict=True, reason="torchrl 0.15.0's MinariExperienceReplay builds its storage with "
                   "memmap_like after filling the data, so every value reads back as zero")
def test_torchrl_minari_experience_replay_reads_our_values(exported, tmp_path, monkeypatch):
    from torchrl.data.datasets import MinariExperienceReplay

    base, path, _ = exported
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(base / "minari"))
    rb = MinariExperienceReplay(DATASET_ID, batch_size=8, load_from_local_minari=True, download=False,
                                root=tmp_path / "torchrl")
    assert torch.equal(rb[:]["observation", "pose"], read_demos(path).steps["pose"])


def test_existing_targets_are_not_overwritten(exported, tmp_path):
    base, path, _ = exported
    with pytest.raises(FileExistsError, match="exists"):
        export_minari(path, DATASET_ID, root=base / "minari")
    export_minari(path, DATASET_ID, root=base / "minari", overwrite=True)
    import_minari(DATASET_ID, tmp_path / "once", root=base / "minari")
    with pytest.raises(FileExistsError):
        import_minari(DATASET_ID, tmp_path / "once", root=base / "minari")
