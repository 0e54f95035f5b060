"""The far ends of the real-time tests, each in its own process, as on the robot: a thread
in the test process would share the interpreter lock with the PC's 100 Hz loop that the
test times, and a late reply would be the test's own doing.

- :func:`emulator_process`: ``peg-robot-emulator`` (its stderr log says when its watchdog
  tripped and after how long).
- :func:`fake_controller_process`: answers every command with a RUNNING state, at once or
  late in the period, or falls silent after a number of answers.
- :func:`proxy_process`: a :class:`~peg_torchrl.robot.FaultProxy` that cuts and restores
  the link on command (``cut()`` returns the proxy's ``time.monotonic_ns()`` of the cut:
  CLOCK_MONOTONIC is one clock for every process of the machine).
"""

from __future__ import annotations

import ast
import contextlib
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent

_FAKE_CONTROLLER = """
import socket, sys, time
from peg_torchrl.robot.protocol import (ControllerState, Mode, PacketError, PacketType, State, decode,
                                       encode_state)
delay_s, silent_after = float(sys.argv[1]), int(sys.argv[2])
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
print("port", sock.getsockname()[1], flush=True)
seq = 0
while True:
    data, addr = sock.recvfrom(4096)
    received = time.monotonic()
    try:
        cmd = decode(data, expect=PacketType.COMMAND)
    except PacketError:
        continue
    if cmd.mode == Mode.SAFE_STOP:
        print("safe_stop", time.monotonic_ns(), flush=True)
    if silent_after and seq >= silent_after:
        continue  # gone silent: reads, never answers
    seq += 1
    while time.monotonic() - received < delay_s:  # answer late in the period, as the spec allows
        pass
    sock.sendto(encode_state(State(seq=seq, echo_seq=cmd.seq, state=ControllerState.RUNNING,
                                   pose=(0.0, 0.0, float(cmd.seq), 0, 0, 0), period_us=10_000,
                                   t_echo_ns=cmd.t_send_ns)), addr)
"""

_PROXY = """
import sys
from peg_torchrl.robot import FaultProxy
with FaultProxy(("127.0.0.1", int(sys.argv[1]))) as proxy:
    print("port", proxy.address[1], flush=True)
    for line in sys.stdin:
        if line.strip() == "cut":
            proxy.cut()
            print(proxy.cut_at_ns, flush=True)
        elif line.strip() == "restore":
            proxy.restore()
            print("restored", flush=True)
"""


class Peer:
    """A peer process: its UDP ``port``, a line of commands in and a line out."""

    def __init__(self, proc: subprocess.Popen, port: int):
        self.proc, self.port = proc, port

    def command(self, line: str, timeout_s: float = 10.0) -> str:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return _readline(self.proc, timeout_s)


def _readline(proc: subprocess.Popen, timeout_s: float) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    if not ready:
        raise AssertionError(f"no answer from {proc.args[:3]} within {timeout_s} s")
    return proc.stdout.readline()


@contextlib.contextmanager
def _peer(args: list[str], ready: re.Pattern, timeout_s: float = 60.0):
    proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "MUJOCO_GL": "egl"})
    peer = None
    try:
        deadline = time.monotonic() + timeout_s
        while peer is None and time.monotonic() < deadline:
            line = _readline(proc, max(0.1, deadline - time.monotonic()))
            match = ready.search(line)
            if match:
                peer = Peer(proc, int(match.group(1)))
            elif not line and proc.poll() is not None:
                break
        if peer is None:
            proc.kill()
            raise AssertionError(f"{args[:3]} did not start: {proc.stderr.read()[-2000:]}")
        yield peer
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            out, err = proc.communicate(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        if peer is not None:
            peer.returncode, peer.stdout, peer.stderr = proc.returncode, out, err


def emulator_process(*overrides: str):
    """``peg-robot-emulator port=0 ...`` (log level WARNING); after the ``with``, the peer
    has ``returncode``, ``stdout`` (its counters) and ``stderr`` (its warnings)."""
    return _peer([str(BIN / "peg-robot-emulator"), "port=0", "log_level=WARNING", *overrides],
                 re.compile(r"listening on 127\.0\.0\.1:(\d+)"))


_MODELS: dict = {}


def compiled_controller_process(task, config, *extra: str):
    """The compiled controller's binary itself (what ``peg-robot-emulator backend=c`` runs,
    without the Python process around it) for ``task`` and the EmulatorConfig ``config``,
    with ``extra`` arguments (``--counts-per-n 0``); built once, each task's model written
    once per test session. After the ``with``, ``stdout`` holds its counters."""
    import tempfile

    from peg_torchrl import compiled_controller

    key = repr(task)
    if key not in _MODELS:
        binary = compiled_controller.build("c")
        path = Path(tempfile.mkdtemp(prefix="peg-test-model-")) / "task.mjb"
        _MODELS[key] = binary, compiled_controller.write_model(task, path)
    binary, model = _MODELS[key]
    args = compiled_controller.command(binary, model, task, config)
    return _peer([*args, *extra], re.compile(r"listening on 127\.0\.0\.1:(\d+)"))


def fake_controller_process(delay_s: float = 0.0, silent_after: int = 0):
    """Answers every command with a RUNNING state, ``delay_s`` after it arrived; with
    ``silent_after``, it answers that many and then none (it prints ``safe_stop <ns>`` for
    each SAFE_STOP it receives, answered or not)."""
    return _peer([sys.executable, "-c", _FAKE_CONTROLLER, str(delay_s), str(silent_after)],
                 re.compile(r"^port (\d+)"))


def proxy_process(upstream_port: int):
    return _peer([sys.executable, "-c", _PROXY, str(upstream_port)], re.compile(r"^port (\d+)"))


def counters(emulator_stdout: str) -> dict:
    """The counters the emulator prints when it stops (commands received, watchdog trips...)."""
    match = re.search(r"stopped; counters (\{.*?\});", emulator_stdout)
    if match is None:
        raise AssertionError(f"no counters in the emulator's output: {emulator_stdout[-2000:]!r}")
    return ast.literal_eval(match.group(1))


def watchdog_trips_ms(emulator_stderr: str) -> list[float]:
    """The emulator's watchdog trips: ms since the last command at each trip (its log)."""
    return [float(m) for m in re.findall(r"watchdog: no command for ([0-9.]+) ms", emulator_stderr)]
