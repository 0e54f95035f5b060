"""Same seeds, same results: fingerprints of a smoke GAIL run (its demonstrations, final
weights and held-out figures) and of raw sim and emulator trajectories, recorded before
the package was reorganised (task contract, config split, layering), compared bit for bit.

A change that is meant to change results updates ``RECORDED`` in the same commit and says
why; print the new values with ``PEG_PRINT_FINGERPRINTS=1 python -m pytest -q -s
tests/test_regression.py``.

The trained networks' weights are bit-reproducible on one kind of CPU, not across kinds:
torch picks other kernels on another instruction set (the same run gives other last bits on
an Intel Xeon with AVX-512 than on an AMD EPYC, while the demos, the simulated trajectories
and the held-out episodes stay the same). So their digests are recorded per CPU model
(:data:`NETWORKS`); on a CPU with none recorded, that one test is skipped, naming the CPU.
"""

import hashlib
import os

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module

from peg_torchrl.conf_schema import register
from peg_torchrl.data import read_demos
from peg_torchrl.envs import ScriptedExpert, load, make_env
from peg_torchrl.provenance import cpu_model
from peg_torchrl.trainers import load_checkpoint, train
from peg_torchrl.trainers.common import build_env

register()

PRINT = os.environ.get("PEG_PRINT_FINGERPRINTS") == "1"

#: Values measured on the tree before the reorganisation (torch 2.13.0, MuJoCo 4.0.1).
RECORDED = {
    'demos': '9186aa4b29d217e1',
    'eval_success_rate': 0.0,
    'eval_episodes': [(False, 250, 'slow', 0.348932326, 2.102352381),
                      (False, 250, 'slow', 0.493685544, 1.035532236),
                      (False, 250, 'slow', 0.268727332, 0.247424364),
                      (False, 250, 'slow', 0.178973287, 0.227268949)],
    'dm_control_trajectory': 'e485f520303c0f16',
    'torchrl_trajectory': '3c083270e74c4a77',
}


#: The smoke run's final weights per CPU model (peg_torchrl.provenance.cpu_model()).
NETWORKS = {
    "AMD EPYC": {'actor': '0f1351ed7802c3f5', 'critic': '89f80715442b0c77',
                 'discriminator': '9adb077dc70fa1e4'},
    "Intel(R) Xeon(R) Processor": {'actor': 'ec8dcee086cd5143', 'critic': 'c97aa8aa0a5ac257',
                                   'discriminator': 'ba5f6d456f63538c'},
}


def digest(*arrays) -> str:
    """SHA-256 (first 16 hex digits) of the arrays' bytes, in order."""
    h = hashlib.sha256()
    for a in arrays:
        a = a.detach().cpu().numpy() if isinstance(a, torch.Tensor) else np.asarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def state_digest(state: dict) -> str:
    return digest(*[state[k] for k in sorted(state)])


def check(name: str, value) -> None:
    if PRINT:
        print(f"    {name!r}: {value!r},")
        return
    assert value == RECORDED[name], f"{name} changed: {value!r} != recorded {RECORDED[name]!r}"


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """experiment=smoke, 2 GAIL episodes from a random policy (no BC warm start: the run the
    fingerprints were recorded with), 4 held-out starts, from freshly recorded demos."""
    root = tmp_path_factory.mktemp("regression")
    overrides = ["experiment=smoke", f"demos.path={root / 'demos'}", "algo.episodes=2", "eval.episodes=4",
                 "algo.bc_warm_start_epochs=0", "progress=false", "plots=false"]
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    torch.set_num_threads(1)
    result = train(cfg, root / "run")
    return root, result


def test_smoke_gail_run_reproduces_demos_weights_and_figures(smoke_run):
    root, result = smoke_run
    demos = read_demos(root / "demos")
    steps = demos.steps
    check("demos", digest(*[steps.get(k) for k in sorted(steps.keys(True, True), key=str)]))
    check("eval_success_rate", result["eval"]["success_rate"])
    episodes = [(e["success"], e["steps"], e["outcome"], round(e["max_penetration_um"], 9),
                 round(e["final_depth_mm"], 9)) for e in result["eval"]["episodes"]]
    check("eval_episodes", episodes)


def test_smoke_gail_run_reproduces_its_weights_on_this_cpu(smoke_run):
    root, _ = smoke_run
    cpu = cpu_model()
    state = load_checkpoint(root / "run")["state"]["algo"]
    digests = {net: state_digest(state[net]) for net in ("actor", "critic", "discriminator")}
    if PRINT:
        print(f"    {cpu!r}: {digests!r},")
        return
    if cpu not in NETWORKS:
        capability = torch.backends.cpu.get_cpu_capability()
        pytest.skip(f"no weights recorded for the CPU {cpu!r} (torch {capability}): "
                    "PEG_PRINT_FINGERPRINTS=1 prints them for NETWORKS")
    assert digests == NETWORKS[cpu], f"weights changed on {cpu}: {digests} != recorded {NETWORKS[cpu]}"


def test_raw_dm_control_trajectory_is_unchanged():
    env = load(clearance_um=50.0, seed=11, hole_depth_mm=3.0, time_limit_s=2.5)
    expert = ScriptedExpert(seed=11, epsilon=0.2)
    ts = env.reset()
    rows = [ts.observation["pose"]]
    while not ts.last():
        ts = env.step(expert.act(ts))
        rows.append(np.concatenate([ts.observation[k] for k in sorted(ts.observation)] + [[ts.discount]]))
    check("dm_control_trajectory", digest(*rows))


def test_batched_torchrl_trajectory_is_unchanged():
    env = make_env(seed=5, clearance_um=50.0, num_envs=3, hole_depth_mm=3.0, time_limit_s=1.0)
    torch.manual_seed(0)
    td = env.rollout(150, break_when_any_done=False)
    keys = sorted(td.keys(True, True), key=str)
    check("torchrl_trajectory", digest(*[td.get(k).float() for k in keys]))


def test_env_built_from_config_matches_make_env():
    """build_env (what peg-train uses) and make_env give the same first observation."""
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=["experiment=smoke"])
    a = build_env(cfg, seed=3).reset()
    b = make_env(seed=3, clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5).reset()
    assert torch.equal(a["observation"], b["observation"])
