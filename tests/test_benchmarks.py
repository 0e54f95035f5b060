"""The profile benchmark still finds what it times: every category gets time and little is
left unattributed, and the physics it counts is the steps the run simulated (a smoke run in
a process of its own: the benchmark patches the library's classes)."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_train_profile_accounts_for_the_whole_run(tmp_path):
    out = tmp_path / "profile.json"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "train_profile.py"), "--quick", "--json", str(out), "--",
           "algo.episodes=1", "eval.episodes=1", "n_demos=2", f"demos.path={tmp_path / 'demos'}",
           "plots=false"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(out.read_text())
    seconds = report["seconds"]
    # every category is reached, and little is left unattributed (a renamed function the
    # benchmark patches would fall through to "other")
    for category in ("physics", "task Python", "TorchRL env, transforms, rollout", "policy inference",
                     "PPO update", "discriminator", "held-out evaluation", "checkpoint and log I/O", "setup"):
        assert seconds[category] > 0, category
    assert seconds["other"] < 0.1 * report["wall_s"]
    # one training episode and one held-out episode of the 2.5 s smoke task, demos recorded
    assert report["control_steps"] >= 2 * 250
    assert "physics" in done.stdout and "wall / physics" in done.stdout
