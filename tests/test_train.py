"""peg-train: config validation, GAIL/BC/PPO smoke runs, the discriminator reward in the PPO
batch, options, checkpoints (atomic, rotated, refused on mismatch), export, learning."""

import json
import math
import re
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_module
from hydra.errors import ConfigCompositionException
from omegaconf.errors import ConfigKeyError, ValidationError

import peg_torchrl
from peg_torchrl.artifacts.checkpoint import list_checkpoints, save_checkpoint
from peg_torchrl.collection import record_scripted
from peg_torchrl.conf_schema import register
from peg_torchrl.data import DemoDataError
from peg_torchrl.trainers import (
    CheckpointError,
    ConfigError,
    GAILTrainer,
    build_env,
    evaluate,
    load_checkpoint,
    load_policy,
    read_policy_file,
    train,
)
from peg_torchrl.trainers import run as run_module
from peg_torchrl.trainers.common import build_networks, seed_everything
from peg_torchrl.trainers.run import prepare_demos

register()
torch.set_num_threads(1)

PEG_TRAIN = str(Path(sys.executable).parent / "peg-train")
# 50 µm, a 3 mm deep hole, 2.5 s episodes (experiment=smoke): the expert inserts in ~1.2 s,
# a uniformly random policy (mean force 3.5 N down) needs ~3.5 s and never makes it.
QUIET = ["progress=false", "plots=false"]


def compose_train(overrides):
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """4 scripted demos of the smoke task, recorded once for the module."""
    path = tmp_path_factory.mktemp("demos") / "smoke"
    cfg = compose_train(["experiment=smoke", f"demos.path={path}", *QUIET])
    env = build_env(cfg)
    prepare_demos(cfg, env)
    return path


#: The task of experiment=smoke without its GAIL settings (for algo=bc / algo=ppo).
SMOKE_ENV = ["env.clearance_um=50", "env.task.geometry.hole_depth_mm=3", "env.task.episode.time_limit_s=2.5",
             "n_demos=4"]


def smoke(demos, *extra):
    """experiment=smoke (GAIL) with ``extra``; with ``algo=bc`` the same task for BC."""
    if "algo=bc" in extra:
        return compose_train([*SMOKE_ENV, f"demos.path={demos}", "eval.episodes=2", *QUIET, *extra])
    return compose_train(["experiment=smoke", f"demos.path={demos}", "eval.episodes=2", "algo.episodes=2",
                          *QUIET, *extra])


# --- composition and validation -------------------------------------------------------------


def test_default_config_is_the_paper_gail_run():
    cfg = compose_train([])
    assert cfg.algo.name == "gail" and cfg.algo.episodes == 20 and cfg.n_demos == 8
    assert cfg.algo.discriminator_iters == 100 and cfg.env.clearance_um is None
    assert cfg.logger.backend == "csv" and cfg.seed == 0
    for algo in ("bc", "ppo"):
        assert compose_train([f"algo={algo}"]).algo.name == algo


@pytest.mark.parametrize("override, error", [
    ("algo=sac", ConfigCompositionException),
    ("env=mars", ConfigCompositionException),
    ("logger=mlflow", ConfigCompositionException),
    ("algo.discriminator_iter=3", (ConfigCompositionException, ConfigKeyError)),
    ("algo.discriminator_iters=many", (ConfigCompositionException, ValidationError)),
    ("seed=zero", (ConfigCompositionException, ValidationError)),
    ("algo=bc algo.discriminator_iters=3", (ConfigCompositionException, ConfigKeyError)),
])
def test_typos_unknown_names_and_wrong_types_fail_at_composition(override, error):
    with pytest.raises(error):
        compose_train(override.split())


