"""Wall time from launching a command line with a typo to its exit: ``peg-train
algo.episdes=3`` and ``peg-eval n_episods=3`` each exit 2 with a one-line error, composed
against the schema snapshot before torch is imported. Each is launched ``--repeats`` times
(alternating), timed with ``time.perf_counter()`` around the whole subprocess; prints the
median, min and max, the exit codes and the first line of stderr, and exits 1 (writing no
figure) when a command did not exit 2.

    python benchmarks/cli_latency.py [--repeats 5]
    python benchmarks/cli_latency.py --figure cli_latency   # also docs/figures/cli_latency.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from peg_torchrl.provenance import describe, environment

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from figures import add_figure_argument, command_line, write  # noqa: E402

#: (console script, its arguments with the typo)
COMMANDS = (("peg-train", ["algo.episdes=3"]), ("peg-eval", ["n_episods=3"]))
EXPECTED_EXIT = 2


def time_command(exe: str, args: list[str]) -> tuple[float, int, str]:
    """(wall s, exit code, first line of stderr) of one launch of ``exe`` with ``args``."""
    t0 = time.perf_counter()
    done = subprocess.run([exe, *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    return wall, done.returncode, (done.stderr.splitlines() or [""])[0]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="launches of each command")
    add_figure_argument(parser)
    args = parser.parse_args(argv)
    bin_dir = Path(sys.executable).parent
    load_average = os.getloadavg()
    runs: dict[str, dict] = {f"{name} {' '.join(a)}": {"walls": [], "codes": [], "stderr": ""}
                             for name, a in COMMANDS}
    for _ in range(args.repeats):
        for name, a in COMMANDS:
            wall, code, first = time_command(str(bin_dir / name), a)
            r = runs[f"{name} {' '.join(a)}"]
            r["walls"].append(wall)
            r["codes"].append(code)
            r["stderr"] = r["stderr"] or first
    print(f"{args.repeats} launches of each, alternating; load average before: "
          f"{' / '.join(f'{x:.2f}' for x in load_average)} (1 / 5 / 15 min), {os.cpu_count()} CPUs")
    commands, ok = [], True
    for command, r in runs.items():
        median, lo, hi = statistics.median(r["walls"]), min(r["walls"]), max(r["walls"])
        good = all(code == EXPECTED_EXIT for code in r["codes"])
        ok &= good
        print(f"{command}: median {median:.2f} s (min {lo:.2f}, max {hi:.2f}); exit codes {r['codes']}"
              f"{'' if good else f' (expected {EXPECTED_EXIT})'}")
        print(f"  stderr: {r['stderr']}")
        commands.append({"command": command, "wall_s": r["walls"], "wall_s_median": median, "wall_s_min": lo,
                         "wall_s_max": hi, "exit_codes": r["codes"], "stderr_first_line": r["stderr"]})
    measured_in = environment(entries=[__file__, "peg_torchrl.cli"])  # it times the command lines
    print(f"measured in: {describe(measured_in)}")
    if not ok:
        print(f"a command did not exit {EXPECTED_EXIT}: no figure written", file=sys.stderr)
        return 1
    if args.figure:
        values = {"repeats": args.repeats, "load_average": list(load_average), "cpus": os.cpu_count(),
                  "expected_exit": EXPECTED_EXIT, "commands": commands}
        path = write(args.figure, values, command_line("cli_latency.py", argv), [measured_in])
        print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
