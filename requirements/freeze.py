"""Write the lock file of the environment the figures are measured in: every installed
distribution pinned (``pip freeze``), the project itself left out, local version labels
dropped (``torch==2.13.0``, not ``2.13.0+cpu``: the same release from PyTorch's CPU or CUDA
wheels satisfies it), with a header naming the Python and the platform it was frozen on.

    python requirements/freeze.py > requirements/figures.txt

Install with it as constraints (``pip install -c requirements/figures.txt -e '.[test]'``):
pip then takes exactly these versions of everything it installs.
"""

from __future__ import annotations

import platform
import re
import subprocess
import sys


def frozen() -> list[str]:
    out = subprocess.run([sys.executable, "-m", "pip", "freeze", "--exclude-editable", "--all"],
                         capture_output=True, text=True, check=True).stdout
    lines = []
    for line in out.splitlines():
        line = line.strip()
        if not line or line.startswith("#") or " @ " in line or "==" not in line:
            continue  # editable installs, direct references: not pinnable from an index
        name, version = line.split("==", 1)
        if name.lower().replace("_", "-") in ("peg-torchrl", "pip", "setuptools", "wheel"):
            continue
        lines.append(f"{name}=={re.sub(r'[+].*$', '', version)}")
    return sorted(lines, key=str.lower)


def main() -> None:
    print(f"# The environment every figure in docs/ and the README is measured in: Python "
          f"{platform.python_version()} on {platform.system()} {platform.machine()}.\n"
          "# Written by `python requirements/freeze.py > requirements/figures.txt`; install with\n"
          "# `pip install torch==2.13.0 && pip install -c requirements/figures.txt -e '.[test]'`.")
    print("\n".join(frozen()))


if __name__ == "__main__":
    main()
