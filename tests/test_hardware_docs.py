"""docs/hardware.md and docs/protocol.md match the code: the python example runs against the
emulator, every command line composes, the golden packets are the encoder's bytes."""

import re
import shlex
import socket
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_module

from peg_torchrl.conf_schema import register
from peg_torchrl.emulator import parse_args
from peg_torchrl.robot.protocol import (
    Command,
    ControllerState,
    Mode,
    State,
    Status,
    decode,
    encode_command,
    encode_state,
)

register()
ROOT = Path(__file__).resolve().parents[1]
HARDWARE = (ROOT / "docs" / "hardware.md").read_text()
PROTOCOL = (ROOT / "docs" / "protocol.md").read_text()
CONFIGS = {"peg-eval": "eval", "peg-collect": "collect", "peg-train": "config"}


def blocks(text, lang):
    """The fenced code blocks of ``text`` whose info string is ``lang`` ("" for plain ones),
    fence by fence (a regex over the whole text would pair one block's closing fence with
    the next one's opening)."""
    out, current, current_lang = [], None, None
    for line in text.splitlines(keepends=True):
        if line.startswith("```"):
            if current is None:
                current, current_lang = [], line[3:].strip()
            else:
                if current_lang == lang:
                    out.append("".join(current))
                current = None
        elif current is not None:
            current.append(line)
    return out


def command_lines(text):
    for block in blocks(text, "bash"):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("#")[0].strip().rstrip("&").strip()
            if line.split(" ")[0] in (*CONFIGS, "peg-robot-emulator"):
                yield shlex.split(line)


LOOSE_LINK = {"realtime": False, "watchdog_periods": 100, "reply_timeout_s": 0.5}


def test_python_example_runs_against_the_emulator():
    torch.set_num_threads(1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    (code,) = blocks(HARDWARE, "python")
    # Lock-step with loose watchdogs: the example's real-time run is what a loaded 2-core
    # machine cannot promise (real time is tested in test_hardware_env/test_hardware_link).
    code = code.replace("RobotEmulator(task)",
                        f"RobotEmulator(task, EmulatorConfig(port={port}, watchdog_periods=100))")
    assert code.count("port=10040, task=task)") == 1, code
    code = code.replace("port=10040, task=task)", f"port={port}, task=task, link={LOOSE_LINK!r})")
    namespace = {}
    exec(compile("from peg_torchrl.emulator import EmulatorConfig\n" + code,
                 "hardware.md example", "exec"), namespace)
    td = namespace["td"]
    assert bool(td["next", "done"][-1]) and td.shape[0] < 300


def test_command_lines_compose():
    readme = (ROOT / "README.md").read_text()
    lines = list(command_lines(HARDWARE)) + list(command_lines(readme.split("## On the robot")[1]))
    assert sum(line[0] == "peg-robot-emulator" for line in lines) >= 3 and len(lines) >= 8
    for argv in lines:
        if argv[0] == "peg-robot-emulator":
            parse_args(argv[1:])
            continue
        with initialize_config_module(config_module="peg_torchrl.conf", version_base="1.3"):
            cfg = compose(config_name=CONFIGS[argv[0]], overrides=argv[1:])
        assert cfg.env.host == "127.0.0.1" and cfg.env.port == 10040


def _hex_blocks():
    """The plain code blocks of protocol.md as hex strings (``#`` starts a comment)."""
    out = []
    for block in blocks(PROTOCOL, ""):
        out.append("".join("".join(line.split("#")[0].split()) for line in block.splitlines()))
    return out


def test_protocol_golden_packets_are_the_encoders_bytes():
    run = Command(seq=7, mode=Mode.RUN, wrench=(0.5, -0.25, -10.0, 0.01, -0.02, 0.0), t_send_ns=123456789)
    state = State(seq=9, echo_seq=7, state=ControllerState.RUNNING, status=Status.LIMIT_HIT,
                  pose=(0.1, -0.2, 0.5, 1.0, -2.0, 0.0), wrench=(0.0, 0.0, 10.0, 0.0, 0.0, 0.0),
                  applied_wrench=run.wrench, period_us=10000, time_ns=20_000_000, t_send_ns=5,
                  t_echo_ns=123456789, penetration_um=1.5)
    hexes = [h for h in _hex_blocks() if re.fullmatch("[0-9a-f]+", h)]
    packets = [h for h in hexes if len(h) >= 2 * 28]
    assert len(packets) == 2
    assert encode_command(run).hex() in packets and encode_state(state).hex() in packets
    for h in packets:
        decode(bytes.fromhex(h))
    # the authenticated RUN: its tag and CRC (bytes 128..147), key 00 01 .. 1f, session 0x01020304
    assert encode_command(run, bytes(range(32)), 0x01020304)[128:].hex() in hexes


@pytest.mark.parametrize("size", ["132", "212"])
def test_protocol_doc_states_the_sizes(size):
    assert f"{size} bytes" in PROTOCOL
