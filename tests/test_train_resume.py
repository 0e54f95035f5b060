"""A peg-train run killed with SIGKILL after a checkpoint and resumed with
``peg-train resume=RUN_DIR`` ends with the same weights as an uninterrupted run."""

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


def test_resume_after_sigkill_reaches_the_uninterrupted_weights(tmp_path):
    overrides = ["experiment=smoke", f"demos.path={tmp_path / 'demos'}", "n_demos=2", "algo.episodes=4",
                 "algo.discriminator_iters=3", "algo.ppo_epochs=2", "algo.policy_buffer=400",
                 "algo.bc_warm_start_epochs=1", "eval.episodes=0", "checkpoint.keep=10", "progress=false",
                 "plots=false"]
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    train(cfg, tmp_path / "uninterrupted")  # also records the demos

    killed = tmp_path / "killed"
    proc = subprocess.Popen([PEG_TRAIN, *overrides, f"hydra.run.dir={killed}"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    deadline = time.time() + 240
    while not (killed / "checkpoints" / "ckpt_000002.pt").exists():
        assert proc.poll() is None, proc.communicate()[1].decode()[-3000:]
        assert time.time() < deadline
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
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
