"""What a newcomer meets around a run (issue "command lines a newcomer can live in"): a
headless smoke run that prints only its own lines, shows progress without a terminal and
inserts; resume that continues in place, names only what disagrees and leaves a finished
run alone; plotting as part of the main job; the figures' bands, ticks and legends."""

import json
import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from peg_torchrl.evaluation import plots
from peg_torchrl.evaluation.report import mean_ci95
from peg_torchrl.progress import Progress

#: The lines a peg-train run prints on its own (everything else is noise).
OWN_LINES = ("scripted attempt ", "peg-train ", "gail: trained ", "bc: trained ", "ppo: trained ", "run dir ",
             "note: ", "resuming ")


def headless_env():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL",
                                                             "PYOPENGL_PLATFORM")}
    return env


def peg(entry, args, cwd, **env):
    code = f"import sys\nfrom peg_torchrl.cli import {entry}\nsys.exit({entry}())"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=cwd,
                          env={**headless_env(), **env}, timeout=600)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """``peg-train experiment=smoke`` in a fresh directory of a headless machine (no
    DISPLAY, no MUJOCO_GL), output piped (not a terminal), with no matplotlib font cache
    yet (a fresh machine: matplotlib builds it, and logs that it did, on its first plot)."""
    cwd = tmp_path_factory.mktemp("newcomer")
    out = peg("train_main", ["experiment=smoke"], cwd, MPLCONFIGDIR=str(cwd / "mplconfig"))
    assert (cwd / "mplconfig").is_dir()  # the font cache was built in this run
    assert out.returncode == 0, out.stderr[-3000:]
    return cwd, out


def test_a_headless_smoke_run_prints_only_its_own_lines(smoke):
    cwd, out = smoke
    lines = [line for line in (out.stdout + out.stderr).splitlines() if line.strip()]
    noise = [line for line in lines if not line.startswith(OWN_LINES)]
    assert not noise, noise
    assert "matplotlib" not in out.stdout + out.stderr  # its font cache note on a fresh machine
    assert not (cwd / "MUJOCO_LOG.TXT").exists()


