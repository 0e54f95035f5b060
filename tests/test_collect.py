"""peg-collect: Hydra composition and schemas, the app end to end (scripted with a plot,
teleop driven by a replay device), and the Fig. 6 plot."""

import json
import os
import subprocess
import sys

import pytest
from hydra import compose, initialize_config_module
from hydra.errors import ConfigCompositionException
from hydra.utils import instantiate
from omegaconf.errors import ConfigKeyError, ValidationError

from peg_torchrl.cli import collect
from peg_torchrl.collection import (
    CommandMapping,
    KeyboardDevice,
    SpaceMouseDevice,
    WrenchLabeller,
    record_scripted,
)
from peg_torchrl.collection.devices import DEFAULT_BINDINGS
from peg_torchrl.conf_schema import register
from peg_torchrl.data import DemoDataError, plot_episode, read_demos
from peg_torchrl.data.plot import main as plot_main
from peg_torchrl.data.store import recording, writer_lock_file

register()
QUICK = ["env.clearance_um=50", "env.task.geometry.hole_depth_mm=3"]


def _compose(overrides):
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        return compose(config_name="collect", overrides=overrides)


def test_collect_composes_groups_and_instantiates_devices():
    cfg = _compose([])
    assert cfg.demos.source == "scripted" and cfg.n_episodes == 8 and cfg.demos.expert.epsilon == 0.05
    assert cfg.env.task.geometry.clearance_um == 6.0  # the env group is the training one
    cfg = _compose(["demos=teleop", "device=keyboard", "device.bindings.discard=F12"])
    keyboard = instantiate(cfg.device)
    assert isinstance(keyboard, KeyboardDevice) and keyboard.bindings["discard"] == "F12"
    assert isinstance(instantiate(cfg.demos.mapping), CommandMapping)
    labeller = instantiate(cfg.demos.labeller, control_timestep_s=0.01)
    assert isinstance(labeller, WrenchLabeller) and labeller.hold_steps == 10
    cfg = _compose(["demos=teleop", "device=spacemouse", "device.axis_signs=[1,-1,1,1,-1,1]"])
    assert isinstance(instantiate(cfg.device), SpaceMouseDevice)  # opening it needs the hardware
    # The schema's key bindings are the device's defaults.
    bindings = {k: v for k, v in _compose(["demos=teleop"]).device.bindings.items() if v is not None}
    assert bindings == DEFAULT_BINDINGS


@pytest.mark.parametrize("override, error", [
    ("demos.expert.epsiln=0.1", (ConfigCompositionException, ConfigKeyError)),
    ("demos.only_success=maybe", (ConfigCompositionException, ValidationError)),
    ("demos=teleop", None),
])
def test_collect_schemas_catch_typos(override, error):
    if error is None:
        with pytest.raises((ConfigCompositionException, ConfigKeyError)):
            _compose([override, "demos.mapping.down_forc_n=3"])
        return
    with pytest.raises(error):
        _compose([override])


def _run(tmp_path, *overrides, timeout=400):
    cmd = [sys.executable, "-c", "from peg_torchrl.cli import collect_main; collect_main()",
           *QUICK, f"hydra.run.dir={tmp_path / 'run'}", *overrides]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_peg_collect_scripted_then_teleop_replay(tmp_path):
    demos = tmp_path / "scripted"
    out = _run(tmp_path, "n_episodes=2", f"demos.path={demos}", "plot=true")
    assert out.stdout.count("saved as episode") == 2 and "holds 2 episodes" in out.stdout
    summary = json.loads((tmp_path / "run" / "collect.json").read_text())
    assert summary["saved"] == 2 and summary["episodes_in_dataset"] == 2
    assert all(a["success"] for a in summary["attempts"])
    assert summary["config"]["demos"]["path"] == str(demos)
    png = tmp_path / "run" / "episode_1.png"
    assert summary["plot"] == str(png) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert read_demos(demos).meta["recorder"]["settings"]["epsilon"] == 0.05
    # Teleop through the app (in-process), driven by the recorded commands of episode 0.
    teleop = tmp_path / "teleop"
    cfg = _compose([*QUICK, "demos=teleop", "device=replay", f"device.path={demos}", "device.episode=0",
                    "demos.viewer=false", "demos.realtime=false", "demos.save_failures=true",
                    "n_episodes=1", f"demos.path={teleop}"])
    summary = collect(cfg, tmp_path / "run2")
    assert summary["saved"] == 1 and summary["attempts"][0]["source"] == "teleop"
    recorded = read_demos(teleop)
    assert recorded.meta["source"] == "teleop" and recorded.meta["recorder"]["device"] == "replay"
    assert recorded.meta["recorder"]["labeller"]["push_threshold_n"] == 2.0
    assert recorded.episode(0).shape[0] <= read_demos(demos).episode(0).shape[0] + 2
    assert (tmp_path / "run2" / "collect.json").is_file()


