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
   steal time over the whole benchmark.

    python benchmarks/link.py                    # all four, about 3 minutes
    python benchmarks/link.py --rtt 500 --episodes 5 --cuts 10 --out link.json

Task: 50 µm clearance, 3 mm deep hole, 2.5 s episodes (the scripted expert inserts in
about 1.2 s); safety limit 8 N downward against the 10 N push, so the clamp is active.
"""

from __future__ import annotations

import argparse
import ast
import json
import logging
import os
import random
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from peg_torchrl.envs import ScriptedExpert
from peg_torchrl.envs.hardware import make_hardware_env
from peg_torchrl.robot import FaultConfig, FaultProxy, LinkLost
from peg_torchrl.robot.link import ControllerLink, LinkConfig
from peg_torchrl.robot.machine import cpu_steal_s
from peg_torchrl.robot.protocol import Mode

TASK_ARGS = ["clearance_um=50", "task.geometry.hole_depth_mm=3", "task.episode.time_limit_s=2.5"]
TASK = dict(clearance_um=50.0, task={"geometry": {"hole_depth_mm": 3.0}, "episode": {"time_limit_s": 2.5}})
LIMIT_N = 8.0


def start_emulator() -> tuple[subprocess.Popen, int]:
    exe = Path(sys.executable).parent / "peg-robot-emulator"
    proc = subprocess.Popen([str(exe), "port=0", "log_level=ERROR", *TASK_ARGS], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "MUJOCO_GL": "egl"})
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
    out, _ = proc.communicate(timeout=20)
    line = [x for x in out.splitlines() if "stopped; counters" in x][-1]
    counters = ast.literal_eval(line.split("counters ", 1)[1].split("; max")[0])
    applied = ast.literal_eval(line.split("max |applied wrench| ", 1)[1].split(" (N")[0])
    return {"returncode": proc.returncode, "counters": counters, "max_abs_applied": applied}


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
                                link={"realtime": True}, safety={"max_down_force_n": LIMIT_N})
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
                                link={"realtime": True})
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
                                link={"realtime": False, "watchdog_periods": 100, "reply_timeout_s": 0.5})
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rtt", type=int, default=1000, help="exchanges per round-trip measurement")
    ap.add_argument("--episodes", type=int, default=10, help="episodes per loss level")
    ap.add_argument("--losses", type=float, nargs="+", default=[0.0, 0.05, 0.20, 0.50])
    ap.add_argument("--cuts", type=int, default=20)
    ap.add_argument("--fuzz", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--idle-gaps", type=float, nargs="*", default=[0.05, 0.2, 1.0],
                    help="idle gaps (s) before the first-command round trips")
    ap.add_argument("--reply-spin", type=float, default=LinkConfig.reply_spin_s,
                    help="link.reply_spin_s of the round-trip measurement (0: sleep in select)")
    ap.add_argument("--idle-samples", type=int, default=10, help="round trips per idle gap")
    ap.add_argument("--stall-probe", type=float, default=20.0, help="seconds of 1 ms sleeps (stall probe)")
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    args = ap.parse_args()
    torch.set_num_threads(1)
    # every clamp and stop is counted in the figures below; keep the console to the figures
    logging.getLogger("peg_torchrl.hardware").setLevel(logging.CRITICAL)
    results = {"load_average": os.getloadavg(), "cpus": os.cpu_count()}
    steal0, t0 = cpu_steal_s(), time.monotonic()
    proc, port = start_emulator()
    try:
        results["round_trip"] = rtt = round_trip(port, args.rtt, args.reply_spin)
        for mode, r in rtt.items():
            print(f"round trip {mode:4s} ({r['n']} at 100 Hz): p50 {r['rtt_us_p50']:.0f} us, p99 "
                  f"{r['rtt_us_p99']:.0f} us, max {r['rtt_us_max']:.0f} us; loop {r['loop_rate_hz']:.2f} Hz, "
                  f"send lateness p99 {r['lateness_us_p99']:.0f} us, missed {r['missed']}", flush=True)
        if args.idle_gaps:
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
        results["loss"] = []
        for loss in args.losses:
            r = episodes_under_loss(port, loss, args.episodes, args.seed)
            results["loss"].append(r)
            print(f"loss {loss * 100:4.0f} %: {r['completed']}/{r['episodes']} episodes completed "
                  f"({r['successes']} inserted), {r['safe_stops']} safe-stops ({r['link_lost']} link lost, "
                  f"{r['link_lost_by_controller_watchdog']} of them by the controller's watchdog), "
                  f"max Fz sent {r['max_sent_fz_n']:.3f} N / applied {r['max_applied_fz_n']:.3f} N "
                  f"(limit {LIMIT_N:g} N)", flush=True)
        results["cut"] = c = cut_to_stop(port, args.cuts, args.seed)
        print(f"link cut -> safe-stop ({c['stopped']}/{c['cuts']} cuts): "
              f"p50 {c['cut_to_safe_stop_ms_p50']:.1f} ms, min {c['cut_to_safe_stop_ms_min']:.1f} ms, "
              f"max {c['cut_to_safe_stop_ms_max']:.1f} ms", flush=True)
        results["fuzz"] = f = fuzz(port, args.fuzz, args.seed)
    finally:
        results["emulator"] = e = stop_emulator(proc)
    f = results["fuzz"]
    bad = sum(v for k, v in e["counters"].items() if k.startswith("malformed_") or k == "foreign")
    print(f"fuzz: {f['sent_to_pc']} packets to the PC ({f['pc_dropped_malformed']} dropped as malformed), "
          f"{f['sent_to_controller']} to the emulator ({bad} dropped as malformed/foreign), "
          f"{f['link_lost_meanwhile']} watchdog stops meanwhile; "
          f"emulator exit code {e['returncode']}", flush=True)
    steal1 = cpu_steal_s()
    if steal0 is not None and steal1 is not None:
        wall = time.monotonic() - t0
        results["cpu_steal_s"] = steal1 - steal0
        share = (steal1 - steal0) / (wall * os.cpu_count()) * 100
        print(f"CPU steal time during the benchmark: {steal1 - steal0:.1f} s over {wall:.0f} s x "
              f"{os.cpu_count()} CPUs ({share:.1f} %)", flush=True)
    if args.out:
        args.out.write_text(json.dumps(results, indent=2))
        print(f"saved {args.out}")


if __name__ == "__main__":
    main()
