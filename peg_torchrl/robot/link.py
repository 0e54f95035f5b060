"""The PC end of the UDP link to the robot controller: :class:`ControllerLink`.

One command, one reply: :meth:`ControllerLink.exchange` sends a command with the next
sequence number and waits for the state that answers it (``echo_seq`` equal to that
number). In real-time mode commands leave on a 100 Hz schedule kept with the monotonic
clock; in lock-step mode the next one leaves as soon as the previous reply is in.

Receive rules (``docs/protocol.md``): datagrams from any address but the configured
controller are dropped (``foreign``); malformed, truncated, wrong-version or wrong-CRC
packets are dropped and counted by reason; a reply whose sequence number is not above the
last accepted one is a ``duplicate`` (equal) or ``out_of_order`` (lower); a reply to an
earlier command is ``stale``. All are dropped, none raises.

Watchdog: a command whose reply does not come within ``reply_timeout_s`` (1.5 periods by
default: a controller may answer up to the end of the period, and the loopback and the
scheduler need a margin beyond it) is sent again (at the next tick in real time). When no
valid reply has come for ``watchdog_periods`` control periods (3 × 10 ms), the link sends
safe-stop (``stop_repeats`` copies) and raises :class:`LinkLost`.

Authentication (``link.auth_key_file``): every command carries a truncated HMAC of the
pre-shared key over the command and the session number the controller sent with its
answer to START_LINK; a controller that does not say it checks them is refused.

Faults: :func:`fault_message` turns a reply in FAULT (its ``detail`` the reason), with
``SENSOR_FAULT``, or with the robot's servo power off or an alarm, into the one-line error
the env raises, naming what to check. A controller reporting ``COMMISSIONING`` (a
provisional force scale) is logged once per link.

Standard library only (no MuJoCo, no torch).
"""

from __future__ import annotations

import collections
import logging
import os
import select
import socket
import statistics
import sys
import threading
import time
import weakref
from collections import Counter
from dataclasses import dataclass, field
from typing import Optional

from peg_torchrl.robot.auth import load_key
from peg_torchrl.robot.config import LinkConfig, check_host, check_port
from peg_torchrl.robot.machine import cpu_steal_s
from peg_torchrl.robot.protocol import (
    CONFIG_FIELDS,
    RECEIVE_BUDGET,
    ZERO6,
    Command,
    ControllerState,
    Mode,
    PacketError,
    PacketType,
    State,
    Status,
    configure_command_values,
    decode,
    encode_command,
    fault_reason,
    next_seq,
    seq_newer,
)

log = logging.getLogger("peg_torchrl.hardware.link")
#: Accepted replies between two samples of the CPU steal time (a ~27 µs file read).
STEAL_SAMPLE_EVERY = 10
#: The link of this process that last opened a session with each controller (host, port):
#: a new link to it closes that one's session first (the controller keeps a session its
#: owner's until the session timeout, seconds, lapses).
_LINKED: weakref.WeakValueDictionary = weakref.WeakValueDictionary()
_LINKED_LOCK = threading.Lock()


class LinkError(RuntimeError):
    """The link cannot go on (a base class)."""


class LinkLost(LinkError):
    """No valid reply from the controller for the watchdog time: safe-stop was sent."""


class ControllerUnreachable(LinkLost):
    """The controller did not answer while the link was being opened."""


#: The default reply timeout, in control periods: the protocol lets a controller answer up to
#: one period after the command; half a period more is the PC's margin for the network and
#: the scheduler (replies at 9 ms of a 10 ms period otherwise lost the link now and then).
REPLY_TIMEOUT_PERIODS = 1.5


class ControllerRefused(LinkError):
    """The controller answered, but not as asked (a mismatched control period, an e-stop,
    a move to the start pose that did not finish in time, a FAULT naming its reason)."""


