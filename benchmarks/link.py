"""Benchmark of the hardware link over loopback against ``peg-robot-emulator`` (a separate
process), in real time (100 Hz, the 30 ms watchdog):

1. round trip: HOLD commands (the link alone: no physics on the controller side) and RUN
   commands (the controller simulates one 10 ms period, 40 substeps, before it replies):
   p50/p99/max, and the achieved loop rate and send jitter of the RUN loop;
2. under 0, 5, 20 and 50 % loss (each packet dropped with that probability, both
   directions, by :class:`~peg_torchrl.robot.proxy.FaultProxy`): episodes of the
   scripted expert completed, safe-stops, the largest commanded downward force (as sent,
   and as the controller reports applying it) against the safety limit;
3. link cut: time from the cut to the PC's safe-stop, over random cut times;
4. 10^4 random or truncated packets to each end during an episode: no crash, every one
   dropped and counted;
5. after an idle gap (``--idle-gaps``): the first round trip; and ``--stall-probe`` seconds
   of 1 ms sleeps: how late this machine wakes a sleeping process, its stalls over 10 ms
   and how many of them the host caused (CPU steal time while they lasted), plus the
   steal time over the whole benchmark;
6. attacks (``docs/protocol.md``), stop latency p50/max under each, target 31 ms
   (3 periods + 1 ms):

   - ``flood-pc``: a controller (its own process) that answers, then goes silent while it
     floods the PC with junk from its own address at full speed: last valid reply →
     the PC's safe-stop;
   - ``flood-controller``: a junk flood at full speed from another local process to
     ``peg-robot-emulator`` while the PC runs, then falls silent: last command → the
     controller's watchdog hold;
   - ``hijack``: mid-episode, a second local sender sends START_LINK and a RUN at −100 N:
     refused (``REFUSED`` read back) or not, and the largest force the controller applied;
     then the owner falls silent (last command → watchdog hold);
   - ``slow``: 20 episodes of the scripted expert against a controller that answers 9 ms
     after each command (``reply_delay_s=0.009``): links lost (target 0);
   - ``wrap``: both sequence counters a few packets before 2³² − 1, an episode through the
     wrap (in-process emulator, lock-step): commands answered, then the PC falls silent
     (last command → watchdog hold).

    python benchmarks/link.py                    # everything, about 6 minutes
    python benchmarks/link.py --rtt 500 --episodes 5 --cuts 10 --out link.json
    python benchmarks/link.py --only flood-pc flood-controller hijack slow wrap   # the attacks
    python benchmarks/link.py --only rtt --backend both   # round trip: Python emulator and C controller
    python benchmarks/link.py --only busy --backend both  # links lost with 0, 1, 2 busy processes
    python benchmarks/link.py --only late                 # a slow caller, with and without hold_periods
    python benchmarks/link.py --figure link   # everything, and its figures to docs/figures/link.json

Task: 50 µm clearance, 3 mm deep hole, 2.5 s episodes (the scripted expert inserts in
about 1.2 s); safety limit 8 N downward against the 10 N push, so the clamp is active.

``--figure NAME`` writes the round trip, the loop rate and the cut → safe-stop latency (with
the load and whether the round trip polled or slept for its replies) to
``docs/figures/NAME.json``, which ``benchmarks/speed_figures.py`` renders into the README.
"""

from __future__ import annotations

import argparse
import ast
import json
import logging
import os
import random
import re
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from peg_torchrl.envs import ScriptedExpert
from peg_torchrl.envs.hardware import make_hardware_env
from peg_torchrl.robot import ControllerUnreachable, FaultConfig, FaultProxy, LinkLost
from peg_torchrl.robot.link import ControllerLink, LinkConfig
from peg_torchrl.robot.machine import cpu_steal_s
from peg_torchrl.robot.protocol import MAX_SEQ, Command, ControllerState, Mode, Status, decode, encode_command

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from figures import add_figure_argument, command_line, write  # noqa: E402

TASK_ARGS = ["clearance_um=50", "task.geometry.hole_depth_mm=3", "task.episode.time_limit_s=2.5"]
TASK = dict(clearance_um=50.0, task={"geometry": {"hole_depth_mm": 3.0}, "episode": {"time_limit_s": 2.5}})
LIMIT_N = 8.0


SECTIONS = ("rtt", "idle", "loss", "cut", "fuzz", "flood-pc", "flood-controller", "hijack", "slow", "wrap",
            "busy", "late")
TARGET_STOP_MS = 31.0  # 3 periods + 1 ms
#: Link settings of every real-time case here (--reply-spin, --hold-periods, --thread-priority).
LINK_OPTIONS: dict = {}
#: A section's link reaches the emulator through its own proxy: a new sender, refused until the
#: previous section's session lapses (its STOP_LINK may be lost or never sent after a cut), so
#: it waits past the emulator's 2 s session timeout before it gives up.
NEW_SENDER_CONNECT_S = 3.0
START = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
PUSH = (0.0, 0.0, -5.0, 0.0, 0.0, 0.0)


