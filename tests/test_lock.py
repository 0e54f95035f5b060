"""The two installs: pyproject.toml's compatible ranges for the library, the lock file
(requirements/figures.txt) for the environment the figures are measured in, and CI running
the README's test command in the locked environment."""

import os
import re
from importlib import metadata
from pathlib import Path

import pytest

from peg_torchrl.provenance import lock_versions

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements" / "figures.txt"


def test_the_lock_pins_every_package_the_figures_depend_on():
    pins = lock_versions()
    for name in ("torch", "numpy", "torchrl", "tensordict", "mujoco", "dm-control", "hydra-core",
                 "omegaconf"):
        assert name in pins, name
    assert pins["mujoco"].startswith("4.0.") and pins["dm-control"] == "1.0.52"
    assert all("+" not in v for v in pins.values()), "local version labels (+cpu) are dropped"


def test_the_ranges_admit_newer_simulator_releases():
    text = (ROOT / "pyproject.toml").read_text()
    mujoco = re.search(r'"mujoco([^"]*)"', text).group(1)
    dm_control = re.search(r'"dm-control([^"]*)"', text).group(1)
    assert "<5" in mujoco and "<4.1" not in mujoco, mujoco
    assert "<1.1" in dm_control and "<1.0.53" not in dm_control, dm_control


def test_ci_runs_the_readme_test_command_in_the_locked_environment():
    readme, ci = (ROOT / "README.md").read_text(), (ROOT / ".ci" / "run").read_text()
    command = next(line for line in readme.splitlines()
                   if "python -m pytest -q" in line and "pip install" in line)
    assert "pip install torch==2.13.0" in command and "-c requirements/figures.txt -e '.[test]'" in command
    assert "pip install --quiet -c requirements/figures.txt -e '.[test]'" in ci
    assert "\npython -m pytest -q\n" in ci and "-m smoke" in ci


@pytest.mark.skipif(os.environ.get("CI") != "true", reason="CI installs with the lock; a local venv may not")
def test_ci_tests_in_the_locked_environment():
    differ = []
    for name, version in lock_versions().items():
        try:
            installed = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue  # an extra's package that this install did not ask for
        if installed.split("+")[0] != version:
            differ.append(f"{name} {installed} (lock: {version})")
    assert not differ, differ