_FORCE_UNITS = 'docs/controller.md, "Force units"'
#: What the PC says of a FAULT, by reason (:data:`~peg_torchrl.robot.protocol.FAULT_REASONS`):
#: what happened, then what to check. :func:`fault_message` makes it one line.
FAULT_ADVICE = {
    "workspace": "stopped: the tip left its guarded box (env.controller.workspace_*): check the start "
                 "pose and the policy's forces",
    "tilt": "stopped: the tip tilted beyond its max_tilt_deg from the start pose (env.controller."
            "max_tilt_deg): check the peg's grip and the policy's torques",
    "measured_force": "stopped: the wrist sensor measured a force above its max_measured_force_n "
                      "(env.controller.max_measured_force_n): check for a jam or a collision",
    "measured_torque": "stopped: the wrist sensor measured a torque above its max_measured_torque_nm "
                       "(env.controller.max_measured_torque_nm): check for a jam or a collision",
    "sensor": "stopped: a measurement failed (SENSOR_FAULT: the wrist force/torque sensor or the robot's "
              "position read failed or gave a non-finite value): check the sensor, its cable and the "
              "controller's log",
    "platform": "stopped on a fault of its platform (a physics failure in a simulation; on a robot the "
                "controller's own): see the controller's log",
    "reference": "could not set the force reference (mpFcsSetReferenceForce failed): check the force-"
                 "control option and the controller's log",
    "impedance": "could not start impedance control (mpFcsStartImp failed): check the force-control "
                 "option, tool 1 and user frame 1, and the controller's log",
    "force_scale": "refused force control: its force scale is not set (controller setting counts_per_n / "
                   f"PEG_FCS_COUNTS_PER_N): measure it in commissioning mode ({_FORCE_UNITS})",
    "impedance_setting": "refused force control: an impedance coefficient is outside its range (controller "
                         "settings PEG_IMP_M, PEG_IMP_D, PEG_IMP_K): check them (docs/controller.md)",
    "tool_frame": "refused force control: its tool or user frame number is outside its range: teach the "
                  "peg tip as tool 1 and the hole frame as user frame 1 (docs/controller.md)",
    "force_disagrees": "stopped: settled under a steady push, the measured Fz does not balance the "
                       "reference, so its force scale (controller setting counts_per_n / "
                       f"PEG_FCS_COUNTS_PER_N) or the sensor is wrong: measure the scale again in "
                       f"commissioning mode ({_FORCE_UNITS})",
    "off_target": "stopped: the move to the start pose ended away from the RESET target: check the "
                  "taught hole frame (user frame 1) and tool 1, and that nothing blocks the move",
    "servo_off": "stopped: the robot's servo power is off: switch it on at the pendant, then reset",
    "alarm": "stopped: the robot controller has an alarm: read and clear it at the pendant, then reset",
    "move": "could not start the move to the start pose: check that the robot is in remote mode and that "
            "the start pose is reachable",
}


def fault_reason_of(st: State) -> Optional[str]:
    """Why the reply ``st`` says the controller cannot go on, a name of
    :data:`~peg_torchrl.robot.protocol.FAULT_REASONS`, or ``None``: a ``SENSOR_FAULT``
    (its pose and wrench are not measurements) is ``sensor``; a FAULT names its ``detail``;
    a servo power off or an alarm (which refuse RUN and RESET) is ``servo_off`` / ``alarm``."""
    if st.status & Status.SENSOR_FAULT:
        return "sensor"
    if st.state == ControllerState.FAULT or st.status & Status.FAULT:
        return fault_reason(st.detail)
    if st.status & Status.SERVO_OFF:
        return "servo_off"
    if st.status & Status.ALARM:
        return "alarm"
    return None


def fault_message(st: State) -> str:
    """The one-line error the PC raises for the reply ``st`` (see :func:`fault_reason_of`):
    what the controller did and what to check."""
    reason = fault_reason_of(st)
    advice = FAULT_ADVICE.get(reason)
    if advice is None:
        return f"the controller reports FAULT (reason {reason}): see the controller's log, then reset"
    return f"the controller {advice}"


def _percentile(values, q: float) -> Optional[float]:
    if not values:
        return None
    data = sorted(values)
    k = (len(data) - 1) * q / 100.0
    lo, hi = int(k), min(int(k) + 1, len(data) - 1)
    return data[lo] + (data[hi] - data[lo]) * (k - lo)