@pytest.mark.parametrize("override, match", [
    ("algo.discriminator_iters=0", r"algo.discriminator_iters=0 is invalid: expected an integer >= 1 \(K"),
    ("algo.lr=-0.001", r"algo.lr=-0.001 is invalid: expected > 0 \(a learning rate\)"),
    ("algo.discriminator_lr=0", r"algo.discriminator_lr=0.0 is invalid"),
    ("algo.loss.reward_form=exp", r"algo.loss.reward_form='exp' is invalid"),
    ("algo.episodes=0", r"algo.episodes=0 is invalid"),
    ("algo=bc algo.lr=-1", r"algo.lr=-1.0 is invalid"),
    ("eval.batch=0", r"eval.batch=0 is invalid: expected an integer >= 1 simulations"),
    ("env.workers=0", r"env.workers=0 is invalid: expected 'auto' or an int in 1\.\.4 "),
    ("env.workers=-1", r"env.workers=-1 is invalid: expected 'auto' or an int in 1\.\.4 "),
    ("env.workers=5", r"env.workers=5 is invalid: expected 'auto' or an int in 1\.\.4 \(at most one thread"),
    ("env.workers=many", r"env.workers='many' is invalid"),
    ("algo.loss.lmbda=1.5", r"algo.loss.lmbda=1.5 is invalid: expected in \[0, 1\]"),
    ("checkpoint.keep=0", r"checkpoint.keep=0 is invalid: expected an integer >= 1 checkpoints"),
    ("demos.label=noisy", r"demos.label='noisy' is invalid: expected one of \('executed', 'intended'\)"),
])
def test_bad_values_fail_before_training_naming_the_setting(tmp_path, override, match):
    cfg = compose_train(["experiment=smoke", *QUIET, *override.split()]) if "bc" not in override \
        else compose_train([*QUIET, *override.split()])
    with pytest.raises(ConfigError, match=match):
        train(cfg, tmp_path)
    assert not (tmp_path / "checkpoints").exists()


def test_env_hardware_composes_and_refuses_unsafe_limits_before_training(tmp_path):
    cfg = compose_train(["env=hardware", "env.port=10041", "env.link.realtime=false", *QUIET])
    assert cfg.env.host == "127.0.0.1" and cfg.env.port == 10041 and cfg.env.link.watchdog_periods == 3
    assert cfg.env.safety.max_down_force_n == 20.0 and cfg.env.task.episode.time_limit_s == 30.0
    env = build_env(cfg)  # builds without a controller: the link opens at the first reset
    assert env.base_env.link.port == 10041 and env.observation_spec["observation"].shape == (16, 12)
    env.close()
    cfg = compose_train(["env=hardware", "env.safety.max_down_force_n=500", *QUIET])
    with pytest.raises(ValueError, match="safety.max_down_force_n=500.*robot_max_force_n=78.45"):
        train(cfg, tmp_path)
    assert not (tmp_path / "checkpoints").exists()


def test_demos_of_another_clearance_are_refused(demos, tmp_path):
    cfg = smoke(demos, "env.clearance_um=25")
    with pytest.raises(DemoDataError, match="clearance_um.*50 µm.*25 µm"):
        train(cfg, tmp_path)


def test_demos_of_other_task_settings_warn_with_the_fields(demos, recwarn):
    cfg = smoke(demos)
    prepare_demos(cfg, build_env(cfg))
    assert not [w for w in recwarn if "other task settings" in str(w.message)]
    cfg = smoke(demos, "env.task.contact.friction=0.1")
    with pytest.warns(UserWarning, match=r"other task settings.*contact\.friction: 0\.06 -> 0\.1"):
        prepare_demos(cfg, build_env(cfg))


