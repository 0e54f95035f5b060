"""ControllerLink through real UDP sockets on 127.0.0.1 against a scripted fake controller:
sequence rules, spoofed sender, fuzzed replies, watchdog, unreachable controller, pacing."""

import random
import socket
import sys
import threading
import time

import pytest
from realtime_peers import fake_controller_process

from peg_torchrl.robot.config import LinkConfig
from peg_torchrl.robot.link import ControllerLink, ControllerRefused, ControllerUnreachable, LinkLost
from peg_torchrl.robot.protocol import (
    ControllerState,
    Mode,
    PacketType,
    State,
    decode,
    encode_state,
)


class FakeController:
    """Answers each command with ``script(cmd, reply)`` -> list of datagrams (bytes) or
    (bytes, socket) pairs to send back; ``reply(cmd)`` builds the proper answer."""

    def __init__(self, script=None, period_us=10_000):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.script = script or (lambda cmd, reply: [reply(cmd)])
        self.period_us = period_us
        self.commands = []
        self.seq = 0
        self.silent = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    @property
    def port(self):
        return self.sock.getsockname()[1]

    def reply(self, cmd, seq=None, echo=None):
        if seq is None:
            self.seq += 1
            seq = self.seq
        return encode_state(State(seq=seq, echo_seq=cmd.seq if echo is None else echo,
                                  state=ControllerState.RUNNING, pose=(0.0, 0.0, float(cmd.seq), 0, 0, 0),
                                  period_us=self.period_us, t_echo_ns=cmd.t_send_ns))

    def _serve(self):
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            cmd = decode(data, expect=PacketType.COMMAND)
            self.commands.append((time.monotonic_ns(), cmd))
            if self.silent.is_set():
                continue
            for item in self.script(cmd, self.reply):
                data, sock = item if isinstance(item, tuple) else (item, self.sock)
                sock.sendto(data, addr)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


REALTIME = LinkConfig(realtime=True)


def lockstep(**kw):
    return LinkConfig(realtime=False, **kw)


def test_exchange_and_round_trip():
    with FakeController() as ctl, ControllerLink("127.0.0.1", ctl.port, 0.01, lockstep()) as link:
        st = link.start()
        assert st.state == ControllerState.RUNNING and ctl.commands[0][1].mode == Mode.START_LINK
        for i in range(20):
            st = link.exchange(Mode.RUN, (0.0, 0.0, -float(i), 0.0, 0.0, 0.0))
            assert st.echo_seq == ctl.commands[-1][1].seq and ctl.commands[-1][1].wrench[2] == -float(i)
        s = link.stats.summary()
        assert s["accepted"] == 21 and s["missed"] == 0 and s["rtt_us_p50"] > 0
        assert link.local_address[0] == "127.0.0.1"


def test_stale_duplicate_and_out_of_order_replies_are_dropped():
    def script(cmd, reply):
        if cmd.mode != Mode.RUN:
            return [reply(cmd)]
        stale = reply(cmd, echo=cmd.seq - 1)  # answers an earlier command
        good = reply(cmd)
        old = reply(cmd, seq=1)  # a lower sequence number than the last accepted
        return [stale, good, good, old]

    with FakeController(script) as ctl, ControllerLink("127.0.0.1", ctl.port, 0.01, lockstep()) as link:
        link.start()
        seqs = []
        for _ in range(10):
            st = link.exchange(Mode.RUN)
            seqs.append(st.seq)
        time.sleep(0.05)
        link.exchange(Mode.HOLD)  # collects what was still queued
        s = link.stats
        assert seqs == sorted(seqs) and len(set(seqs)) == 10
        assert s.stale >= 10 and s.duplicate >= 10 and s.out_of_order >= 10 and s.missed == 0


def test_spoofed_sender_is_dropped_and_counted():
    spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    spoofer.bind(("127.0.0.1", 0))

    def script(cmd, reply):  # a well-formed reply with the right echo, from another port, first
        fake = encode_state(State(seq=10**6 + cmd.seq, echo_seq=cmd.seq, state=ControllerState.RUNNING,
                                  pose=(99.0,) * 6, t_echo_ns=cmd.t_send_ns))
        return [(fake, spoofer), reply(cmd)]

    try:
        with FakeController(script) as ctl, ControllerLink("127.0.0.1", ctl.port, 0.01, lockstep()) as link:
            link.start()
            for _ in range(30):
                st = link.exchange(Mode.RUN)
                assert st.pose[0] == 0.0  # never the spoofed state
            assert link.stats.foreign >= 25 and link.stats.accepted == 31
    finally:
        spoofer.close()