def test_peg_collect_rejects_a_bad_dataset_with_one_clear_error(tmp_path):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "meta.json").write_text("{not json")
    cfg = _compose([*QUICK, "n_episodes=2", f"demos.path={tmp_path / 'junk'}"])
    with pytest.raises(DemoDataError, match="meta.json: is not valid JSON") as info:
        collect(cfg, tmp_path / "run")
    assert info.value.file == str(tmp_path / "junk" / "meta.json")
    assert (tmp_path / "junk" / "meta.json").read_text() == "{not json"
    cfg = _compose([*QUICK, "demos.source=human"])
    with pytest.raises(ValueError, match="demos.source='human' is invalid"):
        collect(cfg, tmp_path / "run")


def _collect(tmp_path, run, *overrides):
    cmd = [sys.executable, "-c", "from peg_torchrl.cli import collect_main; collect_main()",
           *QUICK, f"hydra.run.dir={tmp_path / run}", *overrides]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=400)


def _files(path):
    return {p.relative_to(path): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def test_a_second_recorder_into_a_dataset_being_recorded_is_refused_and_seeds_stay_distinct(tmp_path):
    """Two recorders on one 2-episode dataset: the second ``peg-collect`` starts while the
    first (this process) is between its two appends, where both once chose the same next
    seeds. It is refused in one line naming the dataset and the first, and writes nothing;
    run after the first, it continues the seeds: 0 to 5, each once."""
    demos = tmp_path / "shared"
    record_scripted(demos, 2, seed=0, progress=False, clearance_um=50.0, hole_depth_mm=3.0)  # as QUICK
    refused = []

    def between_appends(summary):
        if refused or summary.saved_as is None:
            return
        before = _files(demos)
        refused.append(_collect(tmp_path, "run1", "n_episodes=2", f"demos.path={demos}"))
        assert _files(demos) == before

    record_scripted(demos, 2, seed=0, progress=between_appends, clearance_um=50.0, hole_depth_mm=3.0)
    (out,) = refused
    assert out.returncode == 2, out.stderr[-3000:]
    (line,) = out.stderr.strip().splitlines()
    assert line.startswith(f"peg-collect: {demos}: another recorder is writing into this dataset "
                           f"(a scripted recording, pid {os.getpid()} on "), line
    assert not (tmp_path / "run1").exists()
    second = _collect(tmp_path, "run2", "n_episodes=2", f"demos.path={demos}")
    assert second.returncode == 0, second.stderr[-3000:]
    episodes = read_demos(demos).meta["episodes"]
    assert [e["seed"] for e in episodes] == [0, 1, 2, 3, 4, 5]
    assert [e["attempt"] for e in episodes] == [0, 1, 2, 3, 4, 5]
    assert writer_lock_file(demos).read_text() == ""  # no holder left named


def test_a_teleop_recorder_into_a_dataset_being_recorded_is_refused(tmp_path):
    source = tmp_path / "scripted"
    record_scripted(source, 1, seed=0, progress=False, clearance_um=50.0, hole_depth_mm=3.0)
    teleop = tmp_path / "teleop"
    with recording(teleop, "a recording of this test"):
        out = _collect(tmp_path, "run", "demos=teleop", "device=replay", f"device.path={source}",
                       "demos.viewer=false", "demos.realtime=false", "n_episodes=1", f"demos.path={teleop}")
    assert out.returncode == 2, out.stderr[-3000:]
    (line,) = out.stderr.strip().splitlines()
    assert f"{teleop}: another recorder is writing into this dataset (a recording of this test, pid" in line
    assert not teleop.exists()


def test_plot_writes_a_png_like_fig_6(tmp_path):
    record_scripted(tmp_path / "d", 1, seed=0, progress=False, clearance_um=50.0, hole_depth_mm=3.0)
    png = plot_episode(tmp_path / "d", 0, out=tmp_path / "fig6.png")
    data = png.read_bytes()
    assert png == tmp_path / "fig6.png" and data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    plot_main([str(tmp_path / "d")])  # the small command: default episode (the last) and file
    assert (tmp_path / "d" / "episode_0.png").stat().st_size > 20_000
    with pytest.raises(IndexError, match="holds 1 episodes"):
        plot_episode(tmp_path / "d", 3)