def test_demos_of_another_scripted_expert_warn_with_its_settings(demos, recwarn, tmp_path):
    cfg = smoke(demos)
    prepare_demos(cfg, build_env(cfg))
    assert not [w for w in recwarn if "another scripted expert" in str(w.message)]
    # a dataset whose meta kept only epsilon (as recordings did before the defaults were
    # stored too) matches the expert's defaults
    plain = tmp_path / "plain"
    record_scripted(plain, 1, seed=0, epsilon=cfg.demos.expert.epsilon, clearance_um=50.0,
                    task={"geometry": {"hole_depth_mm": 3.0}, "episode": {"time_limit_s": 2.5}},
                    progress=False)
    meta = json.loads((plain / "meta.json").read_text())
    meta["recorder"]["settings"] = {"epsilon": cfg.demos.expert.epsilon}
    (plain / "meta.json").write_text(json.dumps(meta))
    cfg_plain = smoke(demos, f"demos.path={plain}", "n_demos=1")
    prepare_demos(cfg_plain, build_env(cfg_plain))
    assert not [w for w in recwarn if "another scripted expert" in str(w.message)]
    recorded = cfg.demos.expert.epsilon
    cfg = smoke(demos, "demos.expert.epsilon=0.3", "demos.expert.backoff_s=0.5")
    with pytest.warns(UserWarning, match=r"another scripted expert.*demos\.expert\.backoff_s: 0\.3 -> 0\.5; "
                                         rf"demos\.expert\.epsilon: {recorded} -> 0\.3"):
        prepare_demos(cfg, build_env(cfg))
    cfg = smoke(demos, "demos.label=intended")
    with pytest.warns(UserWarning, match=r"another scripted expert.*demos\.label: 'executed' -> 'intended'"):
        prepare_demos(cfg, build_env(cfg))


def test_scripted_demos_of_another_mujoco_release_warn_with_the_versions(demos, recwarn, monkeypatch):
    cfg = smoke(demos)
    meta = json.loads((demos / "meta.json").read_text())
    assert meta["simulator_versions"] == peg_torchrl.simulator_versions()
    prepare_demos(cfg, build_env(cfg))
    assert not [w for w in recwarn if "recorded with mujoco" in str(w.message)]
    installed = peg_torchrl.simulator_versions()
    monkeypatch.setattr(run_module, "simulator_versions", lambda: {**installed, "mujoco": "9.0.0"})
    with pytest.warns(UserWarning, match=rf"recorded with dm-control .*, mujoco {installed['mujoco']}; "
                                         r"installed is dm-control .*, mujoco 9\.0\.0"):
        prepare_demos(cfg, build_env(cfg))


def test_demo_set_without_a_success_is_refused(tmp_path):
    path = tmp_path / "failed"
    record_scripted(path, 1, clearance_um=50.0, task={"geometry": {"hole_depth_mm": 3.0},
                                                     "episode": {"time_limit_s": 0.2}},
                    only_success=False, progress=False)
    cfg = compose_train(["experiment=smoke", f"demos.path={path}", "n_demos=1",
                         "env.task.episode.time_limit_s=0.2", *QUIET])
    with pytest.raises(DemoDataError, match="expected at least one successful episode"):
        train(cfg, tmp_path / "run")


# --- runs -------------------------------------------------------------------------------------


