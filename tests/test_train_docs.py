"""Every example in docs/training.md and docs/reuse.md runs: the python blocks of each file
are executed in order in one namespace; each peg-train command line composes."""

import re
import shlex
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_module

from peg_torchrl.conf_schema import register

register()
DOCS = Path(__file__).resolve().parents[1] / "docs"
FILES = ["training.md", "reuse.md"]


def blocks(name, lang):
    return re.findall(rf"```{lang}\n(.*?)```", (DOCS / name).read_text(), flags=re.S)


@pytest.mark.parametrize("name", FILES)
def test_python_examples_run(name, tmp_path, monkeypatch):
    torch.set_num_threads(1)
    monkeypatch.chdir(tmp_path)
    code = blocks(name, "python")
    assert code, f"{name} has no python example"
    namespace = {"WORKDIR": str(tmp_path)}
    for block in code:
        exec(compile(block, f"{name} example", "exec"), namespace)


def test_peg_train_command_lines_compose():
    commands = [line.split("#")[0].strip() for name in FILES for block in blocks(name, "bash")
                for line in block.splitlines() if line.startswith("peg-train")]
    assert len(commands) >= 8
    for command in commands:
        args = [a for a in shlex.split(command)[1:] if a != "-m" and not a.startswith("hydra.")]
        args = [a.split(",")[0] if a.startswith("seed=") else a for a in args]  # one job of a sweep
        with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
            compose(config_name="config", overrides=args)
