"""Demonstration store: round trips, load-time windowing, atomic append under kill,
every bad-input case on a damaged copy, and ensure_demos."""

import hashlib
import json
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import traceback
from pathlib import Path

import numpy as np
import pytest
import torch

from peg_torchrl.collection import demo_steps, ensure_demos, record_scripted, recording_env
from peg_torchrl.data import (
    SCHEMA_VERSION,
    DemoDataError,
    DemoStore,
    load_demos,
    read_demos,
)
from peg_torchrl.data.layout import FIELDS
from peg_torchrl.envs import ScriptedExpert, make_env

#: A quick task: 50 µm clearance and a 3 mm deep hole (episodes of ~120 steps).
TASK = dict(clearance_um=50.0, hole_depth_mm=3.0)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "scripted"
    results = record_scripted(path, 3, seed=0, progress=False, **TASK)
    return path, results


@pytest.fixture
def copy(dataset, tmp_path):
    """A fresh copy of the recorded dataset, to damage."""
    target = tmp_path / "copy"
    shutil.copytree(dataset[0], target)
    return target


def tree_digest(path: Path) -> dict:
    return {str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(path.rglob("*")) if p.is_file() and p.name != ".lock"}


def assert_same_steps(a, b, skip=()):
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        if key not in skip:
            assert torch.equal(a.get(key), b.get(key)), key


# --- round trips ------------------------------------------------------------------------
def test_record_store_load_gives_the_recorded_tensors(tmp_path):
    env = recording_env(0, **TASK)
    rollouts = []
    store = DemoStore.create(tmp_path / "d", clearance_um=50.0, source="scripted")
    for seed in (4, 5):
        env.set_seed(seed)
        rollout = env.rollout(3001, ScriptedExpert(seed=seed).as_module(), break_when_any_done=True)
        rollouts.append(rollout)
        assert store.append(demo_steps(rollout), seed=seed) == seed - 4
    demos = read_demos(tmp_path / "d")
    assert demos.n_episodes == 2 and demos.meta["n_steps"] == sum(r.shape[0] for r in rollouts)
    for i, rollout in enumerate(rollouts):
        steps = demos.episode(i)
        assert torch.equal(steps["episode"], torch.full((rollout.shape[0],), i))
        for key in ["pose", "wrench", "action", ("next", "pose"), ("next", "reward"), ("next", "terminated")]:
            assert torch.equal(steps[key], rollout[key]), key
        assert torch.equal(steps["command"], rollout["next", "commanded_wrench"])
        assert steps["is_init"][0] and not steps["is_init"][1:].any()
        record = demos.meta["episodes"][i]
        assert record["seed"] == 4 + i and record["success"] and record["length"] == rollout.shape[0]
        assert record["insertion_time_s"] == pytest.approx(rollout.shape[0] * 0.01)


def test_scripted_recording_is_reproducible_and_meta_complete(dataset, tmp_path):
    path, results = dataset
    assert [r.saved_as for r in results] == [0, 1, 2] and all(r.success for r in results)
    again = record_scripted(tmp_path / "again", 3, seed=0, progress=False, **TASK)
    assert [r.steps for r in again] == [r.steps for r in results]
    assert_same_steps(read_demos(path).steps, read_demos(tmp_path / "again").steps)
    meta = json.loads((path / "meta.json").read_text())
    assert meta["schema_version"] == SCHEMA_VERSION and meta["format"] == "peg-torchrl-demos"
    assert meta["source"] == "scripted" and meta["clearance_um"] == 50.0
    assert meta["control_rate_hz"] == 100.0 and meta["package_version"]
    assert meta["environment"]["mujoco"] == meta["simulator_versions"]["mujoco"]
    assert meta["environment"]["torch"] == torch.__version__ and "commit" in meta["environment"]
    assert meta["task"]["geometry"]["hole_depth_mm"] == 3.0
    assert meta["recorder"]["settings"]["epsilon"] == 0.05
    assert meta["recorder"]["settings"]["backoff_s"] == 0.3  # defaults are recorded too
    assert [e["seed"] for e in meta["episodes"]] == [0, 1, 2]
    assert "mm" in meta["units"]["pose"] and "N·m" in meta["units"]["wrench"]
    assert meta["fields"]["next.pose"] == {"shape": [6], "dtype": "float32"}
    # Action noise: with epsilon > 0 some steps take random actions, so the same start differs.
    quiet = record_scripted(tmp_path / "quiet", 1, seed=0, epsilon=0.0, progress=False, **TASK)
    assert quiet[0].steps != results[0].steps or not torch.equal(
        read_demos(tmp_path / "quiet").steps["action"], read_demos(path).episode(0)["action"])