def test_fuzzed_replies_never_crash_the_link():
    rng = random.Random(2)
    good_len = len(encode_state(State(seq=1, echo_seq=1, state=ControllerState.RUNNING)))
    n_junk = 0

    def script(cmd, reply):
        nonlocal n_junk
        out = []
        for _ in range(20):
            if rng.random() < 0.5:
                out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 400))))
            else:
                out.append(reply(cmd)[: rng.randrange(good_len)])  # truncated
            n_junk += 1
        return [*out, reply(cmd)]

    config = lockstep(watchdog_periods=100, reply_timeout_s=1.0)
    with FakeController(script) as ctl, ControllerLink("127.0.0.1", ctl.port, 0.01, config) as link:
        link.start()
        for _ in range(499):
            link.exchange(Mode.RUN)
        assert n_junk >= 10_000 and link.stats.missed == 0
        assert sum(link.stats.malformed.values()) == n_junk and link.stats.accepted == 500


@pytest.mark.realtime
def test_watchdog_sends_safe_stop_and_raises_link_lost():
    # the controller in its own process, silent after START_LINK and 5 RUNs: the time from
    # its last answer to the PC's safe-stop is the link's watchdog, not thread scheduling
    with fake_controller_process(silent_after=6) as ctl, \
            ControllerLink("127.0.0.1", ctl.port, 0.01, REALTIME) as link:
        link.start()
        for _ in range(5):
            link.exchange(Mode.RUN)
        lost = r"no valid reply for .* ms \(watchdog 3 periods of 10 ms\); safe-stop"
        with pytest.raises(LinkLost, match=lost):
            for _ in range(100):
                link.exchange(Mode.RUN)
        silent_ms = (link.lost_at_ns - link.last_good_ns) / 1e6
        assert 30.0 <= silent_ms <= 45.0, silent_ms  # never early; 30 ms watchdog + scheduling slack
        time.sleep(0.05)
        assert link.stats.safe_stops == 1
    assert ctl.stdout.count("safe_stop") == 3  # stop_repeats copies reached the controller


@pytest.mark.parametrize("stolen_s", [0.0, 0.12])
def test_link_lost_names_cpu_steal_time_of_the_machine(monkeypatch, stolen_s):
    # A host that deschedules this (virtual) machine stalls loop and emulator alike: the
    # LinkLost message says so when the steal time grew around the loss, and only then.
    from peg_torchrl.robot import link as link_module

    steal = [100.0]
    monkeypatch.setattr(link_module, "cpu_steal_s", lambda: steal[0])
    with FakeController() as ctl, ControllerLink("127.0.0.1", ctl.port, 0.01, lockstep()) as link:
        link.start()
        for _ in range(3):
            link.exchange(Mode.RUN)
        ctl.silent.set()
        steal[0] += stolen_s
        with pytest.raises(LinkLost) as err:
            for _ in range(100):
                link.exchange(Mode.RUN)
    if stolen_s:
        assert "descheduled by its host for 120 ms (CPU steal time" in str(err.value)
    else:
        assert "steal" not in str(err.value)


def test_cpu_steal_time_reads_on_linux():
    from peg_torchrl.robot.machine import cpu_steal_s

    value = cpu_steal_s()
    if sys.platform.startswith("linux"):
        assert isinstance(value, float) and value >= 0.0
    else:
        assert value is None


def test_unreachable_controller_is_a_clear_error_in_bounded_time():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]  # bound, never answers
    try:
        link = ControllerLink("127.0.0.1", port, 0.01, LinkConfig(connect_timeout_s=0.3))
        t = time.monotonic()
        with pytest.raises(ControllerUnreachable, match=f"127.0.0.1:{port} did not answer within 0.3 s"):
            link.start()
        assert time.monotonic() - t < 1.0
        link.close()
    finally:
        probe.close()


