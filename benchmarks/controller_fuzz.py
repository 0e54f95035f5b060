"""The C controller's packet parser and receive path under 10^7 fuzz inputs (or --inputs N),
built with AddressSanitizer and UndefinedBehaviorSanitizer (controller/tests/fuzz_parser.c):
no crash, no sanitizer report, no state change from an invalid packet, the reference wrench
always finite and within the limits. Prints the inputs run, the seed and the wall time.

    python benchmarks/controller_fuzz.py                 # 10^7 inputs
    python benchmarks/controller_fuzz.py --inputs 1000000 --seed 3
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CONTROLLER = Path(__file__).resolve().parents[1] / "controller"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--inputs", type=int, default=10_000_000)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as build:
        subprocess.run(["make", "-s", "-C", str(CONTROLLER), f"BUILD={build}", f"{build}/fuzz"], check=True)
        t = time.monotonic()
        run = subprocess.run([f"{build}/fuzz", str(args.inputs), str(args.seed)], capture_output=True,
                             text=True)
        wall = time.monotonic() - t
    print(run.stdout.strip() or run.stderr.strip()[-2000:])
    print(f"fuzz: {args.inputs} inputs (seed {args.seed}) under ASan+UBSan in {wall:.1f} s "
          f"({args.inputs / wall:,.0f} inputs/s); exit code {run.returncode}", flush=True)
    return run.returncode


if __name__ == "__main__":
    sys.exit(main())