def test_intended_labels_keep_the_noisy_trajectory_and_store_the_experts_choice(tmp_path):
    noisy = dict(seed=0, epsilon=0.3, progress=False, **TASK)
    executed = record_scripted(tmp_path / "executed", 2, **noisy)
    intended = record_scripted(tmp_path / "intended", 2, label="intended", **noisy)
    a, b = read_demos(tmp_path / "executed").steps, read_demos(tmp_path / "intended").steps
    # the same episodes (same noise draws), the same commands and poses: only the labels differ
    assert [r.steps for r in executed] == [r.steps for r in intended]
    assert torch.equal(a["command"], b["command"]) and torch.equal(a["next", "pose"], b["next", "pose"])
    differ = (a["action"] != b["action"]).any(-1)
    assert 0 < int(differ.sum()) < 0.3 * a.batch_size[0]  # about 3/4 of the noisy steps
    assert (b["action"].sum(-1) == 1).all()
    # the intended label is the rule's choice: a noise-free expert on the same poses agrees
    expert = ScriptedExpert()
    for t in range(b.batch_size[0]):
        if b["is_init"][t]:
            expert.reset()
        assert expert.act_on_z(float(b["pose"][t, 2])) == int(b["action"][t].argmax())
    assert json.loads((tmp_path / "intended" / "meta.json").read_text())["recorder"]["label"] == "intended"
    with pytest.raises(DemoDataError, match=r"recorder.label.*'intended' labels, this recording's"):
        record_scripted(tmp_path / "intended", 3, **noisy)
    assert read_demos(tmp_path / "intended").n_episodes == 2
    with pytest.raises(ValueError, match=r"label='clean' is invalid"):
        record_scripted(tmp_path / "x", 1, label="clean", **noisy)


def test_offline_windowing_at_load_equals_what_the_env_computed_online(tmp_path):
    env = make_env(seed=3, window=5, eps=0.1, history=3, **TASK)
    store = DemoStore.create(tmp_path / "d", clearance_um=50.0, source="scripted")
    rollouts = []
    for seed in (1, 2):
        env.set_seed(seed)
        policy = ScriptedExpert(epsilon=0.2, seed=seed).as_module()
        rollout = env.rollout(3001, policy, break_when_any_done=True)
        rollouts.append(rollout)
        store.append(demo_steps(rollout))
    rb = load_demos(tmp_path / "d", env=env)
    data = rb[:]
    online = torch.cat(rollouts)
    assert len(rb) == online.shape[0]
    for key in ["observation", ("next", "observation"), "observation_raw", "action_history",
                ("next", "action_history")]:
        torch.testing.assert_close(data[key], online[key], msg=str(key))
    # Windows can change without recollecting: T = 8 gives [8, D] windows of the same data.
    other = load_demos(tmp_path / "d", env=env, window=8, eps=0.5, history=2)[:]
    assert other["observation"].shape == (online.shape[0], 8, 12)
    assert other["action_history"].shape == (online.shape[0], 2, 4)
    assert torch.equal(other["pose"], online["pose"])


def test_load_demos_is_a_read_only_replay_buffer_that_samples(dataset):
    rb = load_demos(dataset[0], clearance_um=50.0, batch_size=32)
    batch = rb.sample()
    assert batch["observation"].shape == (32, 16, 12) and batch["action"].shape == (32, 4)
    assert batch["action_history"].shape == (32, 4, 4)
    with pytest.raises(RuntimeError):
        rb.extend(batch)
    raw = load_demos(dataset[0], transform=False)[:]
    assert "observation" not in raw.keys() and raw["pose"].shape[-1] == 6