def test_job_logging_keeps_library_info_lines_out_and_the_projects_in(tmp_path):
    """The commands' job logging (conf/hydra/job_logging/peg.yaml), applied in a process of
    its own: a library's INFO line (matplotlib's font cache note) is neither printed nor
    written to the log file; its warnings and the project's own INFO lines (the robot
    link's) are."""
    from peg_torchrl import conf

    config = Path(conf.__file__).parent / "hydra" / "job_logging" / "peg.yaml"
    log = tmp_path / "cli.log"
    code = f"""
import logging, logging.config, yaml
config = yaml.safe_load(open({str(config)!r}))
config["handlers"]["file"]["filename"] = {str(log)!r}
logging.config.dictConfig(config)
logging.getLogger("matplotlib.font_manager").info("generated new fontManager")
logging.getLogger("torchrl").info("a library's note")
logging.getLogger("matplotlib").warning("a library's warning")
logging.getLogger("peg_torchrl.hardware.link").info("link: connected")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stderr == "", out.stderr
    for text in (out.stdout, log.read_text()):
        assert "fontManager" not in text and "a library's note" not in text
        assert "[matplotlib][WARNING] - a library's warning" in text
        assert "[peg_torchrl.hardware.link][INFO] - link: connected" in text


def test_progress_shows_without_a_terminal(smoke):
    _, out = smoke
    assert "peg-train gail: 4/4 episodes" in out.stderr  # the training loop's last line
    assert "peg-train held-out evaluation: 4/4 episodes" in out.stderr


def test_the_smoke_run_shows_a_policy_that_inserts_and_its_curves(smoke):
    cwd, out = smoke
    assert "4 held-out episodes: success 100.0% (4/4" in out.stdout
    run = cwd / "outputs" / "train" / "latest"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["eval"]["success_rate"] > 0
    assert metrics["plot"] and (run / "learning_curves.png").stat().st_size > 0


def test_the_run_config_holds_the_clearance_once(smoke):
    import yaml

    cwd, _ = smoke
    config = yaml.safe_load((cwd / "outputs" / "train" / "latest" / "config.yaml").read_text())
    assert config["env"]["clearance_um"] is None
    assert config["env"]["task"]["geometry"]["clearance_um"] == 50.0


def test_plotting_is_a_dependency_of_the_main_job():
    requires = metadata.requires("peg-torchrl") or []
    assert any(r.startswith("matplotlib") and "extra ==" not in r for r in requires), requires


def test_resume_of_a_finished_run_says_so_and_evaluates_nothing_again(smoke):
    cwd, _ = smoke
    run = (cwd / "outputs" / "train" / "latest").resolve()
    before = {p.name for p in (cwd / "outputs" / "train").iterdir()}
    stamp = (run / "metrics.json").stat().st_mtime_ns
    out = peg("train_main", ["resume=outputs/train/latest"], cwd)
    assert out.returncode == 0, out.stderr
    assert "is finished (iteration 4 of 4): nothing to resume" in out.stdout
    assert "held-out" not in out.stdout + out.stderr
    assert (run / "metrics.json").stat().st_mtime_ns == stamp
    assert {p.name for p in (cwd / "outputs" / "train").iterdir()} == before  # no new run dir


def test_resume_names_only_the_key_that_disagrees_with_the_run(smoke):
    cwd, _ = smoke
    out = peg("train_main", ["resume=outputs/train/latest", "algo.episodes=30"], cwd)
    assert out.returncode == 2
    (line,) = out.stderr.strip().splitlines()
    assert "resume=outputs/train/latest: algo.episodes: 4 vs 30 (the run vs this command line):" in line, line
    # the smoke run's own settings (not the defaults) are what the command line is laid over
    out = peg("train_main", ["resume=outputs/train/latest", "algo.episodes=4", "n_demos=4"], cwd)
    assert out.returncode == 0 and "is finished" in out.stdout, out.stderr


def test_resume_of_a_path_that_does_not_exist_is_one_line(tmp_path):
    out = peg("train_main", ["resume=outputs/train/nothing"], tmp_path)
    assert out.returncode == 2
    assert out.stderr.strip() == ("peg-train: resume='outputs/train/nothing' is invalid: no such run dir "
                                  "or checkpoint file")
    assert not (tmp_path / "outputs").exists()


def test_teleop_without_a_display_is_one_line_and_writes_nothing(tmp_path):
    out = peg("collect_main", ["demos=teleop", "device=keyboard", "n_episodes=1"], tmp_path)
    assert out.returncode == 2
    (line,) = out.stderr.strip().splitlines()
    assert line.startswith("peg-collect: demos=teleop with demos.viewer=true: MuJoCo's viewer needs a "
                           "display")
    assert not any(tmp_path.iterdir())  # no MUJOCO_LOG.TXT, no outputs/, no dataset


def test_plotting_a_demo_as_a_module_prints_only_the_png(tmp_path, smoke):
    cwd, _ = smoke
    out = subprocess.run([sys.executable, "-m", "peg_torchrl.data.plot", "data/demos/smoke_50um_3mm",
                          "--episode", "0", "--out", str(tmp_path / "ep.png")], capture_output=True,
                         text=True, cwd=cwd, env=headless_env(), timeout=300)
    assert out.returncode == 0 and out.stderr == "", out.stderr
    assert out.stdout.strip() == str(tmp_path / "ep.png")


def test_progress_lines_are_periodic_and_the_last_is_always_written():
    import io

    stream = io.StringIO()
    with Progress(5, "peg-eval scripted", "episode", stream=stream, interval_s=3600) as bar:
        for _ in range(5):
            bar.update(1, success=1.0)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("peg-eval scripted: 5/5 episodes (")
    stream = io.StringIO()
    with Progress(3, "x", "epoch", stream=stream, interval_s=0) as bar:
        for _ in range(3):
            bar.update(1)
    assert [line.split(" (")[0] for line in stream.getvalue().splitlines()] == \
        ["x: 1/3 epochs", "x: 2/3 epochs", "x: 3/3 epochs"]
    stream = io.StringIO()
    with Progress(3, "x", "epoch", enabled=False, stream=stream) as bar:
        bar.update(3)
    assert stream.getvalue() == ""


def test_intervals_stay_within_what_the_metric_can_be():
    mean, lo, hi = mean_ci95([0.1, 2.9], (0.0, None))  # an insertion time: never below 0 s
    assert mean == pytest.approx(1.5) and lo == 0.0 and hi > 2.9
    _, lo, hi = mean_ci95([0.9, 1.0], (0.0, 1.0))      # a rate: never above 100 %
    assert hi == 1.0 and lo < 0.9
    assert mean_ci95([0.1, 2.9])[1] < 0                # unbounded: the plain t interval


def _captured_figures(monkeypatch):
    figures = []
    real = plots._save

    def save(fig, out):
        figures.append(fig)
        return real(fig, out)

    monkeypatch.setattr(plots, "_save", save)
    return figures


def test_fig8_labels_both_lines_and_counts_whole_episodes(tmp_path, monkeypatch):
    rows = [{"step": s, "iteration": s, "insertion_time_s": t, "insertion_time_ma5_s": t,
             "generator_reward": -s, "loss_discriminator": 1.0 / s}
            for s, t in ((1, 3.0), (2, 2.0), (3, 1.5))]
    (tmp_path / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    figures = _captured_figures(monkeypatch)
    plots.plot_training(tmp_path)
    axes = figures[0].axes
    time_axis = axes[-1]
    labels = [line.get_label() for line in time_axis.get_lines()]
    assert labels == ["5-episode mean", "per episode"]
    ticks = time_axis.get_xticks()
    assert np.allclose(ticks, np.round(ticks))


def test_the_sweep_plot_names_the_cells_without_a_curve(tmp_path, monkeypatch):
    from peg_torchrl.evaluation.report import RunRecord, plot_curves

    runs = [RunRecord(job=i, path=str(tmp_path / str(i)), status="finished", overrides=[f"algo={algo}"],
                      cell=f"algo={algo}", seed=i, curve={1: 2.0, 2: 1.0} if algo == "gail" else {})
            for i, algo in enumerate(("gail", "gail", "bc", "bc"))]
    figures = _captured_figures(monkeypatch)
    plot_curves(runs, tmp_path / "report.png", "insertion_time_ma5_s")
    ax = figures[0].axes[0]
    assert "no insertion_time_ma5_s curve: algo=bc" in ax.get_title()
    assert ax.get_xlabel() == "training episode"
    low = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert low.min() >= 0.0  # the band of an insertion time stays at or above 0 s
    assert Path(tmp_path / "report.png").is_file()
