"""Same seeds, same results: fingerprints of a smoke GAIL run (its demonstrations, final
weights and held-out figures) and of raw sim and emulator trajectories, recorded before
the package was reorganised (task contract, config split, layering), compared bit for bit.

A change that is meant to change results updates ``RECORDED`` in the same commit and says
why; print the new values with ``PEG_PRINT_FINGERPRINTS=1 python -m pytest -q -s
tests/test_regression.py``.

What a recorded value holds on: the fingerprints were recorded in the lock's environment
(requirements/figures.txt: other MuJoCo, numpy or torch releases simulate and train other
last bits), so they are compared only there; the trained networks' weights also depend on
the kernels torch runs (an Intel Xeon with AVX-512 gives other last bits than an AMD EPYC
with AVX2, while the demos, the simulated trajectories and the held-out episodes stay the
same), so they are recorded per :func:`~peg_torchrl.provenance.torch_platform` and thread
count (:data:`NETWORKS`). Where no record applies (another environment, a platform with
none), the test says so in one line, and every machine still proves what it can: the same
run twice gives the same bits.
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
from peg_torchrl.provenance import lock_differences, torch_platform
from peg_torchrl.trainers import load_checkpoint, train
from peg_torchrl.trainers.common import build_env

register()

PRINT = os.environ.get("PEG_PRINT_FINGERPRINTS") == "1"
#: The installed releases that are not the lock's (``[]`` in the lock's environment).
NOT_LOCKED = lock_differences()
THREADS = 1  # the smoke run's torch intra-op threads

#: Values measured on the tree before the reorganisation (torch 2.13.0, MuJoCo 4.0.1, the
#: lock's environment), the same on every platform the weights below were recorded on.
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


#: The smoke run's final weights (lock's environment, 1 thread) per torch platform
#: (:func:`peg_torchrl.provenance.torch_platform`): an AMD EPYC with AVX2, and the same CPU
#: with torch's default kernels (``ATEN_CPU_CAPABILITY=default``: every digest differs);
#: an Intel Xeon with AVX-512, recorded under its CPU name at e4f18f9.
NETWORKS = {
    ("x86_64 AuthenticAMD, torch AVX2", 1): {'actor': '0f1351ed7802c3f5', 'critic': '89f80715442b0c77',
                                             'discriminator': '9adb077dc70fa1e4'},
    ("x86_64 AuthenticAMD, torch DEFAULT", 1): {'actor': '074391dc855a3d29', 'critic': '312f861468c43d9f',
                                                'discriminator': '3a8879cf7e8791d2'},
    ("x86_64 GenuineIntel, torch AVX512", 1): {'actor': 'ec8dcee086cd5143', 'critic': 'c97aa8aa0a5ac257',
                                               'discriminator': 'ba5f6d456f63538c'},
}


TWICE = "test_the_smoke_gail_run_gives_the_same_bits_twice_on_this_machine checks it here"


def recorded_here(what: str, proven: str) -> None:
    """Skip, in one line, where ``what``'s record does not apply (outside the lock's
    environment), naming what this machine proved instead (``proven``)."""
    if NOT_LOCKED and not PRINT:
        pytest.skip(f"{what} recorded in the lock's environment (requirements/figures.txt), not this one "
                    f"({', '.join(NOT_LOCKED)}); {proven}")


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


def _smoke(root):
    """experiment=smoke, 2 GAIL episodes from a random policy (no BC warm start: the run the
    fingerprints were recorded with), 4 held-out starts, from freshly recorded demos: the
    fingerprints of its demos, held-out episodes and final weights."""
    overrides = ["experiment=smoke", f"demos.path={root / 'demos'}", "algo.episodes=2", "eval.episodes=4",
                 "algo.bc_warm_start_epochs=0", "progress=false", "plots=false"]
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    torch.set_num_threads(THREADS)
    result = train(cfg, root / "run")
    steps = read_demos(root / "demos").steps
    state = load_checkpoint(root / "run")["state"]["algo"]
    return {"demos": digest(*[steps.get(k) for k in sorted(steps.keys(True, True), key=str)]),
            "eval_success_rate": result["eval"]["success_rate"],
            "eval_episodes": [(e["success"], e["steps"], e["outcome"], round(e["max_penetration_um"], 9),
                               round(e["final_depth_mm"], 9)) for e in result["eval"]["episodes"]],
            "networks": {net: state_digest(state[net]) for net in ("actor", "critic", "discriminator")}}


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    return _smoke(tmp_path_factory.mktemp("regression"))


def test_the_smoke_gail_run_gives_the_same_bits_twice_on_this_machine(smoke_run, tmp_path):
    """What every machine can prove, record or none: the same run again, in this process,
    gives the same demos, held-out episodes and weights."""
    assert _smoke(tmp_path) == smoke_run


def test_smoke_gail_run_reproduces_demos_and_figures(smoke_run):
    recorded_here("the smoke run's demos and held-out episodes were", f"the same run twice: {TWICE}")
    for name in ("demos", "eval_success_rate", "eval_episodes"):
        check(name, smoke_run[name])


def test_smoke_gail_run_reproduces_its_weights_on_this_platform(smoke_run):
    platform = (torch_platform(), THREADS)
    digests = smoke_run["networks"]
    if PRINT:
        print(f"    {platform!r}: {digests!r},")
        return
    recorded_here("the smoke run's weights were", f"the same run twice: {TWICE}")
    if platform not in NETWORKS:
        pytest.skip(f"no weights recorded for {platform[0]} with {THREADS} thread (the same run twice: "
                    f"{TWICE}; PEG_PRINT_FINGERPRINTS=1 prints them for NETWORKS)")
    assert digests == NETWORKS[platform], f"weights changed on {platform}: {digests} != {NETWORKS[platform]}"


def _dm_control_trajectory() -> str:
    env = load(clearance_um=50.0, seed=11, hole_depth_mm=3.0, time_limit_s=2.5)
    expert = ScriptedExpert(seed=11, epsilon=0.2)
    ts = env.reset()
    rows = [ts.observation["pose"]]
    while not ts.last():
        ts = env.step(expert.act(ts))
        rows.append(np.concatenate([ts.observation[k] for k in sorted(ts.observation)] + [[ts.discount]]))
    return digest(*rows)


def test_raw_dm_control_trajectory_is_unchanged():
    trajectory = _dm_control_trajectory()
    assert _dm_control_trajectory() == trajectory, "the same seeds simulated other bits the second time"
    recorded_here("the dm_control trajectory was", "the same trajectory twice matched here")
    check("dm_control_trajectory", trajectory)


def _torchrl_trajectory() -> str:
    env = make_env(seed=5, clearance_um=50.0, num_envs=3, hole_depth_mm=3.0, time_limit_s=1.0)
    torch.manual_seed(0)
    td = env.rollout(150, break_when_any_done=False)
    env.close()
    keys = sorted(td.keys(True, True), key=str)
    return digest(*[td.get(k).float() for k in keys])


def test_batched_torchrl_trajectory_is_unchanged():
    trajectory = _torchrl_trajectory()
    assert _torchrl_trajectory() == trajectory, "the same seeds simulated other bits the second time"
    recorded_here("the TorchRL trajectory was", "the same trajectory twice matched here")
    check("torchrl_trajectory", trajectory)


def test_env_built_from_config_matches_make_env():
    """build_env (what peg-train uses) and make_env give the same first observation."""
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=["experiment=smoke"])
    a = build_env(cfg, seed=3).reset()
    b = make_env(seed=3, clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5).reset()
    assert torch.equal(a["observation"], b["observation"])
