"""Where a figure was measured (peg_torchrl.provenance): versions, commit, code digest, CPU."""

import shutil
from pathlib import Path

from peg_torchrl.provenance import (
    FIGURE_KEYS,
    PACKAGES,
    changed_code,
    code_digest,
    code_files,
    cpu_model,
    environment,
    float_platform,
    git_state,
    legacy_code_digest,
    lock_differences,
    lock_versions,
    torch_platform,
)

ROOT = Path(__file__).resolve().parents[1]


def test_the_environment_names_versions_commit_code_and_machine():
    env = environment()
    for key in ("python", *PACKAGES, "commit", "dirty", "code", "code_files", "floats", "cpu", "cores",
                "threads"):
        assert key in env, key
    assert env["torch"] != "missing" and len(env["code"]) == 16 and env["cores"] >= 1
    assert env["floats"] == float_platform() and env["floats"].startswith(torch_platform())
    assert set(FIGURE_KEYS) >= {"floats", "threads", "code"} and "cpu" not in FIGURE_KEYS


def test_the_float_platform_names_the_kernels_not_the_marketing_name(monkeypatch):
    """Made-up /proc/cpuinfo lines, whatever this machine is: another marketing name with the
    same vendor and kernels gives the same key, and other kernels under one name another."""
    import torch

    from peg_torchrl import provenance

    def cpu(name: str, vendor: str = "GenuineIntel"):
        fields = {"model name": name, "vendor_id": vendor}
        monkeypatch.setattr(provenance, "_cpuinfo", lambda field: fields.get(field))

    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: "AVX512")
    cpu("Intel(R) Xeon(R) Gold 6338")
    first = float_platform()
    assert "GenuineIntel, torch AVX512" in first and "Xeon" not in first
    cpu("Intel(R) Xeon(R) Processor")
    assert cpu_model() == "Intel(R) Xeon(R) Processor" and float_platform() == first
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: "AVX2")
    assert float_platform() != first and "torch AVX2" in float_platform()
    cpu("Intel(R) Xeon(R) Processor", vendor="AuthenticAMD")
    assert "AuthenticAMD, torch AVX2" in float_platform()


def _copy(tmp_path):
    for part in ("peg_torchrl", "conf", "benchmarks"):
        shutil.copytree(ROOT / part, tmp_path / part, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


def test_the_code_digest_follows_the_code_that_runs_not_the_docs(tmp_path):
    tree = _copy(tmp_path)
    before = code_digest(tree)
    assert before == code_digest(ROOT)  # the same files, the same digest
    (tree / "README.md").write_text("docs change")
    assert code_digest(tree) == before
    cli = tree / "peg_torchrl" / "cli.py"  # the command lines do not move a simulated figure
    cli.write_text(cli.read_text() + "\n# one line more\n")
    assert code_digest(tree) == before
    assert code_digest(tree, entries=["peg_torchrl.cli"]) != code_digest(ROOT, entries=["peg_torchrl.cli"])
    trainer = tree / "peg_torchrl" / "trainers" / "gail.py"
    trainer.write_text(trainer.read_text() + "\n# one line more\n")
    assert code_digest(tree) != before


def test_a_benchmark_is_keyed_on_itself_and_what_it_imports(tmp_path):
    tree = _copy(tmp_path)
    script = tree / "benchmarks" / "sample_efficiency.py"
    files = {p.relative_to(tree).as_posix() for p in code_files([script], tree)}
    # its own helpers (per_start), the trainers it imports inside functions, the configs
    assert {"benchmarks/sample_efficiency.py", "benchmarks/per_start.py", "peg_torchrl/trainers/run.py",
            "peg_torchrl/trainers/gail.py", "conf/config.yaml"} <= files
    assert "peg_torchrl/cli.py" not in files and "benchmarks/link.py" not in files
    before = code_digest(tree, entries=[script])
    helper = tree / "benchmarks" / "per_start.py"
    helper.write_text(helper.read_text() + "\n# one line more\n")
    assert code_digest(tree, entries=[script]) != before


def test_a_moved_file_is_the_same_code_an_edited_one_is_not(tmp_path):
    tree = _copy(tmp_path)
    env = environment(tree)
    assert changed_code(env, tree) is None
    (tree / "peg_torchrl" / "bounds.py").rename(tree / "peg_torchrl" / "limits_moved.py")
    assert changed_code(env, tree) is None  # contents, not paths
    reward = tree / "peg_torchrl" / "objectives" / "reward.py"
    reward.write_text(reward.read_text() + "\n# one line more\n")
    assert changed_code(env, tree) == f"1 of the {len(env['code_files'])} files it ran have changed since"


def test_a_record_from_before_the_file_list_is_checked_by_its_old_digest(tmp_path):
    tree = _copy(tmp_path)
    old = {"code": legacy_code_digest(tree), "commit": "0" * 40}
    assert changed_code(old, tree) is None
    reward = tree / "peg_torchrl" / "objectives" / "reward.py"
    reward.write_text(reward.read_text() + "\n# one line more\n")
    assert "this tree:" in changed_code(old, tree)


def test_the_lock_differences_name_each_release_off_the_lock(monkeypatch):
    from peg_torchrl import provenance

    real = provenance._version
    pins = lock_versions()
    locked = {**pins, "torch": pins["torch"] + "+cpu"}  # a local label is the same release
    monkeypatch.setattr(provenance, "_version", lambda name: locked.get(name, real(name)))
    assert lock_differences() == []
    monkeypatch.setattr(provenance, "_version", lambda name: "9.9.9" if name == "mujoco" else locked[name])
    assert lock_differences() == [f"mujoco 9.9.9 (lock: {pins['mujoco']})"]


def test_outside_a_checkout_the_commit_is_unknown(tmp_path):
    assert git_state(tmp_path) == {"commit": None, "dirty": None}
