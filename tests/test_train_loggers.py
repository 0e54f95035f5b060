"""peg-train's TensorBoard and W&B loggers: a smoke BC run writes the backend's own files
(W&B offline, no network), and a missing package is one clear error."""

import builtins
import sys

import pytest
import torch
from hydra import compose, initialize_config_module

from peg_torchrl.collection import record_scripted
from peg_torchrl.conf_schema import register
from peg_torchrl.trainers import train
from peg_torchrl.trainers.logging import make_logger

register()
torch.set_num_threads(1)

QUIET = ["progress=false", "plots=false"]
SMOKE_TASK = {"geometry": {"hole_depth_mm": 3.0}, "episode": {"time_limit_s": 2.5}}
SMOKE_ENV = ["env.clearance_um=50", "env.task.geometry.hole_depth_mm=3", "env.task.episode.time_limit_s=2.5"]


def compose_train(overrides):
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "smoke"
    record_scripted(path, 2, clearance_um=50.0, task=SMOKE_TASK, progress=False)
    return path


def bc_run(demos, tmp_path, logger, *extra):
    cfg = compose_train(["algo=bc", f"logger={logger}", *SMOKE_ENV, f"demos.path={demos}", "n_demos=2",
                         "algo.epochs=2", "algo.val_fraction=0.5", "eval.episodes=1", *QUIET, *extra])
    return train(cfg, tmp_path)


def test_tensorboard_logger_writes_event_files(demos, tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    bc_run(demos, tmp_path, "tensorboard")
    events = sorted((tmp_path / "logs").rglob("events.out.tfevents.*"))
    assert events, f"no TensorBoard event file under {tmp_path / 'logs'}"
    acc = EventAccumulator(str(events[0].parent))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert {"loss_bc", "val_loss_bc", "accuracy"} <= set(tags), tags
    assert [e.step for e in acc.Scalars("loss_bc")] == [1, 2]


def test_wandb_logger_runs_offline_without_network(demos, tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    # Unroutable proxy: any attempt to reach the W&B servers would fail the run.
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("HTTPS_PROXY", "http://127.0.0.1:9")
    monkeypatch.setenv("WANDB_SILENT", "true")
    bc_run(demos, tmp_path, "wandb")
    runs = sorted((tmp_path / "logs").rglob("offline-run-*"))
    assert runs, f"no offline W&B run under {tmp_path / 'logs'}"
    assert list(runs[0].glob("*.wandb")), f"{runs[0]} holds no .wandb log"


@pytest.mark.parametrize("backend, package", [("tensorboard", "tensorboard"), ("wandb", "wandb")])
def test_missing_logger_package_is_a_clear_error(tmp_path, monkeypatch, backend, package):
    real_import = builtins.__import__

    def no_package(name, *args, **kwargs):
        if name == package or name.startswith(package + ".") or name == "torch.utils.tensorboard":
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    for mod in [m for m in sys.modules if m == package or m.startswith(package + ".")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setattr(builtins, "__import__", no_package)
    cfg = compose_train([f"logger={backend}"])
    with pytest.raises(ImportError, match=f"logger={backend} needs the '{package}' package"):
        make_logger(cfg.logger, tmp_path, "gail")