@dataclass
class LinkStats:
    """Counters and timing samples of a :class:`ControllerLink` (times in ns)."""

    sent: int = 0
    accepted: int = 0
    missed: int = 0  #: commands whose reply did not come in time (each is sent again)
    foreign: int = 0
    stale: int = 0
    duplicate: int = 0
    out_of_order: int = 0
    stop_acks: int = 0  #: replies to safe-stop packets (sent without waiting)
    malformed: Counter = field(default_factory=Counter)  #: by PacketError reason
    send_errors: int = 0
    overruns: int = 0  #: real-time sends over a period late (after a gap under 5 periods)
    safe_stops: int = 0
    links_lost: int = 0
    repeats: int = 0  #: RUN commands the link's thread repeated while the caller was late
    rtt_ns: collections.deque = field(default_factory=lambda: collections.deque(maxlen=100_000))
    lateness_ns: collections.deque = field(default_factory=lambda: collections.deque(maxlen=100_000))
    interval_ns: collections.deque = field(default_factory=lambda: collections.deque(maxlen=100_000))

    def dropped(self) -> int:
        return self.foreign + self.stale + self.duplicate + self.out_of_order + sum(self.malformed.values())

    def summary(self) -> dict:
        """Counters, round trip (µs: p50, p99, max), send jitter (µs: p99 of the lateness
        against the schedule, std of the send interval) and the achieved loop rate (Hz)."""
        rtt = [v / 1e3 for v in self.rtt_ns]
        late = [v / 1e3 for v in self.lateness_ns]
        iv = [v / 1e3 for v in self.interval_ns]
        return {
            "sent": self.sent, "accepted": self.accepted, "missed": self.missed, "foreign": self.foreign,
            "stale": self.stale, "duplicate": self.duplicate, "out_of_order": self.out_of_order,
            "stop_acks": self.stop_acks, "malformed": dict(self.malformed), "send_errors": self.send_errors,
            "overruns": self.overruns, "safe_stops": self.safe_stops, "links_lost": self.links_lost,
            "repeats": self.repeats,
            "rtt_us_p50": _percentile(rtt, 50), "rtt_us_p99": _percentile(rtt, 99),
            "rtt_us_max": max(rtt) if rtt else None,
            "lateness_us_p99": _percentile(late, 99),
            "interval_us_std": statistics.pstdev(iv) if len(iv) > 1 else None,
            "loop_rate_hz": 1e6 / statistics.fmean(iv) if iv else None,
        }


