"""Every example in docs/evaluation.md runs: its python blocks are executed in order in one
namespace; each peg-eval and peg-train command line composes (launcher and sweeper
presets included, where their plugin is installed)."""

import importlib.util
import re
import shlex
from pathlib import Path

import torch
from hydra import compose, initialize_config_module

from peg_torchrl.conf_schema import register

register()
DOC = Path(__file__).resolve().parents[1] / "docs" / "evaluation.md"


def blocks(lang):
    return re.findall(rf"```{lang}\n(.*?)```", DOC.read_text(), flags=re.S)


def test_python_examples_run(tmp_path, monkeypatch, capsys):
    torch.set_num_threads(1)
    monkeypatch.chdir(tmp_path)
    code = blocks("python")
    assert len(code) >= 2
    namespace = {"WORKDIR": str(tmp_path)}
    for block in code:
        exec(compile(block, "docs/evaluation.md example", "exec"), namespace)
    assert (tmp_path / "fig7.png").stat().st_size > 0
    assert "success" in capsys.readouterr().out


def test_command_lines_compose():
    lines = [line.split("  #")[0].strip() for block in blocks("bash") for line in block.splitlines()]
    commands = [line for line in lines if line.startswith(("peg-eval", "peg-train"))]
    assert sum(c.startswith("peg-eval") for c in commands) >= 8
    assert sum(c.startswith("peg-train") for c in commands) >= 5
    optuna = importlib.util.find_spec("hydra_plugins.hydra_optuna_sweeper") is not None
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        for command in commands:
            if "optuna" in command and not optuna:
                continue  # the optional extra is not installed here
            name = "eval" if command.startswith("peg-eval") else "config"
            args = [a for a in shlex.split(command)[1:] if a != "-m"]
            args = [a.split(",")[0] if not a.startswith(("hydra", "env.obs_keys")) else a for a in args]
            compose(config_name=name, overrides=args, return_hydra_config=True)
