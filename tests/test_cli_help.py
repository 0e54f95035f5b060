"""``--help`` of every command says what it does, lists the groups it takes with every
choice (and no internal schema), useful settings, examples and its guide."""

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

CONF = Path(__file__).resolve().parents[1] / "conf"
COMMANDS = {"peg-train": ("train_main", "config"), "peg-eval": ("eval_main", "eval"),
            "peg-collect": ("collect_main", "collect")}


def groups_of(config_name):
    """The config groups a primary config selects from (and, for peg-train, its presets and launchers)."""
    defaults = yaml.safe_load((CONF / f"{config_name}.yaml").read_text())["defaults"]
    groups = [next(iter(d)).split(" ")[-1] for d in defaults if isinstance(d, dict)]
    groups = [g for g in groups if not g.startswith(("hydra/", "experiment_algo"))]
    if config_name == "config":
        groups.append("hydra/launcher")
    return groups


def help_text(prog):
    entry, _ = COMMANDS[prog]
    out = subprocess.run([sys.executable, "-c", f"from peg_torchrl.cli import {entry}; {entry}()", "--help"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and not out.stderr.strip(), out.stderr
    return out.stdout


@pytest.mark.parametrize("prog", sorted(COMMANDS))
def test_help_lists_its_groups_with_every_choice_and_no_internals(prog):
    text = help_text(prog)
    assert text.startswith(f"{prog}: ")
    for group in groups_of(COMMANDS[prog][1]):
        choices = sorted(p.stem for p in (CONF / group).glob("*.yaml"))
        assert choices, group
        line = re.search(rf"^\s+{re.escape(group)}=(\S+)", text, flags=re.M)
        assert line, f"{prog} --help does not list the group {group}"
        assert sorted(line.group(1).split("|")) == choices, (group, line.group(1))
    assert "_schema" not in text and "powered by Hydra" not in text
    assert "Examples:" in text and "Useful settings" in text and re.search(r"docs/\w+\.md", text)
    if prog != "peg-train":  # peg-train's groups are not peg-eval's / peg-collect's
        assert "algo=" not in text.split("Useful settings")[0] and "experiment=" not in text


@pytest.mark.parametrize("prog", ["peg-eval"])  # Hydra's own --help takes seconds: one command
def test_the_quick_help_is_what_hydra_prints(prog):
    """``--help`` alone skips Hydra's listing of every group; it prints the same template."""
    entry, _ = COMMANDS[prog]
    app = {"train_main": "_train_app", "eval_main": "_eval_app", "collect_main": "_collect_app"}[entry]
    out = subprocess.run([sys.executable, "-c", f"from peg_torchrl.cli import {app}; {app}()", "--help"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == help_text(prog).strip()


@pytest.mark.parametrize("prog", sorted(COMMANDS))
def test_the_settings_and_examples_in_help_compose(prog, tmp_path):
    """Each ``KEY=VALUE`` the help names is a setting of the command (checked without running it)."""
    from hydra import compose, initialize_config_module

    from peg_torchrl import config_checks
    from peg_torchrl.conf_schema import register

    register()
    text = help_text(prog)
    settings = text.split("Useful settings")[1].split("Examples:")[0]
    pairs = re.findall(r"^\s+((?:[a-z_./]+=\S+\s+)+)", settings, flags=re.M)
    overrides = [o for chunk in pairs for o in chunk.split()
                 if "=" in o and "PATH" not in o and "DIR" not in o]
    assert len(overrides) >= 5
    check = {"peg-train": config_checks.check_train, "peg-eval": config_checks.check_eval,
             "peg-collect": config_checks.check_collect}[prog]
    with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
        for override in overrides:
            if override.startswith("resume="):
                continue
            cfg = compose(config_name=COMMANDS[prog][1], overrides=[override])
            config_checks.fold_clearance(cfg)
            if not override.startswith("plot=") and not override.startswith("demos.path"):
                check(cfg)


def test_peg_report_help_has_examples_and_the_guide():
    out = subprocess.run([sys.executable, "-c", "from peg_torchrl.cli import report_main; report_main()",
                          "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "examples:" in out.stdout and "docs/evaluation.md" in out.stdout