def start_emulator(*extra: str, log_level: str = "ERROR") -> tuple[subprocess.Popen, int]:
    exe = Path(sys.executable).parent / "peg-robot-emulator"
    proc = subprocess.Popen([str(exe), "port=0", f"log_level={log_level}", *TASK_ARGS, *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "MUJOCO_GL": "egl"})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if select.select([proc.stdout], [], [], 0.5)[0]:
            line = proc.stdout.readline()
            if "listening on 127.0.0.1:" in line:
                return proc, int(line.split("127.0.0.1:")[1].split()[0])
    proc.kill()
    raise RuntimeError(f"peg-robot-emulator did not start: {proc.stderr.read()}")


def stop_emulator(proc: subprocess.Popen) -> dict:
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=20)
    line = [x for x in out.splitlines() if "stopped; counters" in x][-1]
    counters = ast.literal_eval(line.split("counters ", 1)[1].split("; max")[0])
    applied = ast.literal_eval(line.split("max |applied wrench| ", 1)[1].split(" (N")[0])
    trips = [float(m) for m in re.findall(r"watchdog: no command for ([0-9.]+) ms", err)]
    stops = [float(m) for m in re.findall(r"SAFE-STOP from the PC \(state RUNNING\) ([0-9.]+) ms after", err)]
    stops_holding = len(re.findall(r"SAFE-STOP from the PC \(state (?!RUNNING)", err))
    return {"returncode": proc.returncode, "counters": counters, "max_abs_applied": applied,
            "watchdog_trips_ms": trips, "safe_stops_ms": stops, "safe_stops_while_holding": stops_holding}


def attack_link() -> LinkConfig:
    """The PC link of the attack cases: real time, with :data:`LINK_OPTIONS`."""
    return LinkConfig(realtime=True, **LINK_OPTIONS)


def latency(samples_ms: list) -> dict:
    """p50/max of stop latencies (ms) and how many are within the 31 ms target."""
    if not samples_ms:
        return {"n": 0, "p50_ms": None, "max_ms": None, "within_target": 0}
    return {"n": len(samples_ms), "p50_ms": float(np.median(samples_ms)), "max_ms": float(max(samples_ms)),
            "within_target": sum(1 for v in samples_ms if v <= TARGET_STOP_MS),
            "samples_ms": [round(v, 2) for v in samples_ms]}


def _latency_text(r: dict) -> str:
    if not r["n"]:
        return "no stop measured"
    return (f"stop latency p50 {r['p50_ms']:.1f} ms, max {r['max_ms']:.1f} ms, "
            f"{r['within_target']}/{r['n']} within {TARGET_STOP_MS:g} ms")


# A controller that answers RUNNING to every command until it has answered ``answer`` of
# them since its last START_LINK, then floods its PC with junk from its own socket for
# ``flood_s`` seconds at full speed, drops what arrived meanwhile and answers again.
_FLOODING_CONTROLLER = """
import os, socket, sys, time
from peg_torchrl.robot.protocol import (ControllerState, Mode, PacketError, PacketType, State, decode,
                                       encode_state)
answer, flood_s = int(sys.argv[1]), float(sys.argv[2])
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
print("port", sock.getsockname()[1], flush=True)
seq = answered = floods = 0
junk = os.urandom(212)
while True:
    data, addr = sock.recvfrom(4096)
    try:
        cmd = decode(data, expect=PacketType.COMMAND)
    except PacketError:
        continue
    if cmd.mode == Mode.START_LINK:
        answered = 0
    if answered >= answer:
        end = time.monotonic() + flood_s
        while time.monotonic() < end:
            for _ in range(64):
                try:
                    sock.sendto(junk, addr)
                except OSError:
                    pass
        sock.setblocking(False)
        try:
            while True:
                sock.recvfrom(4096)
        except BlockingIOError:
            pass
        sock.setblocking(True)
        answered = 0
        floods += 1
        print("flooded", floods, flush=True)
        continue
    seq += 1
    answered += 1
    sock.sendto(encode_state(State(seq=seq, echo_seq=cmd.seq, state=ControllerState.RUNNING,
                                   period_us=10_000, t_echo_ns=cmd.t_send_ns)), addr)
"""

# Junk at full speed to 127.0.0.1:PORT from one socket, until killed.
_FLOODER = """
import os, socket, sys
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
target = ("127.0.0.1", int(sys.argv[1]))
junk = [os.urandom(132), bytes(132), os.urandom(7)]
print("flooding", flush=True)
while True:
    for data in junk:
        try:
            sock.sendto(data, target)
        except OSError:
            pass
"""


