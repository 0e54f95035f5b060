"""Where a figure was measured (peg_torchrl.provenance): versions, commit, code digest, CPU."""

import shutil
from pathlib import Path

from peg_torchrl.provenance import PACKAGES, code_digest, environment, git_state

ROOT = Path(__file__).resolve().parents[1]


def test_the_environment_names_versions_commit_code_and_machine():
    env = environment()
    for key in ("python", *PACKAGES, "commit", "dirty", "code", "cpu", "cores"):
        assert key in env, key
    assert env["torch"] != "missing" and len(env["code"]) == 16 and env["cores"] >= 1


def test_the_code_digest_follows_the_package_and_configs_not_the_docs(tmp_path):
    for part in ("peg_torchrl", "conf"):
        shutil.copytree(ROOT / part, tmp_path / part, ignore=shutil.ignore_patterns("__pycache__"))
    before = code_digest(tmp_path)
    assert before == code_digest(ROOT)  # the same files, the same digest
    (tmp_path / "README.md").write_text("docs change")
    assert code_digest(tmp_path) == before
    cli = tmp_path / "peg_torchrl" / "cli.py"  # the command lines do not move a figure
    cli.write_text(cli.read_text() + "\n# one line more\n")
    assert code_digest(tmp_path) == before
    trainer = tmp_path / "peg_torchrl" / "trainers" / "gail.py"
    trainer.write_text(trainer.read_text() + "\n# one line more\n")
    assert code_digest(tmp_path) != before


def test_outside_a_checkout_the_commit_is_unknown(tmp_path):
    assert git_state(tmp_path) == {"commit": None, "dirty": None}