class ControllerLink:
    """UDP client of the controller at ``host:port``.

    Args:
        host, port: the controller (an IPv4 address: replies from anywhere else are dropped).
        period_s: the control period (s), 0.01 for 100 Hz.
        config: :class:`LinkConfig` (local address, real-time or lock-step, timeouts).

    Use :meth:`open` (or ``with``), then :meth:`start`, :meth:`exchange`, :meth:`close`.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 10040, period_s: float = 0.01,
                 config: Optional[LinkConfig] = None):
        check_host("host", host)
        check_port("port", port)
        if not period_s > 0:
            raise ValueError(f"period_s={period_s!r} is invalid: expected > 0 s")
        self.host, self.port, self.period_s = host, int(port), float(period_s)
        self.config = config or LinkConfig()
        self._key = None if self.config.auth_key_file is None else load_key(self.config.auth_key_file,
                                                                              "link.auth_key_file")
        self._session = 0  #: the controller's session number (from its answer to START_LINK)
        self._warned_commissioning = False  #: COMMISSIONING is logged once per link
        self._last_mode: Optional[Mode] = None  #: of the last command sent (an idle link: HOLD, ...)
        self.reply_timeout_s = self.config.reply_timeout_s or REPLY_TIMEOUT_PERIODS * self.period_s
        self.watchdog_s = self.config.watchdog_periods * self.period_s
        self._spin_ns = int(self.config.reply_spin_s * 1e9)
        self.stats = LinkStats()
        self.stats.rtt_ns = collections.deque(maxlen=self.config.rtt_window)
        self.stats.lateness_ns = collections.deque(maxlen=self.config.rtt_window)
        self.stats.interval_ns = collections.deque(maxlen=self.config.rtt_window)
        self.sock: Optional[socket.socket] = None
        self.started = False
        self.last_state: Optional[State] = None
        self.lost_at_ns: Optional[int] = None  #: monotonic time the watchdog fired
        self._seq = 0
        self._last_reply_seq = -1
        self._last_good_ns: Optional[int] = None
        self._next_tick_ns: Optional[int] = None
        self._last_send_ns: Optional[int] = None
        self._stop_seqs: set[int] = set()
        # the hold-on thread (hold_periods > 0): one lock for the socket, one condition for
        # the requests between the caller and the thread
        self._pumping = bool(self.config.realtime and self.config.hold_periods)
        self._lock = threading.RLock()
        self._cv = threading.Condition()
        self._pump: Optional[threading.Thread] = None
        self._pump_stop = False
        self._request: Optional[tuple] = None
        self._reply: Optional[State] = None
        self._error: Optional[Exception] = None
        self._pending_error: Optional[Exception] = None
        self._armed = False
        self._repeats = 0
        self._last_run = ZERO6
        self._steal_mark: tuple[int, Optional[float]] = (time.monotonic_ns(), cpu_steal_s())

    # --- socket --------------------------------------------------------------------
    def open(self) -> ControllerLink:
        if self.sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind((self.config.bind_host, self.config.bind_port))
            except OSError as e:
                sock.close()
                raise LinkError(f"cannot bind the link socket to {self.config.bind_host}:"
                                f"{self.config.bind_port} ({e})") from None
            sock.setblocking(False)
            self.sock = sock
        return self

    @property
    def local_address(self) -> tuple[str, int]:
        if self.sock is None:
            raise LinkError("the link is not open: call open() first")
        return self.sock.getsockname()

    def close(self) -> None:
        """Send STOP_LINK (once, without waiting) and close the socket."""
        self._stop_pump()
        if self.sock is None:
            return
        if self.started:
            self._send(Mode.STOP_LINK)
        self.started = False
        self.sock.close()
        self.sock = None

    def __enter__(self) -> ControllerLink:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- sending and receiving -------------------------------------------------------
    def _send(self, mode: Mode, wrench=ZERO6, start_pose=ZERO6) -> tuple[int, int]:
        self._seq = next_seq(self._seq)
        self._last_mode = mode
        t = time.monotonic_ns()
        session = 0 if mode == Mode.START_LINK else self._session
        data = encode_command(Command(self._seq, mode, wrench, start_pose, t), self._key, session)
        try:
            self.sock.sendto(data, (self.host, self.port))
        except OSError as e:
            self.stats.send_errors += 1
            log.debug("link: send to %s:%d failed: %s", self.host, self.port, e)
        self.stats.sent += 1
        return self._seq, t

    def _classify(self, data: bytes, addr, seq: int) -> Optional[State]:
        """The reply to command ``seq`` in ``data`` from ``addr``, or None (counted)."""
        s = self.stats
        if addr[0] != self.host or addr[1] != self.port:
            s.foreign += 1
            return None
        try:
            st = decode(data, expect=PacketType.STATE)
        except PacketError as e:
            s.malformed[e.reason] += 1
            return None
        if st.seq == self._last_reply_seq:
            s.duplicate += 1
            return None
        if not seq_newer(st.seq, self._last_reply_seq):
            s.out_of_order += 1
            return None
        if st.echo_seq != seq:
            if st.echo_seq in self._stop_seqs:
                self._stop_seqs.discard(st.echo_seq)
                s.stop_acks += 1
            else:
                s.stale += 1
            return None
        return st

    def _drain(self, seq: int, deadline_ns: Optional[int] = None) -> Optional[State]:
        """Read the waiting datagrams, at most :data:`RECEIVE_BUDGET` and not past
        ``deadline_ns``; return the reply to ``seq`` if one is among them. A flood of junk
        therefore never holds the caller beyond its deadline (the watchdog's)."""
        found = None
        for _ in range(RECEIVE_BUDGET):
            if deadline_ns is not None and found is None and time.monotonic_ns() >= deadline_ns:
                return found
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return found
            except OSError as e:  # e.g. an ICMP error reported on the socket
                self.stats.send_errors += 1
                log.debug("link: receive error: %s", e)
                continue
            st = self._classify(data, addr, seq)
            if st is not None and found is None:
                self._last_reply_seq = st.seq
                found = st
                # keep reading: duplicates already queued are counted now, not in the next step
        return found

    def _wait_reply(self, seq: int, deadline_ns: int) -> Optional[State]:
        if self.config.realtime and self._spin_ns:
            # poll first: the reply usually comes within a millisecond, and waking from
            # select costs a scheduler round trip (long on a virtual machine)
            end = min(deadline_ns, time.monotonic_ns() + self._spin_ns)
            while time.monotonic_ns() < end:
                st = self._drain(seq, deadline_ns)
                if st is not None:
                    return st
        while True:
            st = self._drain(seq, deadline_ns)
            if st is not None:
                return st
            remaining = (deadline_ns - time.monotonic_ns()) / 1e9
            if remaining <= 0:
                return None
            select.select([self.sock], [], [], remaining)

    def _pace(self) -> None:
        """Real time: sleep until the next tick of the 100 Hz schedule."""
        period_ns = int(round(self.period_s * 1e9))
        now = time.monotonic_ns()
        if self._next_tick_ns is None or now - self._next_tick_ns > period_ns:
            if self._last_send_ns is not None and now - self._last_send_ns < 5 * period_ns:
                self.stats.overruns += 1  # a late loop; a longer gap is an idle link
            self._next_tick_ns = now
        else:
            while True:
                delay = (self._next_tick_ns - time.monotonic_ns()) / 1e9
                if delay <= 0:
                    break
                time.sleep(delay)
        self.stats.lateness_ns.append(max(0, time.monotonic_ns() - self._next_tick_ns))
        self._next_tick_ns += period_ns

    # --- public API ----------------------------------------------------------------
    def exchange(self, mode: Mode, wrench=ZERO6, start_pose=ZERO6) -> State:
        """Send ``mode`` (with ``wrench`` N/N·m, ``start_pose`` mm/deg) until its reply
        comes; raise :class:`LinkLost` after the watchdog time without a valid reply.

        In real time with ``hold_periods`` > 0, RUN commands go through the link's own
        thread, which keeps the 100 Hz schedule while the caller is late: it repeats the
        last RUN wrench for up to ``hold_periods`` periods (``stats.repeats``), then sends
        nothing, and the controller's watchdog holds the robot."""
        if not self._pumping:  # the 100 Hz path without the thread: no locking at all
            return self._exchange(mode, wrench, start_pose)
        self._raise_pending()
        if mode == Mode.RUN:
            return self._pumped_run(tuple(float(v) for v in wrench))
        self._disarm()
        with self._lock:
            return self._exchange(mode, wrench, start_pose)

    # --- the hold-on thread (hold_periods > 0, real time) ---------------------------------
    def _raise_pending(self) -> None:
        with self._cv:
            error, self._pending_error = self._pending_error, None
        if error is not None:
            raise error

    def _disarm(self) -> None:
        with self._cv:
            self._armed = False

    def _pumped_run(self, wrench: tuple) -> State:
        if self._pump is None or not self._pump.is_alive():
            # the thread must get the interpreter within a fraction of a period of its tick
            sys.setswitchinterval(min(sys.getswitchinterval(), 0.001))
            self._pump_stop = False
            self._pump = threading.Thread(target=self._pump_loop, name="peg-link", daemon=True)
            self._pump.start()
        with self._cv:
            self._request, self._reply, self._error = wrench, None, None
            self._cv.notify_all()
            while self._reply is None and self._error is None:
                self._cv.wait()
            reply, error = self._reply, self._error
            self._reply = self._error = None
        if error is not None:
            raise error
        return reply

    def _pump_loop(self) -> None:
        """Serve RUN requests at the schedule's ticks; between them repeat the last RUN
        wrench, at most ``hold_periods`` times in a row, while armed (an episode runs)."""
        hold = self.config.hold_periods
        priority = self.config.thread_priority
        if priority is not None:
            try:  # this thread only: the caller's threads keep the normal scheduler
                os.sched_setscheduler(threading.get_native_id(), os.SCHED_FIFO,
                                      os.sched_param(priority))
            except (AttributeError, OSError) as e:
                log.warning("link: cannot run the link's thread under SCHED_FIFO priority %d (%s): it "
                            "runs at the normal priority", priority, e)
        while not self._pump_stop:
            with self._cv:
                if self._request is None and not (self._armed and self._repeats < hold):
                    self._cv.wait(timeout=self.period_s)
                    continue
                own = self._request is not None
            with self._lock:
                with self._cv:  # re-checked under the lock: a HOLD may have disarmed it meanwhile
                    if own and self._pending_error is not None:
                        # a repeat lost the link before this request came up: it gets that error
                        # and is not sent
                        self._error, self._pending_error, self._request = self._pending_error, None, None
                        self._cv.notify_all()
                        continue
                    if own:
                        wrench, self._request, self._repeats = self._request, None, 0
                    elif self._armed and self._repeats < hold and self._request is None:
                        wrench = self._last_run
                        self._repeats += 1
                    else:
                        continue
                try:
                    st = self._exchange(Mode.RUN, wrench)
                except LinkError as e:
                    with self._cv:
                        self._armed = False
                        if own:
                            self._error = e
                        else:
                            self._pending_error = e  # raised at the caller's next command
                        self._cv.notify_all()
                    continue
            with self._cv:
                self._armed, self._last_run = True, wrench
                if own:
                    self._reply = st
                    self._cv.notify_all()
                else:
                    self.stats.repeats += 1

    def _stop_pump(self) -> None:
        self._pump_stop = True
        with self._cv:
            self._armed = False
            self._cv.notify_all()
        if self._pump is not None and self._pump is not threading.current_thread():
            self._pump.join(timeout=1.0)
        self._pump = None

    def _exchange(self, mode: Mode, wrench=ZERO6, start_pose=ZERO6) -> State:
        if self.sock is None:
            raise LinkError("the link is not open: call open() first")
        first_ns = None
        period_ns = int(round(self.period_s * 1e9))
        while True:
            if self.config.realtime:
                self._pace()
            seq, t_sent = self._send(mode, wrench, start_pose)
            if self._last_send_ns is not None and t_sent - self._last_send_ns < 5 * period_ns:
                self.stats.interval_ns.append(t_sent - self._last_send_ns)
            self._last_send_ns = t_sent
            if first_ns is None:
                first_ns = t_sent
                if self._last_good_ns is None or t_sent - self._last_good_ns > period_ns + \
                        self.reply_timeout_s * 1e9:
                    self._last_good_ns = t_sent  # after an idle gap the watchdog starts now
            watchdog_ns = self._last_good_ns + int(self.watchdog_s * 1e9)
            deadline = min(t_sent + int(self.reply_timeout_s * 1e9), watchdog_ns)
            st = self._wait_reply(seq, deadline)
            now = time.monotonic_ns()
            if st is not None:
                self.stats.accepted += 1
                self.stats.rtt_ns.append(now - t_sent)
                self._last_good_ns = now
                self.last_state = st
                if st.status & Status.COMMISSIONING and not self._warned_commissioning:
                    self._warn_commissioning()
                if self.stats.accepted % STEAL_SAMPLE_EVERY == 1:
                    self._steal_mark = (now, cpu_steal_s())
                return st
            self.stats.missed += 1
            if now >= watchdog_ns:
                self.lost_at_ns = now
                self.stats.links_lost += 1
                self.safe_stop()
                silent = (now - self._last_good_ns) / 1e6
                raise LinkLost(
                    f"link to the controller {self.host}:{self.port} lost: no valid reply for "
                    f"{silent:.1f} ms (watchdog {self.config.watchdog_periods} periods of "
                    f"{self.period_s * 1e3:g} ms); safe-stop sent. Link counters: "
                    f"{ {k: v for k, v in self.summary_counters().items() if v} }" + self._steal_note(now))

    def _warn_commissioning(self) -> None:
        self._warned_commissioning = True
        log.warning("link: the controller %s:%d is in commissioning mode (COMMISSIONING): its force scale is "
                    "provisional and the applied force is capped (%s); measure the scale before running "
                    "episodes", self.host, self.port, _FORCE_UNITS)

    def _steal_note(self, now_ns: int) -> str:
        """A sentence on the CPU steal time since the last sample (a few replies before the
        loss), when there was any: the machine, not the link, then stalled."""
        t_mark, steal_mark = self._steal_mark
        steal_now = cpu_steal_s()
        if steal_mark is None or steal_now is None or steal_now - steal_mark < 0.005:
            return ""
        stolen_ms = (steal_now - steal_mark) * 1e3
        return (f". This machine's CPUs were descheduled by its host for {stolen_ms:.0f} "
                f"ms (CPU steal time, all CPUs) in the last {(now_ns - t_mark) / 1e6:.0f} ms: on a virtual "
                "machine nothing runs then, neither this loop nor a local emulator; drive a robot from a "
                "machine without steal time")

    def summary_counters(self) -> dict:
        s = self.stats
        return {"sent": s.sent, "accepted": s.accepted, "missed": s.missed, "foreign": s.foreign,
                "stale": s.stale, "duplicate": s.duplicate, "out_of_order": s.out_of_order,
                "malformed": sum(s.malformed.values())}

    def safe_stop(self) -> None:
        """Send SAFE_STOP ``stop_repeats`` times without waiting for replies."""
        self._disarm()
        if self.sock is None:
            return
        self.stats.safe_stops += 1
        log.error("link: SAFE-STOP sent to the controller %s:%d", self.host, self.port)
        for _ in range(self.config.stop_repeats):
            seq, _ = self._send(Mode.SAFE_STOP)
            self._stop_seqs.add(seq)

    def configure(self, values) -> State:
        """Send the controller's own limits (a mapping of
        :data:`~peg_torchrl.robot.protocol.CONFIG_FIELDS`) in a CONFIGURE; raise
        :class:`ControllerRefused` naming the setting it refused (above its compile-time
        maxima)."""
        wrench, start_pose = configure_command_values(values)
        st = self.exchange(Mode.CONFIGURE, wrench, start_pose)
        if st.status & Status.CONFIG_REFUSED:
            name = CONFIG_FIELDS[st.detail - 1] if 1 <= st.detail <= len(CONFIG_FIELDS) else f"#{st.detail}"
            value = values[name] if name in values else "?"
            raise ControllerRefused(
                f"the controller {self.host}:{self.port} refused the configuration: {name}={value!r} is "
                "outside its compile-time maxima (controller/include/peg/limits.h; env.controller)")
        return st

    @property
    def last_good_ns(self) -> Optional[int]:
        """Monotonic time (ns) of the last valid reply (or of the first send after an idle
        gap): the watchdog counts from it; :attr:`lost_at_ns` minus it is the stop latency."""
        return self._last_good_ns

    @property
    def authenticated(self) -> bool:
        """Whether this link authenticates its commands (``link.auth_key_file`` is set)."""
        return self._key is not None

    def _check_authentication(self, st: State) -> None:
        """Refuse a controller whose answer to START_LINK shows the two ends disagree on the key."""
        where = f"the controller {self.host}:{self.port}"
        if st.status & Status.AUTH_FAILED:
            if self._key is None:
                raise ControllerRefused(
                    f"{where} takes only authenticated commands: set env.link.auth_key_file to a file "
                    "holding the controller's key (docs/protocol.md, Authentication)")
            raise ControllerRefused(
                f"{where} refused the key in link.auth_key_file={self.config.auth_key_file!r}: the two "
                "ends hold different keys")
        if self._key is not None and not st.status & Status.AUTH_REQUIRED:
            raise ControllerRefused(
                f"{where} does not check authenticated commands, but link.auth_key_file is set: give the "
                "controller the same key (or unset auth_key_file on a link that crosses no shared network)")

    def start(self) -> State:
        """Open the link (START_LINK, resent every period) and check the controller's
        control period. Raises :class:`ControllerUnreachable` if no reply comes within
        ``connect_timeout_s``, :class:`ControllerRefused` on a mismatched period."""
        self._disarm()
        with self._lock:
            return self._start()

    def _idle(self) -> bool:
        """Whether this link drives no episode now: its last command held the robot (HOLD,
        SAFE_STOP, STOP_LINK), or it has sent nothing for its watchdog time."""
        if not self.started or self.sock is None:
            return True
        if self._last_mode in (Mode.HOLD, Mode.SAFE_STOP, Mode.STOP_LINK):
            return True
        return self._last_send_ns is None or time.monotonic_ns() - self._last_send_ns > self.watchdog_s * 1e9

    def _hand_over(self) -> None:
        """Another link of this process opens to the same controller while this one is idle:
        close this one's session (STOP_LINK, once, without waiting), which the controller
        would otherwise keep for its session timeout. Its next :meth:`start` links again."""
        self._stop_pump()
        with self._lock:
            if self.sock is not None and self.started:
                self._send(Mode.STOP_LINK)
                log.debug("link: %s:%d handed over to another link of this process", self.host, self.port)
            self.started = False

    def _take_over(self) -> None:
        """Close the session of an idle link of this process to the same controller (a
        previous env's: the trainer's after its episodes, before its evaluation's)."""
        with _LINKED_LOCK:
            previous = _LINKED.get((self.host, self.port))
            if previous is None or previous is self or not previous._idle():
                return
        previous._hand_over()

    def _start(self) -> State:
        self.open()
        self._take_over()
        self._last_reply_seq = -1
        self._session = 0
        deadline = time.monotonic_ns() + int(self.config.connect_timeout_s * 1e9)
        tries = 0
        st = refused = None
        while time.monotonic_ns() < deadline:
            seq, t_sent = self._send(Mode.START_LINK)
            tries += 1
            wait_ns = int(max(self.reply_timeout_s, self.period_s) * 1e9)
            st = self._wait_reply(seq, min(deadline, t_sent + wait_ns))
            if st is not None:
                self._check_authentication(st)
            if st is not None and st.status & Status.REFUSED:
                # another sender's live session: it is ours once that sender has been silent
                # for the controller's session timeout (a previous env of this process, a
                # restarted PC)
                refused, st = st, None
                time.sleep(self.period_s)
                self._take_over()  # this process's, once it is idle
                continue
            if st is not None:
                break
        if st is None and refused is not None:
            raise ControllerRefused(
                f"the controller {self.host}:{self.port} refused the link for "
                f"{self.config.connect_timeout_s:g} s: a live session belongs to another sender (another "
                "PC, or a process of this one still driving it); it is taken over only after that "
                "sender has been silent for the controller's session timeout (2 s by default)")
        if st is None:
            raise ControllerUnreachable(
                f"the controller {self.host}:{self.port} did not answer within "
                f"{self.config.connect_timeout_s:g} s (START_LINK sent {tries} times from "
                f"{self.local_address[0]}:{self.local_address[1]}): is the controller program (or "
                f"peg-robot-emulator port={self.port}) running, and are env.host/env.port right?")
        self.stats.accepted += 1
        self._last_good_ns = time.monotonic_ns()
        self.last_state = st
        self._session = st.session
        if st.status & Status.COMMISSIONING and not self._warned_commissioning:
            self._warn_commissioning()
        expected_us = int(round(self.period_s * 1e6))
        if st.period_us != expected_us:
            raise ControllerRefused(
                f"the controller's control period {st.period_us} µs is invalid: expected {expected_us} µs "
                f"(env task.episode.control_timestep_s={self.period_s:g} s)")
        log.log(logging.DEBUG if self.started else logging.INFO, "link: connected to the controller %s:%d "
                "from %s:%d", self.host, self.port, *self.local_address)
        self.started = True
        with _LINKED_LOCK:
            _LINKED[(self.host, self.port)] = self
        return st
