"""The C controller (controller/): its portable core builds with -Werror and its unit tests
and a bounded fuzz run pass under AddressSanitizer and UndefinedBehaviorSanitizer; the
golden packets it checks are the Python protocol's own."""

import shutil
import subprocess
from pathlib import Path

import pytest

from peg_torchrl.robot.protocol import (
    Command,
    ControllerState,
    Mode,
    State,
    Status,
    encode_command,
    encode_state,
)

CONTROLLER = Path(__file__).resolve().parents[1] / "controller"
GOLDEN = CONTROLLER / "tests" / "golden_packets.txt"


def golden() -> dict:
    out = {}
    for line in GOLDEN.read_text().splitlines():
        if line and not line.startswith("#"):
            name, hex_bytes = line.split()
            out[name] = bytes.fromhex(hex_bytes)
    return out


def test_the_golden_packets_the_c_tests_read_are_the_python_encodings():
    run = Command(seq=7, mode=Mode.RUN, wrench=(0.5, -0.25, -10.0, 0.01, -0.02, 0.0), t_send_ns=123456789)
    state = State(seq=9, echo_seq=7, state=ControllerState.RUNNING, status=Status.LIMIT_HIT,
                  pose=(0.1, -0.2, 0.5, 1.0, -2.0, 0.0), wrench=(0.0, 0.0, 10.0, 0.0, 0.0, 0.0),
                  applied_wrench=(0.5, -0.25, -10.0, 0.01, -0.02, 0.0), period_us=10000, time_ns=20_000_000,
                  t_send_ns=5, t_echo_ns=123456789, penetration_um=1.5)
    g = golden()
    assert g["run"] == encode_command(run)
    assert g["state"] == encode_state(state)
    assert g["run_auth"] == encode_command(run, bytes(range(32)), 0x01020304)


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                    reason="no C toolchain (.ci/run installs gcc and make)")
def test_the_c_core_builds_with_werror_and_passes_its_tests_under_sanitizers(tmp_path):
    result = subprocess.run(["make", "-C", str(CONTROLLER), f"BUILD={tmp_path}", "test",
                             "FUZZ_INPUTS=100000"], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "0 failed" in result.stdout and "100000 inputs, no failure" in result.stdout