def test_mismatched_control_period_is_refused():
    with FakeController(period_us=20_000) as ctl, \
            ControllerLink("127.0.0.1", ctl.port, 0.01, lockstep()) as link:
        with pytest.raises(ControllerRefused, match="period 20000 µs is invalid: expected 10000 µs"):
            link.start()


@pytest.mark.realtime
def test_realtime_loop_runs_at_100_hz():
    # the controller in its own process: a thread here would share the interpreter lock with
    # the loop this test times
    with fake_controller_process() as ctl, ControllerLink("127.0.0.1", ctl.port, 0.01, REALTIME) as link:
        link.start()
        t = time.monotonic()
        for _ in range(50):
            link.exchange(Mode.RUN)
        wall = time.monotonic() - t
        s = link.stats.summary()
        assert 0.45 <= wall <= 0.75, wall
        assert 85.0 <= s["loop_rate_hz"] <= 102.0, s["loop_rate_hz"]


@pytest.mark.realtime
def test_late_loop_counts_an_overrun_and_an_idle_gap_does_not():
    with fake_controller_process() as ctl, ControllerLink("127.0.0.1", ctl.port, 0.01, REALTIME) as link:
        link.start()
        for _ in range(3):
            link.exchange(Mode.RUN)
        time.sleep(0.025)  # the caller took 2.5 periods
        link.exchange(Mode.RUN)
        assert link.stats.overruns == 1
        time.sleep(0.2)  # idle between episodes
        link.exchange(Mode.HOLD)
        assert link.stats.overruns == 1


def test_bad_addresses_are_refused():
    with pytest.raises(ValueError, match="host='robot.local' is invalid: expected an IPv4"):
        ControllerLink("robot.local", 10040)
    with pytest.raises(ValueError, match="port=0 is invalid"):
        ControllerLink("127.0.0.1", 0)


def test_reply_polling_setting_is_validated_and_lock_step_does_not_poll(monkeypatch):
    with pytest.raises(ValueError, match=r"link.reply_spin_s=-0.001 is invalid: expected >= 0 s"):
        LinkConfig(reply_spin_s=-0.001)
    with FakeController() as ctl, ControllerLink("127.0.0.1", ctl.port, 0.01, lockstep()) as link:
        link.start()
        drains = []
        drain = link._drain
        monkeypatch.setattr(link, "_drain",
                            lambda seq, deadline_ns=None: drains.append(seq) or drain(seq, deadline_ns))
        link.exchange(Mode.HOLD)
        assert len(drains) <= 3  # lock-step waits in select: a read or two, no polling loop


def test_a_flood_of_junk_cannot_hold_the_pcs_receive_loop_past_its_deadline():
    """300 junk datagrams queued from the controller's own address (what a flood keeps up):
    one receive pass reads at most RECEIVE_BUDGET of them before it looks at its deadline,
    so the watchdog's deadline is checked while the flood goes on, on real sockets."""
    from peg_torchrl.robot.protocol import RECEIVE_BUDGET

    with FakeController() as ctl, ControllerLink("127.0.0.1", ctl.port, 0.01, lockstep()) as link:
        link.start()
        ctl.silent.set()
        for _ in range(300):
            ctl.sock.sendto(bytes(212), link.local_address)
        time.sleep(0.05)
        before = sum(link.stats.malformed.values())
        assert link._drain(seq=10**6, deadline_ns=time.monotonic_ns()) is None
        assert sum(link.stats.malformed.values()) - before == 0  # the deadline had passed: no read
        link._drain(seq=10**6, deadline_ns=time.monotonic_ns() + 10**9)
        assert sum(link.stats.malformed.values()) - before == RECEIVE_BUDGET  # a bounded pass


@pytest.mark.realtime
def test_a_controller_answering_at_9_ms_of_10_never_loses_the_link():
    """The spec lets the controller answer up to the period; the PC's reply timeout (1.5
    periods) leaves a margin, so 2 s at 100 Hz against a controller (its own process) that
    answers 9 ms after each command lose nothing (with one period: lost now and then)."""
    with fake_controller_process(delay_s=0.009) as ctl, \
            ControllerLink("127.0.0.1", ctl.port, 0.01, REALTIME) as link:
        link.start()
        for _ in range(200):
            link.exchange(Mode.RUN)
        assert link.stats.links_lost == 0 and link.reply_timeout_s == pytest.approx(0.015)
