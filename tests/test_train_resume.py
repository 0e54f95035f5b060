"""A peg-train run killed with SIGKILL after a checkpoint and resumed with
``peg-train resume=RUN_DIR`` ends with the same weights as an uninterrupted run; one killed
after its last checkpoint is finished by the resume."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_module

from peg_torchrl.artifacts.checkpoint import list_checkpoints
from peg_torchrl.conf_schema import register
from peg_torchrl.trainers import load_checkpoint, train

register()
torch.set_num_threads(1)

PEG_TRAIN = str(Path(sys.executable).parent / "peg-train")


def _trained_and_killed(tmp_path, episodes: int, eval_episodes: int, kill_at: int) -> Path:
    """A smoke GAIL run of ``episodes`` trained to its end in this process (``uninterrupted``,
    recording the demos), and the same run as ``peg-train`` SIGKILLed as soon as checkpoint
    ``kill_at`` exists (``killed``, returned)."""
    overrides = ["experiment=smoke", f"demos.path={tmp_path / 'demos'}", "n_demos=2",
                 f"algo.episodes={episodes}", "algo.discriminator_iters=3", "algo.ppo_epochs=2",
                 "algo.policy_buffer=400", "algo.bc_warm_start_epochs=1", f"eval.episodes={eval_episodes}",
                 "checkpoint.keep=10", "progress=false", "plots=false"]
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    train(cfg, tmp_path / "uninterrupted")  # also records the demos

    killed = tmp_path / "killed"
    proc = subprocess.Popen([PEG_TRAIN, *overrides, f"hydra.run.dir={killed}"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    deadline = time.time() + 240
    while not (killed / "checkpoints" / f"ckpt_{kill_at:06d}.pt").exists():  # written atomically (a rename)
        assert proc.poll() is None, proc.communicate()[1].decode()[-3000:]
        assert time.time() < deadline
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    return killed


def test_resume_after_sigkill_reaches_the_uninterrupted_weights(tmp_path):
    killed = _trained_and_killed(tmp_path, episodes=4, eval_episodes=0, kill_at=2)
    names = [p.name for p in list_checkpoints(killed / "checkpoints")]
    assert "ckpt_000004.pt" not in names and "ckpt_000002.pt" in names, names

    out = subprocess.run([PEG_TRAIN, f"resume={killed}", f"hydra.run.dir={tmp_path / 'resume_call'}",
                          "progress=false"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"resuming {killed}" in out.stdout

    a = load_checkpoint(tmp_path / "uninterrupted")["state"]
    b = load_checkpoint(killed)["state"]
    assert load_checkpoint(killed)["iteration"] == 4
    for net in ("actor", "critic", "discriminator"):
        for key, value in a["algo"][net].items():
            assert torch.equal(value, b["algo"][net][key]), (net, key)
    assert [r["loss_discriminator"] for r in a["history"]] == [r["loss_discriminator"] for r in b["history"]]
    rows = (killed / "logs" / "gail" / "scalars" / "entropy.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in rows] == [1, 2, 3, 4]  # no step logged twice


def test_a_run_killed_after_its_last_checkpoint_is_finished_by_resume(tmp_path):
    """Killed once its last checkpoint exists, before the held-out evaluation and the
    export: the run is not finished (no metrics.json, no policy.pt), and ``resume=`` writes
    them, equal to the uninterrupted run's (the weights, the evaluation, the history).
    Then, finished, a second ``resume=`` says so and changes nothing."""
    from peg_torchrl.artifacts.policy import read_policy_file

    killed = _trained_and_killed(tmp_path, episodes=2, eval_episodes=2, kill_at=2)
    unfinished = ("metrics.json", "policy.pt")
    assert not any((killed / name).exists() for name in unfinished)  # killed before the evaluation ended

    out = subprocess.run([PEG_TRAIN, f"resume={killed}", f"hydra.run.dir={tmp_path / 'resume_call'}"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"finishing {killed} from " in out.stdout and "is finished" not in out.stdout
    assert "2 held-out episodes: success" in out.stdout
    assert all((killed / name).is_file() for name in unfinished)
    a, b = (json.loads((run / "metrics.json").read_text()) for run in (tmp_path / "uninterrupted", killed))
    assert b["eval"] == a["eval"] and b["iterations"] == a["iterations"] == 2
    assert [r["loss_discriminator"] for r in b["history"]] == [r["loss_discriminator"] for r in a["history"]]
    pa, pb = (read_policy_file(run / "policy.pt") for run in (tmp_path / "uninterrupted", killed))
    assert pb["metrics"] == pa["metrics"] and pb["state_dict"].keys() == pa["state_dict"].keys()
    assert all(torch.equal(pa["state_dict"][k], pb["state_dict"][k]) for k in pa["state_dict"])
    history = [json.loads(line) for line in (killed / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in history] == [1, 2]

    stamps = {name: (killed / name).stat().st_mtime_ns for name in unfinished}
    again = subprocess.run([PEG_TRAIN, f"resume={killed}", f"hydra.run.dir={tmp_path / 'resume_call2'}"],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert f"{killed} is finished (iteration 2 of 2): nothing to resume" in again.stdout
    assert "held-out" not in again.stdout + again.stderr
    assert {name: (killed / name).stat().st_mtime_ns for name in unfinished} == stamps