def test_gail_smoke_run_writes_everything(demos, tmp_path):
    cfg = smoke(demos, "algo.episodes=3", "checkpoint.keep=2", "plots=true", "algo.discriminator_iters=2")
    result = train(cfg, tmp_path)
    names = [p.name for p in list_checkpoints(tmp_path / "checkpoints")]
    assert names == ["ckpt_000002.pt", "ckpt_000003.pt"]
    assert not list((tmp_path / "checkpoints").glob("*.tmp"))
    assert (tmp_path / "learning_curves.png").stat().st_size > 0
    history = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [row["step"] for row in history] == [1, 2, 3]
    for key in ("generator_reward", "loss_discriminator", "expert_accuracy", "policy_accuracy",
                "loss_objective", "loss_critic", "entropy", "success", "insertion_time_s",
                "insertion_time_ma5_s"):
        assert all(math.isfinite(row[key]) for row in history), key
    times = [row["insertion_time_s"] for row in history]
    assert history[-1]["insertion_time_ma5_s"] == pytest.approx(sum(times) / 3)
    rows = (tmp_path / "logs" / "gail" / "scalars" / "loss_discriminator.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in rows] == [1, 2, 3]
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["eval"]["n_episodes"] == 2
    assert result["eval"]["success_rate"] == metrics["eval"]["success_rate"]
    assert metrics["config"]["algo"]["discriminator_iters"] == 2


def test_exported_policy_loads_without_hydra_and_matches(demos, tmp_path):
    cfg = smoke(demos, "algo=bc", "algo.epochs=2", "eval.episodes=0")
    train(cfg, tmp_path)
    info = read_policy_file(tmp_path / "policy.pt")
    assert info["builder"] == "peg_torchrl.modules.make_conv_actor" and info["env"]["clearance_um"] == 50.0
    assert info["environment"]["torch"] == torch.__version__ and len(info["environment"]["code"]) == 16
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["environment"]["code"] == info["environment"]["code"]
    actor = load_policy(tmp_path / "policy.pt", deterministic=True)
    ckpt = load_checkpoint(tmp_path)
    state = ckpt["state"]["algo"]["best_state"]
    assert all(torch.equal(actor.state_dict()[k], v) for k, v in state.items())
    env = build_env(cfg, seed=0)
    td = actor(env.reset())
    assert td["action"].shape == (4,) and td["action"].sum() == 1


def test_bc_validation_split_and_early_stopping(demos, tmp_path):
    cfg = smoke(demos, "algo=bc", "algo.epochs=200", "algo.patience=2", "algo.lr=0.05", "eval.episodes=0")
    result = train(cfg, tmp_path)
    history = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert result["iterations"] < 200  # stopped early
    best = min(row["val_loss_bc"] for row in history)
    assert history[-1]["best_val_loss_bc"] == best
    assert all("val_accuracy" in row for row in history)


@pytest.mark.parametrize("algo, extra, trained", [
    ("ppo", ["algo.episodes=2", "algo.ppo_epochs=1"], "ppo: trained 2 episodes"),
    ("bc", ["algo.epochs=2"], "bc: trained 2 epochs"),
])
def test_smoke_run_through_the_peg_train_command(demos, tmp_path, algo, extra, trained):
    import subprocess

    cmd = [PEG_TRAIN, f"algo={algo}", *extra, *SMOKE_ENV, "env.task.episode.time_limit_s=1",
           f"demos.path={demos}", "eval.episodes=1", "progress=false", f"hydra.run.dir={tmp_path}"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"{trained}; 1 held-out episodes: success" in out.stdout
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert (metrics["demos"] is None) == (algo == "ppo") and len(metrics["history"]) == 2
    assert (tmp_path / "policy.pt").exists() and (tmp_path / ".hydra" / "config.yaml").exists()


# --- GAIL internals -----------------------------------------------------------------------------


def _gail_trainer(demos, *extra):
    cfg = smoke(demos, *extra)
    seed_everything(0)
    env = build_env(cfg, seed=0)
    expert, _ = prepare_demos(cfg, env)
    train_env = build_env(cfg, seed=0, num_envs=cfg.algo.episodes_per_iter, parallel=cfg.algo.parallel)
    nets = build_networks(cfg, env)
    return GAILTrainer(cfg.algo, train_env, nets, 0.01, 0, expert), nets


def test_discriminator_reward_replaces_the_task_reward_in_the_ppo_batch(demos):
    trainer, nets = _gail_trainer(demos, "algo.discriminator_iters=2", "algo.ppo_epochs=1")
    seen = []
    update = trainer.ppo_update
    trainer.ppo_update = lambda batch: (seen.append(batch.clone()), update(batch))[1]
    trainer.iteration(0)
    (batch,) = seen
    with torch.no_grad():
        logit = nets["discriminator"](batch.select("observation", "action"))["d_logit"]
    assert torch.allclose(batch["next", "reward"], logit)  # airl form: the logit
    task = batch["next", "task_reward"]
    assert torch.allclose(task[:-1], torch.full_like(task[:-1], -0.01))  # time cost 1/s
    assert not torch.allclose(batch["next", "reward"], task)
    assert "advantage" in batch.keys() and "value_target" in batch.keys()


def test_gail_advantage_uses_the_configured_gae_lambda(demos):
    # lambda = 0: the advantage is the one-step TD error of the discriminator reward
    trainer, _ = _gail_trainer(demos, "algo.discriminator_iters=1", "algo.ppo_epochs=1",
                               "algo.loss.lmbda=0", "env.task.episode.time_limit_s=0.5")
    seen = []
    update = trainer.ppo_update
    trainer.ppo_update = lambda batch: (seen.append(batch.clone()), update(batch))[1]
    trainer.iteration(0)
    (batch,) = seen
    value, nxt = batch["state_value"], batch["next", "state_value"]  # the critic before the update
    gamma = trainer.cfg.loss.gamma
    td_error = batch["next", "reward"] + gamma * (~batch["next", "terminated"]) * nxt - value
    assert torch.allclose(batch["advantage"], td_error, atol=1e-5)
    assert compose_train([]).algo.loss.lmbda == 0.5  # the default (docs/training.md)


@pytest.mark.parametrize("option, check", [
    ("algo.loss.gradient_penalty=10", lambda m, t: m["gradient_penalty"] > 0),
    ("algo.loss.reward_form=gail", lambda m, t: m["generator_reward"] > 0),
    ("algo.loss.reward_form=log_d", lambda m, t: m["generator_reward"] < 0),
    ("algo.loss.absorbing=true", lambda m, t: "absorbing" in t.discriminator.in_keys),
    ("algo.bc_warm_start_epochs=3 algo.bc_lr=0.01",
     lambda m, t: m["warm_start_loss_bc"] < 1.0 and m["entropy"] < 1.2),
    ("algo.episodes_per_iter=2", lambda m, t: len(m["episodes"]) == 2 and t.env.batch_size == (2,)),
    ("algo.policy_buffer=1000", lambda m, t: len(t.policy_buffer) == sum(
        round(e["insertion_time_s"] / 0.01) for e in m["episodes"])),
])
def test_gail_options_have_their_effect(demos, option, check):
    trainer, _ = _gail_trainer(demos, "algo.discriminator_iters=2", "algo.ppo_epochs=1",
                               "env.task.episode.time_limit_s=0.5", *option.split())
    metrics = trainer.iteration(0)
    assert check(metrics, trainer), metrics


@pytest.mark.parametrize("anneal, expected", [(True, [3e-4, 1.5e-4]), (False, [3e-4, 3e-4])])
def test_anneal_lr_decays_the_generator_lr_linearly_over_the_run(demos, anneal, expected):
    trainer, _ = _gail_trainer(demos, "algo.discriminator_iters=1", "algo.ppo_epochs=1", "algo.episodes=4",
                               f"algo.anneal_lr={str(anneal).lower()}", "env.task.episode.time_limit_s=0.3")
    lrs = [trainer.iteration(i)["lr"] for i in (0, 2)]  # the lr of iteration i: set from i alone
    assert lrs == pytest.approx(expected)
    assert trainer.optim_d.param_groups[0]["lr"] == pytest.approx(1e-3)  # the discriminator's stays


def test_parallel_envs_roll_out_in_worker_processes(demos):
    from torchrl.envs import ParallelEnv

    trainer, _ = _gail_trainer(demos, "algo.discriminator_iters=1", "algo.ppo_epochs=1", "algo.parallel=true",
                               "algo.episodes_per_iter=2", "env.task.episode.time_limit_s=0.3")
    try:
        assert isinstance(trainer.env, ParallelEnv)
        metrics = trainer.iteration(0)
        assert len(metrics["episodes"]) == 2
        assert all(e["insertion_time_s"] == pytest.approx(0.3) for e in metrics["episodes"])
    finally:
        trainer.env.close()


def test_rollout_keeps_each_simulations_first_episode_and_stops_stepping_it():
    from peg_torchrl.envs import ScriptedExpert, make_env
    from peg_torchrl.trainers import rollout_episodes

    # 50 µm, a 3 mm hole, 2.5 s: the expert inserts in ~1.2 s, at lengths that differ by start
    env = make_env(num_envs=3, clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)
    out = rollout_episodes(env, ScriptedExpert().as_module(), seed=4)
    mask, done = out["collector", "mask"], out["next", "done"].squeeze(-1)
    lengths = mask.sum(-1)
    assert out.batch_size[1] == int(lengths.max())  # ends with the slowest simulation
    assert len(set(lengths.tolist())) > 1, lengths  # episodes of different lengths
    for b in range(3):
        n = int(lengths[b])
        assert mask[b, :n].all() and not mask[b, n:].any()
        assert done[b, n - 1] and not done[b, : n - 1].any()
        assert out["next", "step_count"][b, n - 1].item() == n
        # a finished simulation is not stepped on: its physics clock stopped at its end
        assert env.base_env.simulations.time_s()[b] == pytest.approx(n * 0.01)
    assert bool(out["next", "terminated"][mask].sum() == 3)  # all three inserted


# --- checkpoints ----------------------------------------------------------------------------------


def test_checkpoint_of_another_config_or_version_is_refused(demos, tmp_path, monkeypatch):
    tiny = ["algo.episodes=1", "eval.episodes=0", "algo.ppo_epochs=1"]
    train(smoke(demos, *tiny, "algo.discriminator_iters=1"), tmp_path)
    other = smoke(demos, *tiny, "algo.discriminator_iters=3", f"resume={tmp_path}")
    differs = r"algo.discriminator_iters: 1 vs 3 \(the run vs this command line\)"
    with pytest.raises(CheckpointError, match=differs):
        train(other, tmp_path / "x", user_overrides=["algo.discriminator_iters=3", f"resume={tmp_path}"])
    monkeypatch.setattr(peg_torchrl, "__version__", "9.9.9")
    with pytest.raises(CheckpointError, match="written by peg-torchrl 0.1.0, this is 9.9.9"):
        load_checkpoint(tmp_path)


def test_checkpoint_of_another_mujoco_release_is_refused(tmp_path, monkeypatch):
    save_checkpoint(tmp_path, 1, {"w": torch.ones(3)}, {"seed": 0})
    installed = peg_torchrl.simulator_versions()
    assert set(installed) == {"mujoco", "dm-control"} and "missing" not in installed.values()
    assert load_checkpoint(tmp_path)["simulator_versions"] == installed
    monkeypatch.setattr(peg_torchrl, "simulator_versions", lambda: {**installed, "mujoco": "9.0.0"})
    with pytest.raises(CheckpointError, match=rf"mujoco {installed['mujoco']} -> 9.0.0"):
        load_checkpoint(tmp_path)
    with pytest.warns(UserWarning, match=rf"version change \(mujoco {installed['mujoco']} -> 9"):
        assert load_checkpoint(tmp_path, force=True)["iteration"] == 1
    # a checkpoint written before the versions were recorded still loads
    payload = torch.load(list_checkpoints(tmp_path)[-1], weights_only=False)
    del payload["simulator_versions"]
    torch.save(payload, list_checkpoints(tmp_path)[-1])
    assert torch.equal(load_checkpoint(tmp_path)["state"]["w"], torch.ones(3))


def test_checkpoint_of_another_torch_or_numpy_is_refused_unless_forced(tmp_path, monkeypatch):
    import peg_torchrl.artifacts.checkpoint as checkpoint_module
    from peg_torchrl.provenance import environment

    save_checkpoint(tmp_path, 1, {"w": torch.ones(3)}, {"seed": 0})
    recorded = load_checkpoint(tmp_path)["environment"]
    assert recorded == environment() and recorded["torch"] == torch.__version__
    now = {**recorded, "torch": "9.9.9", "numpy": "0.0.1"}
    monkeypatch.setattr(checkpoint_module, "environment", lambda: now)
    installed = re.escape(torch.__version__)
    with pytest.raises(CheckpointError, match=rf"torch {installed} -> 9\.9\.9, numpy .* -> 0\.0\.1.*resume_"):
        load_checkpoint(tmp_path)
    with pytest.warns(UserWarning, match="resuming across a version change"):
        assert torch.equal(load_checkpoint(tmp_path, force=True)["state"]["w"], torch.ones(3))
    # written by other code (a file it ran has changed since) it resumes, with a warning
    # naming the commit it was written by
    monkeypatch.setattr(checkpoint_module, "environment", environment)
    path = load_checkpoint(tmp_path)["path"]
    payload = torch.load(path, weights_only=True)
    payload["environment"]["code_files"][0] = "000000000000"
    torch.save(payload, path)
    files = len(recorded["code_files"])
    changed = f"{recorded['commit'][:12]}: 1 of the {files} files it ran have changed since"
    with pytest.warns(UserWarning, match=f"written by other code \\(commit {changed}"):
        load_checkpoint(tmp_path)


def test_resume_across_a_torch_change_needs_resume_force(demos, tmp_path):
    cfg = smoke(demos, "algo.episodes=2", "eval.episodes=0", "checkpoint.keep=5")
    train(cfg, tmp_path)
    first, newest = list_checkpoints(tmp_path / "checkpoints")
    newest.unlink()  # one iteration left to train
    payload = torch.load(first, weights_only=True)
    payload["environment"]["torch"] = "0.0.1"
    torch.save(payload, first)
    installed = re.escape(torch.__version__)
    with pytest.raises(CheckpointError, match=rf"torch 0\.0\.1 -> {installed}.*resume_force"):
        train(smoke(demos, f"resume={tmp_path}"), tmp_path, [f"resume={tmp_path}"])
    with pytest.warns(UserWarning, match=r"resuming across a version change \(torch 0\.0\.1"):
        result = train(smoke(demos, f"resume={tmp_path}", "resume_force=true"), tmp_path,
                       [f"resume={tmp_path}", "resume_force=true"])
    assert result["iterations"] == 2
    assert load_checkpoint(tmp_path)["environment"]["torch"] == torch.__version__


def test_a_crash_while_writing_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    good = save_checkpoint(tmp_path, 1, {"w": torch.ones(3)}, {"seed": 0})

    def crash(obj, f, *args, **kwargs):
        f.write(b"half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(tmp_path, 2, {"w": torch.zeros(3)}, {"seed": 0})
    monkeypatch.undo()
    assert list_checkpoints(tmp_path) == [good]
    assert torch.equal(load_checkpoint(tmp_path)["state"]["w"], torch.ones(3))


# --- learning on an easy clearance ------------------------------------------------------------------


def _untrained_success(cfg) -> float:
    seed_everything(cfg.seed)
    env = build_env(cfg, seed=cfg.eval.seed)
    actor = build_networks(cfg, env)["actor"]
    return evaluate(env, actor, cfg.eval.episodes, cfg.eval.seed).success_rate


def test_bc_improves_success_over_the_untrained_policy(demos, tmp_path):
    cfg = smoke(demos, "algo=bc", "algo.epochs=30", "algo.lr=3e-3", "eval.episodes=6")
    before = _untrained_success(cfg)
    after = train(cfg, tmp_path)["eval"]["success_rate"]
    assert before <= 1 / 6 and after >= before + 0.5, (before, after)


def test_gail_improves_success_over_the_untrained_policy(demos, tmp_path):
    cfg = smoke(demos, "algo.episodes=8", "algo.episodes_per_iter=2", "algo.discriminator_iters=20",
                "algo.ppo_epochs=15", "algo.lr=2e-3", "eval.episodes=6", "checkpoint.every=0")
    before = _untrained_success(cfg)
    after = train(cfg, tmp_path)["eval"]["success_rate"]
    assert before <= 1 / 6 and after >= before + 1 / 3, (before, after)