def _process(code: str, *args: str, ready: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if select.select([proc.stdout], [], [], 0.5)[0]:
            line = proc.stdout.readline()
            if line.startswith(ready):
                return proc, line
    proc.kill()
    raise RuntimeError(f"{code.splitlines()[1][:40]}... did not start: {proc.stderr.read()}")


def flood_at_pc(trials: int) -> dict:
    """The controller falls silent and floods the PC from its own address: last valid reply
    → the PC's safe-stop (``LinkLost``), per trial."""
    proc, line = _process(_FLOODING_CONTROLLER, "50", "0.3", ready="port")
    port = int(line.split()[1])
    samples, junk = [], 0
    try:
        link = ControllerLink("127.0.0.1", port, 0.01, attack_link())
        with link:
            for _ in range(trials):
                link.start()
                before = sum(link.stats.malformed.values())
                try:
                    for _ in range(1000):
                        link.exchange(Mode.RUN, PUSH)
                except LinkLost:
                    samples.append((link.lost_at_ns - link.last_good_ns) / 1e6)
                junk += sum(link.stats.malformed.values()) - before
                time.sleep(0.4)  # the flood ends; its junk drains on the next start
    finally:
        proc.kill()
        proc.wait()
    return {**latency(samples), "trials": trials, "junk_read_by_pc": junk}


def _silent_episode(link: ControllerLink, steps: int) -> int:
    """RESET, ``steps`` RUNs, then silence: returns the RUNs answered before it."""
    link.exchange(Mode.RESET, start_pose=START)
    for _ in range(steps):
        link.exchange(Mode.RUN, PUSH)
    time.sleep(0.1)  # silence: the controller's watchdog holds within 30 ms
    return steps


def flood_at_controller(trials: int) -> dict:
    """A junk flood from another local process to the emulator while the PC runs 30 RUNs
    and falls silent: the controller's watchdog latency (its log), links lost meanwhile."""
    emu, port = start_emulator(log_level="WARNING")
    flooder, _ = _process(_FLOODER, str(port), ready="flooding")
    lost, unreachable, pc_stops = 0, 0, []
    try:
        time.sleep(0.2)
        link = ControllerLink("127.0.0.1", port, 0.01, attack_link())
        with link:
            for _ in range(trials):
                try:
                    link.start()
                    _silent_episode(link, 30)
                except ControllerUnreachable:
                    unreachable += 1
                except LinkLost:
                    lost += 1
                    pc_stops.append((link.lost_at_ns - link.last_good_ns) / 1e6)
                    time.sleep(0.1)
    finally:
        flooder.kill()
        flooder.wait()
        e = stop_emulator(emu)
    junk = sum(v for k, v in e["counters"].items() if k.startswith("malformed_") or k == "foreign")
    return {**latency(e["watchdog_trips_ms"]), "trials": trials, "pc_links_lost_during_flood": lost,
            "start_link_unanswered": unreachable, "pc_stop": latency(pc_stops),
            "controller_safe_stop": latency(e["safe_stops_ms"]),
            "safe_stops_while_holding": e["safe_stops_while_holding"],
            "junk_dropped_by_controller": junk, "received": e["counters"].get("received", 0)}


def hijack(trials: int, seed: int) -> dict:
    """Mid-episode, a second local sender: START_LINK (is REFUSED read back?) and a RUN at
    −100 N; the owner's RUNs go on, then it falls silent (watchdog latency)."""
    rng = random.Random(seed)
    emu, port = start_emulator(log_level="WARNING")
    refused = answered_other = owner_lost = 0
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    raw.settimeout(0.2)
    try:
        link = ControllerLink("127.0.0.1", port, 0.01, attack_link())
        with link:
            for k in range(trials):
                try:
                    link.start()
                    link.exchange(Mode.RESET, start_pose=START)
                    at = rng.randrange(2, 30)
                    for i in range(40):
                        if i == at:
                            to = ("127.0.0.1", port)
                            raw.sendto(encode_command(Command(seq=1000 + k, mode=Mode.START_LINK)), to)
                            raw.sendto(encode_command(Command(seq=1001 + k, mode=Mode.RUN,
                                                              wrench=(0, 0, -100.0, 0, 0, 0))), to)
                        link.exchange(Mode.RUN, PUSH)
                    time.sleep(0.1)
                except LinkLost:
                    owner_lost += 1
                try:
                    st = decode(raw.recv(4096))
                    if st.status & Status.REFUSED:
                        refused += 1
                    else:
                        answered_other += 1
                except (TimeoutError, OSError, ValueError):
                    pass
                raw.settimeout(0.01)
                try:  # anything more the hijacker got (an answer to its RUN would mean it moved)
                    while True:
                        raw.recv(4096)
                        answered_other += 1
                except (TimeoutError, OSError):
                    raw.settimeout(0.2)
    finally:
        raw.close()
        e = stop_emulator(emu)
    return {**latency(e["watchdog_trips_ms"]), "attempts": trials, "refused": refused,
            "hijacker_answered_otherwise": answered_other, "owner_links_lost": owner_lost,
            "max_applied_fz_n": e["max_abs_applied"][2], "start_link_refused": e["counters"].get(
                "start_link_refused", 0)}


def expert_episodes(port: int, n_episodes: int, seed: int, late_s: float = 0.0, **link) -> dict:
    """``n_episodes`` of the scripted expert in real time through env=hardware at ``port``
    (the caller ``late_s`` late before each step): completed, inserted, links lost, and the
    link's counters. ``link``: settings over :data:`LINK_OPTIONS`."""
    lost = completed = success = 0
    env = make_hardware_env(seed, host="127.0.0.1", port=port, **TASK,
                            link={"realtime": True, **LINK_OPTIONS, **link})
    try:
        policy = ScriptedExpert(seed=seed).as_module()
        for _ in range(n_episodes):
            try:
                td = env.reset()
                while True:
                    if late_s:
                        time.sleep(late_s)
                    td = env.step(policy(td))
                    if bool(td["next", "done"]):
                        completed += 1
                        success += bool(td["next", "terminated"])
                        break
                    td = td["next"]
            except LinkLost:
                lost += 1
                time.sleep(0.05)
        stats = env.base_env.link.stats.summary()
    finally:
        env.close()
    return {"episodes": n_episodes, "completed": completed, "successes": success, "link_lost": lost,
            "missed": stats["missed"], "repeats": stats["repeats"], "rtt_us_p50": stats["rtt_us_p50"],
            "rtt_us_p99": stats["rtt_us_p99"], "rtt_us_max": stats["rtt_us_max"]}


def slow_controller(n_episodes: int, seed: int, delay_s: float = 0.009) -> dict:
    """Episodes against a controller that answers ``delay_s`` after each command."""
    emu, port = start_emulator(f"reply_delay_s={delay_s}")
    try:
        r = expert_episodes(port, n_episodes, seed)
    finally:
        e = stop_emulator(emu)
    return {"delay_s": delay_s, **r, "emulator_returncode": e["returncode"]}


_BUSY = "while True:\n    pass\n"


def busy_machine(n_episodes: int, seed: int, busy: int, backend: str) -> dict:
    """Episodes against the emulator (``backend``) while ``busy`` other processes spin on
    this machine's CPUs."""
    hogs = [subprocess.Popen([sys.executable, "-c", _BUSY]) for _ in range(busy)]
    emu, port = start_emulator(f"backend={backend}")
    try:
        r = expert_episodes(port, n_episodes, seed)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
        stop_emulator(emu)
    return {"backend": backend, "busy_processes": busy, **r}


def late_caller(n_episodes: int, seed: int, late_s: float, hold_periods: int) -> dict:
    """Episodes with the caller ``late_s`` late before each step (a slow policy), with the
    link's hold-on thread (``hold_periods``) or without."""
    emu, port = start_emulator()
    try:
        r = expert_episodes(port, n_episodes, seed, late_s, hold_periods=hold_periods)
    finally:
        stop_emulator(emu)
    return {"late_s": late_s, "hold_periods": hold_periods, **r}


def sequence_wrap(steps: int = 40) -> dict:
    """Both counters a few packets before 2³² − 1, ``steps`` RUNs through the wrap, then
    silence (in-process emulator, lock-step: this case is about the numbers)."""
    from peg_torchrl.emulator import EmulatorConfig, RobotEmulator
    from peg_torchrl.envs.config import TaskConfig

    task = TaskConfig.from_overrides(clearance_um=50.0, hole_depth_mm=3.0, time_limit_s=2.5)
    with RobotEmulator(task, EmulatorConfig(port=0)) as emu:
        link = ControllerLink("127.0.0.1", emu.address[1], 0.01, LinkConfig(realtime=False))
        with link:
            link.start()
            link.exchange(Mode.RESET, start_pose=START)
            link._seq = emu._last_cmd_seq = MAX_SEQ - steps // 2  # next commands: ... 2³² − 1, 1, 2 ...
            link._last_reply_seq = emu._seq = MAX_SEQ - steps // 2 + 1
            answered, lost = 0, 0
            try:
                for _ in range(steps):
                    st = link.exchange(Mode.RUN, PUSH)
                    answered += st.state == ControllerState.RUNNING
            except LinkLost:
                lost += 1
            last = emu.events.last_command_ns
            time.sleep(0.1)
            trips = [(t - last) / 1e6 for t in emu.events.watchdog_trips_ns]
            wrapped = link._seq < steps and emu._seq < steps
    return {**latency(trips[:1]), "runs": steps, "answered_running": answered, "link_lost": lost,
            "both_wrapped": wrapped}


def round_trip(port: int, n: int, spin_s: float = LinkConfig.reply_spin_s) -> dict:
    out = {}
    link = ControllerLink("127.0.0.1", port, 0.01, LinkConfig(realtime=True, reply_spin_s=spin_s))
    with link:
        link.start()
        link.exchange(Mode.RESET, start_pose=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
        for mode in (Mode.HOLD, Mode.RUN):
            link.stats.rtt_ns.clear()
            link.stats.interval_ns.clear()
            link.stats.lateness_ns.clear()
            if mode == Mode.RUN:  # keep the peg in the air: a tiny upward force
                link.exchange(Mode.RESET, start_pose=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
            t = time.monotonic()
            for _ in range(n):
                link.exchange(mode, (0.0, 0.0, 0.5, 0.0, 0.0, 0.0) if mode == Mode.RUN else (0.0,) * 6)
            wall = time.monotonic() - t
            s = link.stats.summary()
            out[mode.name] = {k: s[k] for k in ("rtt_us_p50", "rtt_us_p99", "rtt_us_max", "loop_rate_hz",
                                                "lateness_us_p99", "interval_us_std")}
            out[mode.name].update(n=n, wall_s=wall, missed=s["missed"])
    return out


def after_idle(port: int, gaps_s, n: int, stall_s: float) -> dict:
    """Round trip of the first command after the link sat idle for each gap (the emulator
    blocked in ``select``), and how late a 1 ms ``time.sleep`` wakes on this machine: the
    signature of a slow wake-up of an idle (virtual) CPU, which no code on either end can
    fix. A HOLD exchange follows each gap; the watchdog restarts after an idle gap."""
    out = {}
    link = ControllerLink("127.0.0.1", port, 0.01, LinkConfig(realtime=True, watchdog_periods=100))
    with link:
        link.start()
        for gap in gaps_s:
            rtts = []
            for _ in range(n):
                time.sleep(gap)
                t = time.monotonic_ns()
                link.exchange(Mode.HOLD)
                rtts.append((time.monotonic_ns() - t) / 1e3)
            out[f"{gap:g}"] = {"n": n, "rtt_us_p50": float(np.median(rtts)), "rtt_us_max": float(max(rtts))}
    out["sleep_1ms_overshoot_us"] = stall_probe(stall_s)
    return out


def stall_probe(duration_s: float) -> dict:
    """1 ms sleeps for ``duration_s``: the overshoot distribution, and the stalls (overshoot
    > 10 ms) with the CPU steal time counted while each lasted (the host descheduling this
    virtual machine, when that is the cause)."""
    late, stalls = [], []
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        before = cpu_steal_s()
        t = time.monotonic_ns()
        time.sleep(0.001)
        over = (time.monotonic_ns() - t) / 1e3 - 1000.0
        late.append(over)
        if over > 10_000:
            after = cpu_steal_s()
            stalls.append((over / 1e3, None if before is None else (after - before) * 1e3))
    return {"n": len(late), "p50": float(np.median(late)), "p99": float(np.percentile(late, 99)),
            "max": float(max(late)), "stalls_over_10ms": len(stalls),
            "stalls_with_steal": sum(1 for _, st in stalls if st),
            "worst_stalls_ms_and_steal_ms": sorted(stalls, reverse=True)[:5]}


def episodes_under_loss(port: int, loss: float, n_episodes: int, seed: int) -> dict:
    faults = FaultConfig(drop=loss)
    with FaultProxy(("127.0.0.1", port), to_controller=faults, to_pc=faults, seed=seed) as proxy:
        env = make_hardware_env(seed, host="127.0.0.1", port=proxy.address[1], **TASK,
                                link={"realtime": True, "connect_timeout_s": NEW_SENDER_CONNECT_S},
                                safety={"max_down_force_n": LIMIT_N})
        base = env.base_env
        policy = ScriptedExpert(seed=seed).as_module()
        completed = success = lost = lost_controller = 0
        steps = []
        applied_max = 0.0
        t0 = time.monotonic()
        for _ in range(n_episodes):
            try:
                td = env.reset()
                n = 0
                while True:
                    td = env.step(policy(td))
                    n += 1
                    applied_max = max(applied_max, abs(base.link.last_state.applied_wrench[2]))
                    if bool(td["next", "done"]):
                        completed += 1
                        success += bool(td["next", "terminated"])
                        break
                    td = td["next"]
                steps.append(n)
            except LinkLost as e:
                lost += 1
                lost_controller += "controller's watchdog" in str(e)
                time.sleep(0.05)
        wall = time.monotonic() - t0
        s = base.link.stats.summary()
        env.close()
        return {"loss": loss, "episodes": n_episodes, "completed": completed, "successes": success,
                "link_lost": lost, "link_lost_by_controller_watchdog": lost_controller,
                "safe_stops": s["safe_stops"], "safety_stops": len(base.safety_stops),
                "max_sent_fz_n": base.safety.max_abs_sent[2], "max_applied_fz_n": applied_max,
                "limit_n": LIMIT_N, "missed": s["missed"], "sent": s["sent"], "stale": s["stale"],
                "wall_s": wall, "mean_steps_completed": float(np.mean(steps)) if steps else None}


def cut_to_stop(port: int, n_cuts: int, seed: int) -> dict:
    rng = random.Random(seed)
    delays = []
    with FaultProxy(("127.0.0.1", port), seed=seed) as proxy:
        env = make_hardware_env(seed, host="127.0.0.1", port=proxy.address[1], **TASK,
                                link={"realtime": True, "connect_timeout_s": NEW_SENDER_CONNECT_S})
        policy = ScriptedExpert(seed=seed).as_module()
        for _ in range(n_cuts):
            proxy.restore()
            td = env.reset()
            cut_after = rng.randrange(5, 40)
            offset = rng.uniform(0.0, 0.01)
            try:
                for k in range(400):
                    if k == cut_after:
                        time.sleep(offset)  # anywhere within a period
                        proxy.cut()
                    td = env.step(policy(td))
                    if bool(td["next", "done"]):
                        break
                    td = td["next"]
            except LinkLost:
                delays.append((env.base_env.link.lost_at_ns - proxy.cut_at_ns) / 1e6)
        env.close()
    return {"cuts": n_cuts, "stopped": len(delays), "cut_to_safe_stop_ms_p50": float(np.median(delays)),
            "cut_to_safe_stop_ms_max": float(max(delays)), "cut_to_safe_stop_ms_min": float(min(delays)),
            "samples_ms": [round(d, 2) for d in delays]}


def fuzz(port: int, n: int, seed: int) -> dict:
    rng = random.Random(seed)
    with FaultProxy(("127.0.0.1", port), seed=seed) as proxy:
        env = make_hardware_env(seed, host="127.0.0.1", port=proxy.address[1], **TASK,
                                link={"realtime": False, "watchdog_periods": 100, "reply_timeout_s": 0.5,
                                      "connect_timeout_s": NEW_SENDER_CONNECT_S})
        base = env.base_env
        policy = ScriptedExpert(seed=seed).as_module()
        td = env.reset()
        sent = {"pc": 0, "controller": 0}
        steps = lost = 0
        while sent["pc"] < n or sent["controller"] < n:
            for to in ("pc", "controller"):
                for _ in range(10):
                    if sent[to] >= n:
                        break
                    if rng.random() < 0.5:
                        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
                    else:
                        data = rng.randbytes(212)[: rng.randrange(1, 212)]
                    proxy.inject(to, data)
                    sent[to] += 1
            try:
                td = env.step(policy(td))
            except LinkLost:
                # a watchdog doing its job (a step slower than 30 ms on a busy machine), not a
                # crash: counted, and the episode starts again
                lost += 1
                td = env.reset()
                continue
            steps += 1
            td = env.reset() if bool(td["next", "done"]) else td["next"]
        td = env.step(policy(env.reset()))  # both ends still work
        malformed = sum(base.link.stats.malformed.values())
        env.close()
    return {"sent_to_pc": sent["pc"], "sent_to_controller": sent["controller"], "steps_meanwhile": steps,
            "pc_dropped_malformed": malformed, "link_lost_meanwhile": lost}


def figure_values(args, results: dict) -> dict:
    """The figure file's values: the round trip (HOLD and RUN), the loop rate and the cut →
    safe-stop latency as printed, and how they were measured (polling or sleeping for the
    replies, the load, the CPUs)."""
    return {"round_trip_replies": "polling" if args.reply_spin > 0 else "sleeping in select",
            "reply_spin_s": args.reply_spin, "rtt_exchanges": args.rtt,
            "load_average": list(results["load_average"]), "cpus": results["cpus"],
            "rt_priority": results["rt_priority"], "link_options": dict(LINK_OPTIONS),
            "round_trip": results["round_trip"], "cut": results["cut"],
            "cpu_steal_s": results.get("cpu_steal_s"), "sections": [s for s in SECTIONS if s in args.only]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="+", choices=SECTIONS, default=list(SECTIONS), help="sections to run")
    ap.add_argument("--rtt", type=int, default=1000, help="exchanges per round-trip measurement")
    ap.add_argument("--episodes", type=int, default=10, help="episodes per loss level")
    ap.add_argument("--losses", type=float, nargs="+", default=[0.0, 0.05, 0.20, 0.50])
    ap.add_argument("--cuts", type=int, default=20)
    ap.add_argument("--fuzz", type=int, default=10_000)
    ap.add_argument("--floods", type=int, default=20, help="trials of each flood case")
    ap.add_argument("--hijacks", type=int, default=20, help="hijack attempts (one per episode)")
    ap.add_argument("--slow-episodes", type=int, default=20, help="episodes against the 9 ms controller")
    ap.add_argument("--busy", type=int, nargs="+", default=[0, 1, 2], help="busy processes beside the link")
    ap.add_argument("--busy-episodes", type=int, default=20, help="episodes per busy level")
    ap.add_argument("--late-ms", type=float, nargs="+", default=[15.0, 45.0], help="caller lateness per step")
    ap.add_argument("--late-episodes", type=int, default=5, help="episodes per lateness and hold setting")
    ap.add_argument("--late-hold", type=int, default=10,
                    help="link.hold_periods the late case compares with 0")
    ap.add_argument("--hold-periods", type=int, default=0,
                    help="link.hold_periods of the other real-time cases")
    ap.add_argument("--thread-priority", type=int, default=None,
                    help="link.thread_priority (SCHED_FIFO of the link's thread) of the real-time cases")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--idle-gaps", type=float, nargs="*", default=[0.05, 0.2, 1.0],
                    help="idle gaps (s) before the first-command round trips")
    ap.add_argument("--reply-spin", type=float, default=LinkConfig.reply_spin_s,
                    help="link.reply_spin_s of the round-trip and attack cases (0: sleep in select)")
    ap.add_argument("--idle-samples", type=int, default=10, help="round trips per idle gap")
    ap.add_argument("--stall-probe", type=float, default=20.0, help="seconds of 1 ms sleeps (stall probe)")
    ap.add_argument("--backend", choices=("python", "c", "both"), default="python",
                    help="c or both: the round trip and the busy case also against the compiled C "
                         "controller (backend=c), beside the Python emulator, in this run")
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="run this process (the PC's link) under SCHED_FIFO at this priority (1-99; needs "
                         "CAP_SYS_NICE)")
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    add_figure_argument(ap)
    args = ap.parse_args(argv)
    only = set(args.only)
    if args.figure and not {"rtt", "cut"} <= only:
        ap.error("--figure records the round trip and the cut: --only must include rtt and cut")
    LINK_OPTIONS.update(reply_spin_s=args.reply_spin, hold_periods=args.hold_periods,
                        thread_priority=args.thread_priority)
    if args.rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except (OSError, ValueError) as e:
            ap.error(f"--rt-priority {args.rt_priority}: cannot set SCHED_FIFO ({e})")
        print(f"this process runs under SCHED_FIFO, priority {args.rt_priority}", flush=True)
    torch.set_num_threads(1)
    # every clamp and stop is counted in the figures below; keep the console to the figures
    logging.getLogger("peg_torchrl.hardware").setLevel(logging.CRITICAL)
    results = {"load_average": os.getloadavg(), "cpus": os.cpu_count(), "rt_priority": args.rt_priority,
               "link_options": LINK_OPTIONS}
    steal0, t0 = cpu_steal_s(), time.monotonic()
    if only & {"rtt", "idle", "loss", "cut", "fuzz"}:
        shared(args, only, results)
    if "flood-pc" in only:
        results["flood_pc"] = r = flood_at_pc(args.floods)
        print(f"flood at the PC (silent controller flooding from its own address, {r['trials']} trials): "
              f"{_latency_text(r)}; {r['junk_read_by_pc']} junk datagrams read by the PC", flush=True)
    if "flood-controller" in only:
        results["flood_controller"] = r = flood_at_controller(args.floods)
        print(f"flood at the controller (junk from another local process, {r['trials']} trials): watchdog "
              f"hold: {_latency_text(r)}; {r['junk_dropped_by_controller']} junk datagrams dropped; "
              f"{r['pc_links_lost_during_flood']} PC links lost during the flood (PC safe-stop: "
              f"{_latency_text(r['pc_stop'])}; the PC's safe-stop at the running controller: "
              f"{_latency_text(r['controller_safe_stop'])}, {r['safe_stops_while_holding']} more while it "
              f"held still); {r['start_link_unanswered']} START_LINKs unanswered", flush=True)
    if "hijack" in only:
        results["hijack"] = r = hijack(args.hijacks, args.seed)
        print(f"hijack (START_LINK + RUN -100 N from a second sender): {r['refused']}/{r['attempts']} "
              "refused "
              f"(REFUSED read back), {r['hijacker_answered_otherwise']} other answers to it; max applied Fz "
              f"{r['max_applied_fz_n']:.2f} N (the owner pushes 5 N); owner links lost "
              f"{r['owner_links_lost']}; "
              f"then silence: {_latency_text(r)}", flush=True)
    if "slow" in only:
        results["slow"] = r = slow_controller(args.slow_episodes, args.seed)
        print(f"controller answering {r['delay_s'] * 1e3:g} ms after each command: "
              f"{r['completed']}/{r['episodes']} "
              f"episodes completed ({r['successes']} inserted), {r['link_lost']} links lost, {r['missed']} "
              f"replies missed; round trip p50 {r['rtt_us_p50']:.0f} us, max {r['rtt_us_max']:.0f} us",
              flush=True)
    if "wrap" in only:
        results["wrap"] = r = sequence_wrap()
        print(f"sequence wrap (both ends past 2^32 - 1): {r['answered_running']}/{r['runs']} RUNs answered, "
              f"{r['link_lost']} links lost, both wrapped: {r['both_wrapped']}; then silence: "
              f"{_latency_text(r)}",
              flush=True)
    if "busy" in only:
        results["busy"] = []
        for backend in ("python", "c") if args.backend in ("c", "both") else ("python",):
            for busy in args.busy:
                r = busy_machine(args.busy_episodes, args.seed, busy, backend)
                results["busy"].append(r)
                print(f"{busy} busy process(es), {backend} controller: {r['completed']}/{r['episodes']} "
                      f"episodes completed ({r['successes']} inserted), {r['link_lost']} links lost, "
                      f"{r['missed']} replies missed, round trip p99 {r['rtt_us_p99']:.0f} us", flush=True)
    if "late" in only:
        results["late"] = []
        for late_ms in args.late_ms:
            for hold in (0, args.late_hold):
                r = late_caller(args.late_episodes, args.seed, late_ms / 1e3, hold)
                results["late"].append(r)
                print(f"caller {late_ms:g} ms late per step, hold_periods={hold}: "
                      f"{r['completed']}/{r['episodes']} episodes completed ({r['successes']} inserted), "
                      f"{r['link_lost']} links lost, "
                      f"{r['repeats']} RUNs repeated by the link's thread", flush=True)
    steal1 = cpu_steal_s()
    if steal0 is not None and steal1 is not None:
        wall = time.monotonic() - t0
        results["cpu_steal_s"] = steal1 - steal0
        share = (steal1 - steal0) / (wall * os.cpu_count()) * 100
        print(f"CPU steal time during the benchmark: {steal1 - steal0:.1f} s over {wall:.0f} s x "
              f"{os.cpu_count()} CPUs ({share:.1f} %)", flush=True)
    from peg_torchrl.provenance import describe, environment

    results["environment"] = environment(entries=[__file__])
    print(f"load average before the benchmark: {' / '.join(f'{x:.2f}' for x in results['load_average'])} "
          f"(1 / 5 / 15 min), {results['cpus']} CPUs")
    print(f"measured in: {describe(results['environment'])}")
    if args.out:
        args.out.write_text(json.dumps(results, indent=2))
        print(f"saved {args.out}")
    if args.figure:
        path = write(args.figure, figure_values(args, results), command_line("link.py", argv),
                     [results["environment"]])
        print(f"wrote {path}", file=sys.stderr)
    return 0


def shared(args, only: set, results: dict) -> None:
    """Sections 1-5, on one emulator process."""
    proc, port = start_emulator()
    try:
        if "rtt" in only:
            results["round_trip"] = rtt = round_trip(port, args.rtt, args.reply_spin)
            for mode, r in rtt.items():
                print(f"round trip {mode:4s} ({r['n']} at 100 Hz, python emulator): p50 "
                      f"{r['rtt_us_p50']:.0f} us, p99 "
                      f"{r['rtt_us_p99']:.0f} us, max {r['rtt_us_max']:.0f} us; loop "
                      f"{r['loop_rate_hz']:.2f} Hz, "
                      f"send lateness p99 {r['lateness_us_p99']:.0f} us, missed {r['missed']}", flush=True)
        if "idle" in only and args.idle_gaps:
            idle = after_idle(port, args.idle_gaps, args.idle_samples, args.stall_probe)
            results["after_idle"] = idle
            for gap, r in idle.items():
                if gap.startswith("sleep"):
                    worst = [(round(a, 1), None if b is None else round(b))
                             for a, b in r["worst_stalls_ms_and_steal_ms"]]
                    print(f"time.sleep(1 ms) overshoot ({r['n']} in {args.stall_probe:g} s): p50 "
                          f"{r['p50']:.0f} us, p99 {r['p99']:.0f} us, max {r['max']:.0f} us; "
                          f"{r['stalls_over_10ms']} stalls > 10 ms, {r['stalls_with_steal']} of them with "
                          f"CPU steal time; worst (ms, steal ms): {worst}", flush=True)
                else:
                    print(f"first round trip after {gap} s idle ({r['n']}): p50 {r['rtt_us_p50']:.0f} us, "
                          f"max {r['rtt_us_max']:.0f} us", flush=True)
        if "loss" in only:
            results["loss"] = []
            for loss in args.losses:
                r = episodes_under_loss(port, loss, args.episodes, args.seed)
                results["loss"].append(r)
                print(f"loss {loss * 100:4.0f} %: {r['completed']}/{r['episodes']} episodes completed "
                      f"({r['successes']} inserted), {r['safe_stops']} safe-stops ({r['link_lost']} "
                      "link lost, "
                      f"{r['link_lost_by_controller_watchdog']} of them by the controller's watchdog), "
                      f"max Fz sent {r['max_sent_fz_n']:.3f} N / applied {r['max_applied_fz_n']:.3f} N "
                      f"(limit {LIMIT_N:g} N)", flush=True)
        if "cut" in only:
            results["cut"] = c = cut_to_stop(port, args.cuts, args.seed)
            print(f"link cut -> safe-stop ({c['stopped']}/{c['cuts']} cuts): "
                  f"p50 {c['cut_to_safe_stop_ms_p50']:.1f} ms, min {c['cut_to_safe_stop_ms_min']:.1f} ms, "
                  f"max {c['cut_to_safe_stop_ms_max']:.1f} ms", flush=True)
        if "fuzz" in only:
            results["fuzz"] = fuzz(port, args.fuzz, args.seed)
    finally:
        results["emulator"] = e = stop_emulator(proc)
    if "rtt" in only and args.backend in ("c", "both"):
        proc_c, port_c = start_emulator("backend=c")
        try:
            results["round_trip_c"] = rtt = round_trip(port_c, args.rtt, args.reply_spin)
        finally:
            results["controller_c"] = stop_emulator(proc_c)
        for mode, r in rtt.items():
            print(f"round trip {mode:4s} ({r['n']} at 100 Hz, compiled C controller): p50 "
                  f"{r['rtt_us_p50']:.0f} "
                  f"us, p99 {r['rtt_us_p99']:.0f} us, max {r['rtt_us_max']:.0f} us; loop "
                  f"{r['loop_rate_hz']:.2f} Hz, send lateness p99 {r['lateness_us_p99']:.0f} us, missed "
                  f"{r['missed']}", flush=True)
    if "fuzz" in only:
        f = results["fuzz"]
        bad = sum(v for k, v in e["counters"].items() if k.startswith("malformed_") or k == "foreign")
        print(f"fuzz: {f['sent_to_pc']} packets to the PC ({f['pc_dropped_malformed']} dropped as "
              "malformed), "
              f"{f['sent_to_controller']} to the emulator ({bad} dropped as malformed/foreign), "
              f"{f['link_lost_meanwhile']} watchdog stops meanwhile; "
              f"emulator exit code {e['returncode']}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