# --- atomic append under kill -------------------------------------------------------------
CHILD = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    import torch
    from peg_torchrl.data import store as S
    from peg_torchrl.data import read_demos

    mode, path, flag, repeat = sys.argv[1], sys.argv[2], Path(sys.argv[3]), int(sys.argv[4])

    def hang(*args, **kwargs):
        flag.write_text("ready")
        time.sleep(120)

    if mode == "before-commit":
        S._commit_file = hang
    elif mode == "after-commit":
        S._remove_tree = hang
    ep = read_demos(path).episode(0)
    big = torch.cat([ep] * repeat)
    n = big.shape[0]
    init = torch.zeros(n, 1, dtype=torch.bool); init[0] = True
    big["is_init"] = init
    for key in ("done", "terminated", "truncated"):
        big["next", key] = torch.zeros(n, 1, dtype=torch.bool)
    big["next", "terminated"][-1] = True
    big["next", "done"][-1] = True
    if mode == "mid-write":
        flag.write_text("ready")
    S.DemoStore(path).append(big, seed=99)
    print("appended")
""")


def _kill_during_append(path: Path, tmp_path: Path, mode: str, repeat: int = 1):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    flag = tmp_path / f"flag-{mode}"
    proc = subprocess.Popen([sys.executable, str(script), mode, str(path), str(flag), str(repeat)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not flag.exists():
        if proc.poll() is not None:
            pytest.fail(f"writer exited early: {proc.stderr.read()[-2000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("writer never reached the kill point")
        time.sleep(0.002)
    if mode == "mid-write":  # kill as soon as the new steps start to appear on disk
        while not any(p.name.startswith(".tmp-steps-") for p in path.iterdir()) and proc.poll() is None:
            if time.monotonic() > deadline:
                break
            time.sleep(0.0005)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    return proc


@pytest.mark.parametrize("mode", ["mid-write", "before-commit"])
def test_a_writer_killed_before_its_commit_leaves_the_dataset_as_it_was(copy, tmp_path, mode):
    before_meta = (copy / "meta.json").read_bytes()
    before = read_demos(copy).steps
    proc = _kill_during_append(copy, tmp_path, mode, repeat=1500 if mode == "mid-write" else 1)
    assert proc.returncode == -signal.SIGKILL
    assert (copy / "meta.json").read_bytes() == before_meta
    assert_same_steps(read_demos(copy).steps, before)
    leftover = ".tmp-steps-" if mode == "mid-write" else "steps-"
    assert any(p.name.startswith(leftover) and p.name != json.loads(before_meta)["steps_dir"]
               for p in copy.iterdir())
    # The next append cleans the leftovers and works.
    store = DemoStore(copy)
    store.append(read_demos(copy).episode(1), seed=7)
    names = sorted(p.name for p in copy.iterdir() if p.name != ".lock")
    assert names == ["meta.json", store.read_meta()["steps_dir"]]
    after = read_demos(copy)
    assert after.n_episodes == 4
    assert_same_steps(after.steps[: before.shape[0]], before)


def test_a_writer_killed_after_its_commit_leaves_the_new_dataset(copy, tmp_path):
    before = read_demos(copy).steps
    old_dir = json.loads((copy / "meta.json").read_text())["steps_dir"]
    _kill_during_append(copy, tmp_path, "after-commit")
    after = read_demos(copy)
    assert after.n_episodes == 4 and after.meta["episodes"][-1]["seed"] == 99
    assert_same_steps(after.steps[: before.shape[0]], before)
    assert (copy / old_dir).exists()  # the old steps, left behind, are not part of the dataset
    DemoStore(copy).append(read_demos(copy).episode(0))
    assert not (copy / old_dir).exists()


# --- bad input --------------------------------------------------------------------------
def _load_error(path, **kwargs) -> DemoDataError:
    with pytest.raises(DemoDataError) as info:
        load_demos(path, **kwargs)
    err = info.value
    assert err.__cause__ is None and err.__suppress_context__ in (True, False)
    last = traceback.extract_tb(info.tb)[-1].filename
    assert "peg_torchrl" in last and "tensordict" not in last, last
    return err


def _memmap(path: Path, dtype, shape):
    return np.memmap(path, dtype=dtype, mode="r+", shape=shape)


def test_missing_empty_and_foreign_directories(tmp_path):
    err = _load_error(tmp_path / "nowhere")
    assert "no such dataset directory" in str(err) and str(tmp_path / "nowhere") in str(err)
    (tmp_path / "empty").mkdir()
    assert "empty directory" in str(_load_error(tmp_path / "empty"))
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    err = _load_error(tmp_path / "other")
    assert "meta.json" in str(err) and "not a peg-torchrl dataset" in str(err)
    with pytest.raises(DemoDataError, match="refusing to write"):
        DemoStore.create(tmp_path / "other", clearance_um=6.0, source="scripted")
    DemoStore.create(tmp_path / "new", clearance_um=6.0, source="scripted")
    assert "holds no episode" in str(_load_error(tmp_path / "new"))


@pytest.mark.parametrize("damage, file, field, words", [
    ("truncate_memmap", "steps/pose.memmap", "pose", "truncated"),
    ("delete_memmap", "steps/next/reward.memmap", "next.reward", "missing"),
    ("truncate_meta", "meta.json", None, "not valid JSON"),
    ("newer_schema", "meta.json", "schema_version", "newer"),
    ("nan", "steps/next/pose.memmap", "next.pose", "non-finite"),
    ("wrong_shape", "steps/wrench.memmap", "wrench", "expected"),
    ("not_one_hot", "steps/action.memmap", "action", "not a one-hot"),
    ("lengths", "meta.json", "episodes[1]", "expected index 1"),
    ("missing_steps_dir", "steps", None, "missing"),
])
def test_each_damage_gets_one_clear_error_and_changes_nothing(dataset, copy, damage, file, field, words):
    meta = json.loads((copy / "meta.json").read_text())
    steps_dir = copy / meta["steps_dir"]
    n = meta["n_steps"]
    if damage == "truncate_memmap":
        with open(steps_dir / "pose.memmap", "r+b") as f:
            f.truncate(100)
    elif damage == "delete_memmap":
        (steps_dir / "next" / "reward.memmap").unlink()
    elif damage == "truncate_meta":
        text = (copy / "meta.json").read_text()
        (copy / "meta.json").write_text(text[: len(text) // 2])
    elif damage == "newer_schema":
        meta["schema_version"] = SCHEMA_VERSION + 1
        (copy / "meta.json").write_text(json.dumps(meta))
    elif damage == "nan":
        m = _memmap(steps_dir / "next" / "pose.memmap", np.float32, (n, 6))
        m[17, 2] = np.nan
        m.flush()
    elif damage == "wrong_shape":  # a [N, 5] wrench, consistently described by tensordict's meta
        td_meta = json.loads((steps_dir / "meta.json").read_text())
        td_meta["wrench"]["shape"] = [n, 5]
        (steps_dir / "meta.json").write_text(json.dumps(td_meta))
        with open(steps_dir / "wrench.memmap", "r+b") as f:
            f.truncate(n * 5 * 4)
    elif damage == "not_one_hot":
        m = _memmap(steps_dir / "action.memmap", np.int64, (n, 4))
        m[5] = [1, 1, 0, 0]
        m.flush()
    elif damage == "lengths":
        meta["episodes"][1]["start"] += 1
        (copy / "meta.json").write_text(json.dumps(meta))
    elif damage == "missing_steps_dir":
        shutil.rmtree(steps_dir)
    before = tree_digest(copy)
    where = str(copy / file.replace("steps", meta["steps_dir"], 1))
    if damage in ("nan", "not_one_hot"):  # a changed file: its checksum says so first
        err = _load_error(copy)
        assert err.file == where and err.field == field and "SHA-256" in err.problem, str(err)
    err = _load_error(copy, verify=False)  # the value checks, for a dataset read without checksums
    assert err.file == where and err.field == field and words in err.problem, str(err)
    assert where in str(err)
    # Nothing is modified by the failed load, nor by a failed append.
    with pytest.raises(DemoDataError):
        DemoStore(copy).append(read_demos(dataset[0]).episode(0))
    assert tree_digest(copy) == before


def _mtimes(path: Path) -> dict:
    return {str(p.relative_to(path)): p.stat().st_mtime_ns for p in sorted(path.rglob("*")) if p.is_file()}


def test_loading_only_reads_even_when_tensordicts_header_lies(dataset, copy):
    """tensordict's own ``meta.json`` in the steps dir declaring ``pose`` [N, 7]: loading
    maps the files read-only with the layout's shapes, so it neither grows ``pose.memmap``
    nor trusts the header; bytes and mtimes stay as they were."""
    meta = json.loads((copy / "meta.json").read_text())
    steps_dir = copy / meta["steps_dir"]
    td_meta = json.loads((steps_dir / "meta.json").read_text())
    td_meta["pose"]["shape"] = [meta["n_steps"], 7]
    (steps_dir / "meta.json").write_text(json.dumps(td_meta))
    before, stamps = tree_digest(copy), _mtimes(copy)
    assert_same_steps(read_demos(copy).steps, read_demos(dataset[0]).steps)
    load_demos(copy)
    with pytest.raises(DemoDataError):  # and a failed load reads only too
        with open(steps_dir / "depth.memmap", "r+b") as f:
            f.truncate(8)
        before, stamps = tree_digest(copy), _mtimes(copy)
        _ = read_demos(copy).steps
    assert tree_digest(copy) == before and _mtimes(copy) == stamps


@pytest.mark.parametrize("damage", ["mantissa_bit", "pose_times_2_64", "zeroed_commanded_wrench"])
def test_finite_corruption_is_found_by_the_checksums_and_never_topped_up(copy, tmp_path, damage):
    """Corruption that leaves finite values passes every value check; the per-file SHA-256
    recorded at append finds it, names the file and field, and a top-up refuses to start."""
    from peg_torchrl.collection import ensure_demos

    meta = json.loads((copy / "meta.json").read_text())
    assert set(meta["steps_sha256"]) == {".".join(k) if isinstance(k, tuple) else k for k in FIELDS}
    steps_dir, n = copy / meta["steps_dir"], meta["n_steps"]
    field, file = {"mantissa_bit": ("wrench", "wrench.memmap"), "pose_times_2_64": ("pose", "pose.memmap"),
                   "zeroed_commanded_wrench": ("commanded_wrench", "commanded_wrench.memmap")}[damage]
    m = _memmap(steps_dir / file, np.float32, (n, 6))
    if damage == "mantissa_bit":
        m.view(np.uint32)[7, 2] ^= 1 << 3
    elif damage == "pose_times_2_64":
        m[7, 0] *= np.float32(2.0**64)
    else:
        m[:] = 0.0
    m.flush()
    assert np.isfinite(np.asarray(m)).all()
    before = tree_digest(copy)
    err = _load_error(copy)
    assert err.file == str(steps_dir / file) and err.field == field and "SHA-256" in err.problem, str(err)
    with pytest.raises(DemoDataError, match="SHA-256"):
        ensure_demos(copy, len(meta["episodes"]) + 1, seed=0, progress=False, **TASK)
    assert tree_digest(copy) == before  # no top-up, no leftovers
    assert read_demos(copy, verify=False).n_episodes == len(meta["episodes"])  # the explicit opt-out


@pytest.mark.parametrize("edit, field, words", [
    (lambda m: m.update(task="a string"), "task", "expected a JSON object"),
    (lambda m: m["recorder"].update(settings=[]), "recorder.settings", "expected a JSON object"),
    (lambda m: m["episodes"][1].update(attempt=float("nan")), None, "not valid JSON"),
    (lambda m: m["episodes"][1].update(attempt=-2), "episodes[1].attempt", "expected an integer >= 0"),
    (lambda m: m["episodes"][0].update(insertion_time_s="fast"), "episodes[0].insertion_time_s", "a number"),
    (lambda m: m.update(extra=[[[[[[[[[[1]]]]]]]]]]), None, "nested deeper than 8 levels"),
])
def test_every_meta_field_is_checked_before_anything_is_read_or_appended(copy, edit, field, words):
    from peg_torchrl.collection import ensure_demos

    meta = json.loads((copy / "meta.json").read_text())
    edit(meta)
    (copy / "meta.json").write_text(json.dumps(meta))
    before = tree_digest(copy)
    err = _load_error(copy)
    assert err.field == field and words in err.problem, str(err)
    with pytest.raises(DemoDataError):  # the top-up refuses before appending anything
        ensure_demos(copy, len(meta["episodes"]) + 2, seed=0, progress=False, **TASK)
    assert tree_digest(copy) == before and not [p for p in copy.iterdir() if p.name.startswith(".tmp")]


def test_a_meta_nested_100000_deep_is_one_error_not_a_recursion(copy):
    text = (copy / "meta.json").read_text()
    (copy / "meta.json").write_text(text[:-1] + ', "deep": ' + "[" * 100_000 + "]" * 100_000 + "}")
    err = _load_error(copy)
    assert "nested too deeply" in err.problem or "nested deeper" in err.problem, str(err)


@pytest.mark.parametrize("edit, field, words", [
    (lambda s: s.set("pose", s["pose"][:, :5]), "pose", "shape"),
    (lambda s: s.set("action", s["action"].float()), "action", "dtype float32, expected int64"),
    (lambda s: s.exclude("command"), "command", "missing"),
    (lambda s: s.update({("next", k): torch.zeros_like(s["next", "done"]) for k in ("done", "terminated")}),
     "next.done", "last step"),
    (lambda s: s.set("wrench", s["wrench"].masked_fill(torch.rand_like(s["wrench"]) < 0.01, float("inf"))),
     "wrench", "non-finite"),
])
def test_a_bad_episode_is_refused_and_the_dataset_is_untouched(copy, edit, field, words):
    before = tree_digest(copy)
    episode = edit(read_demos(copy).episode(0).clone())
    with pytest.raises(DemoDataError) as info:
        DemoStore(copy).append(episode)
    assert info.value.field == field and words in str(info.value), str(info.value)
    assert "episode to append" in str(info.value)
    assert tree_digest(copy) == before


def test_clearance_and_rate_mismatch_against_the_env(copy):
    env = make_env(seed=0, clearance_um=6.0)
    err = _load_error(copy, env=env)
    assert err.field == "clearance_um" and "50 µm" in err.problem and "6 µm" in err.problem
    err = _load_error(copy, clearance_um=10.0)
    assert err.field == "clearance_um"
    with pytest.raises(DemoDataError, match="clearance_um"):
        DemoStore.create(copy, clearance_um=6.0, source="scripted")
    with pytest.raises(DemoDataError, match="source"):
        DemoStore.create(copy, clearance_um=50.0, source="teleop")


# --- ensure_demos -----------------------------------------------------------------------
def test_ensure_demos_records_when_missing_tops_up_and_never_overwrites(copy, tmp_path):
    target = tmp_path / "auto"
    assert ensure_demos(target, n_episodes=2, seed=0, progress=False, **TASK) == target
    assert read_demos(target).n_episodes == 2
    meta_before = (target / "meta.json").read_bytes()
    ensure_demos(target, n_episodes=2, progress=False, **TASK)
    assert (target / "meta.json").read_bytes() == meta_before  # complete: left alone
    ensure_demos(target, n_episodes=3, seed=0, progress=False, **TASK)  # an interrupted recording resumes
    demos = read_demos(target)
    assert demos.n_episodes == 3 and [e["attempt"] for e in demos.meta["episodes"]] == [0, 1, 2]
    assert_same_steps(demos.steps, read_demos(copy).steps)  # same as recording 3 at once
    with open(copy / json.loads((copy / "meta.json").read_text())["steps_dir"] / "pose.memmap", "r+b") as f:
        f.truncate(10)
    before = tree_digest(copy)
    with pytest.raises(DemoDataError, match="truncated"):
        ensure_demos(copy, n_episodes=3, progress=False, **TASK)
    assert tree_digest(copy) == before


def test_ensure_demos_from_two_processes_at_once_records_one_dataset(tmp_path):
    target = tmp_path / "shared"
    script = textwrap.dedent(f"""
        import sys
        from peg_torchrl.collection import ensure_demos
        from peg_torchrl.data import read_demos
        ensure_demos({str(target)!r}, n_episodes=2, seed=0, progress=False, **{TASK!r})
        print(read_demos({str(target)!r}).n_episodes)
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err[-2000:] for _, err in outs]
    assert [out.strip() for out, _ in outs] == ["2", "2"]
    demos = read_demos(target)
    assert demos.n_episodes == 2 and [e["attempt"] for e in demos.meta["episodes"]] == [0, 1]


def test_fields_cover_torchrl_layout():
    for key in ["pose", "wrench", "action", "episode", "done", "terminated", "truncated",
                ("next", "pose"), ("next", "reward"), ("next", "done")]:
        assert key in FIELDS
