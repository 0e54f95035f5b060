"""Hydra configs: composition, strict schemas, instantiation; peg-eval end to end."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.errors import ConfigCompositionException
from hydra.utils import instantiate
from omegaconf.errors import ConfigKeyError, ValidationError

from peg_torchrl.conf_schema import register
from peg_torchrl.envs import PegInHoleEnv
from peg_torchrl.evaluation import wilson_interval

register()


def _compose(overrides):
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        return compose(config_name="eval", overrides=overrides)


def test_env_sim_instantiates_with_overrides():
    cfg = _compose(["env.clearance_um=25", "env.task.contact.friction=0.2", "env.num_envs=2",
                    "env.window=8"])
    env = instantiate(cfg.env, seed=0)
    base = env.base_env
    assert isinstance(base, PegInHoleEnv)
    assert base.config.geometry.clearance_um == 25.0
    assert base.config.contact.friction == 0.2
    assert env.reset()["observation"].shape == (2, 8, 12)


@pytest.mark.parametrize("override, error", [
    ("env.task.contact.frction=0.2", (ConfigCompositionException, ConfigKeyError)),
    ("env.task.contact.friction=rough", (ConfigCompositionException, ValidationError)),
    ("env.windw=8", (ConfigCompositionException, ConfigKeyError)),
    ("n_episodes=many", (ConfigCompositionException, ValidationError)),
])
def test_typos_and_wrong_types_fail_at_composition(override, error):
    with pytest.raises(error):
        _compose([override])


def test_bad_value_fails_at_construction_with_field_name():
    cfg = _compose(["env.task.geometry.clearance_um=-3"])
    with pytest.raises(Exception, match="geometry.clearance_um"):
        instantiate(cfg.env, seed=0)


def test_peg_eval_runs_and_writes_json(tmp_path):
    cmd = [sys.executable, "-c", "from peg_torchrl.cli import eval_main; eval_main()",
           "n_episodes=2", "env.clearance_um=50", "env.num_envs=2", f"hydra.run.dir={tmp_path}"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "success 100.0% (2/2" in out.stdout
    data = json.loads((tmp_path / "eval.json").read_text())
    assert data["n_episodes"] == 2 and data["success_rate"] == 1.0
    env = data["config"]["env"]  # env.clearance_um is written into the task: one place
    assert len(data["episodes"]) == 2 and env["task"]["geometry"]["clearance_um"] == 50.0
    assert env["clearance_um"] is None


def test_wilson_interval_against_hand_computed_values():
    # 8/10 at 95 %: centre (0.8 + 1.9208/10) / 1.38415, half-width 0.2367...
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert wilson_interval(0, 20)[0] == 0.0
    assert wilson_interval(20, 20) == (pytest.approx(0.8389, abs=1e-4), 1.0)
    with pytest.raises(ValueError, match="n=0"):
        wilson_interval(0, 0)


def test_a_moved_override_fails_naming_its_new_spelling():
    out = subprocess.run([str(Path(sys.executable).parent / "peg-train"), "discriminator.absorbing=true"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "discriminator.absorbing is now algo.loss.absorbing" in out.stderr
