"""``FaultProxy``: a UDP proxy that damages the link on purpose (a test and benchmark tool).

Put it between the PC and the controller: the PC sends to :attr:`FaultProxy.address`,
the proxy forwards to the controller from its own socket and sends the replies back to
the PC from :attr:`address`. Each direction has its own :class:`FaultConfig`: drop,
duplicate, reorder (hold a packet back and send it after the next one), corrupt (flip
one bit), truncate (cut the datagram short), and delay, each with a probability drawn
from a seeded RNG; :meth:`FaultProxy.cut` drops everything until :meth:`FaultProxy.restore`.

Standard library only.
"""

from __future__ import annotations

import heapq
import itertools
import random
import select
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Optional

from peg_torchrl.robot.serving import Serving


@dataclass
class FaultConfig:
    """Fault probabilities (0..1) for one direction; ``delay_s`` is the added delay (s) of
    a delayed packet; a reordered packet waits at most ``reorder_hold_s`` for the next."""

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    truncate: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.02
    reorder_hold_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "reorder", "corrupt", "truncate", "delay"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name}={value!r} is invalid: expected a probability in [0, 1]")
        for name in ("delay_s", "reorder_hold_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}={getattr(self, name)!r} is invalid: expected >= 0 s")


class FaultProxy(Serving):
    """A lossy UDP proxy in front of the controller at ``upstream``.

    Args:
        upstream: (host, port) of the controller (or emulator).
        to_controller, to_pc: :class:`FaultConfig` per direction (``None``: a perfect link).
        seed: seeds the fault RNG.
        listen: local address the PC sends to (port 0: a free port).
    """

    thread_name = "fault-proxy"

    def __init__(self, upstream: tuple[str, int], to_controller: Optional[FaultConfig] = None,
                 to_pc: Optional[FaultConfig] = None, seed: int = 0,
                 listen: tuple[str, int] = ("127.0.0.1", 0)):
        self.upstream = (upstream[0], int(upstream[1]))
        self.faults = {"up": to_controller or FaultConfig(), "down": to_pc or FaultConfig()}
        self.rng = random.Random(seed)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(listen)
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind((listen[0], 0))
        for s in (self.front, self.back):
            s.setblocking(False)
        self.client: Optional[tuple] = None
        self.counts: Counter = Counter()
        self.cut_at_ns: Optional[int] = None
        self._cut = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._queue: list = []  # (due_ns, order, direction, data)
        self._order = itertools.count()
        self._held: dict[str, Optional[tuple]] = {"up": None, "down": None}  # (data, held_at_ns)

    @property
    def address(self) -> tuple[str, int]:
        return self.front.getsockname()

    def set_faults(self, to_controller: Optional[FaultConfig] = None,
                   to_pc: Optional[FaultConfig] = None) -> None:
        with self._lock:
            if to_controller is not None:
                self.faults["up"] = to_controller
            if to_pc is not None:
                self.faults["down"] = to_pc

    def cut(self) -> None:
        """Drop every packet, both ways, from now on."""
        self.cut_at_ns = time.monotonic_ns()
        self._cut.set()

    def restore(self) -> None:
        self._cut.clear()

    def inject(self, to: str, data: bytes) -> None:
        """Send raw ``data`` to the PC (``to="pc"``, from :attr:`address`, where the PC
        expects the controller) or to the controller (``to="controller"``, from the proxy's
        upstream socket, where the controller expects the PC): fuzzing either end."""
        if to == "pc":
            if self.client is None:
                raise RuntimeError("no PC has sent through the proxy yet")
            self.front.sendto(data, self.client)
        elif to == "controller":
            self.back.sendto(data, self.upstream)
        else:
            raise ValueError(f"to={to!r} is invalid: expected 'pc' or 'controller'")

    # --- forwarding ---------------------------------------------------------------
    def _out(self, direction: str, data: bytes) -> None:
        try:
            if direction == "up":
                self.back.sendto(data, self.upstream)
            elif self.client is not None:
                self.front.sendto(data, self.client)
        except OSError:
            self.counts["send_errors"] += 1
        else:
            self.counts[f"{direction}_sent"] += 1

    def _schedule(self, direction: str, data: bytes, due_ns: int) -> None:
        heapq.heappush(self._queue, (due_ns, next(self._order), direction, data))

    def _incoming(self, direction: str, data: bytes, now: int) -> None:
        c, rng = self.counts, self.rng
        c[f"{direction}_received"] += 1
        if self._cut.is_set():
            c[f"{direction}_cut"] += 1
            return
        with self._lock:
            f = self.faults[direction]
        if rng.random() < f.drop:
            c[f"{direction}_dropped"] += 1
            return
        if rng.random() < f.corrupt and data:
            i = rng.randrange(len(data))
            data = data[:i] + bytes([data[i] ^ (1 << rng.randrange(8))]) + data[i + 1:]
            c[f"{direction}_corrupted"] += 1
        if rng.random() < f.truncate and len(data) > 1:
            data = data[: rng.randrange(1, len(data))]
            c[f"{direction}_truncated"] += 1
        copies = 2 if rng.random() < f.duplicate else 1
        if copies == 2:
            c[f"{direction}_duplicated"] += 1
        due = now + (int(f.delay_s * 1e9) if rng.random() < f.delay else 0)
        if due > now:
            c[f"{direction}_delayed"] += 1
        held = self._held[direction]
        if held is None and rng.random() < f.reorder:
            self._held[direction] = (data, now)
            c[f"{direction}_reordered"] += 1
            return
        for _ in range(copies):
            self._schedule(direction, data, due)
        if held is not None:  # the held packet goes out after this one
            self._held[direction] = None
            self._schedule(direction, held[0], due)

    def _flush(self, now: int) -> Optional[float]:
        """Send what is due; return seconds until the next scheduled event."""
        while self._queue and self._queue[0][0] <= now:
            _, _, direction, data = heapq.heappop(self._queue)
            if not self._cut.is_set():
                self._out(direction, data)
        nxt = [self._queue[0][0]] if self._queue else []
        for direction, held in self._held.items():
            if held is not None:
                hold_ns = int(self.faults[direction].reorder_hold_s * 1e9)
                if now - held[1] >= hold_ns:
                    self._held[direction] = None
                    if not self._cut.is_set():
                        self._out(direction, held[0])
                else:
                    nxt.append(held[1] + hold_ns)
        return max(0.0, (min(nxt) - now) / 1e9) if nxt else None

    def serve_forever(self) -> None:
        try:
            while not self._stop.is_set():
                wait = self._flush(time.monotonic_ns())
                timeout = 0.05 if wait is None else min(wait, 0.05)
                readable, _, _ = select.select([self.front, self.back], [], [], timeout)
                now = time.monotonic_ns()
                for sock in readable:
                    while True:
                        try:
                            data, addr = sock.recvfrom(4096)
                        except (BlockingIOError, InterruptedError):
                            break
                        except OSError:
                            self.counts["receive_errors"] += 1
                            break
                        if sock is self.front:
                            self.client = addr
                            self._incoming("up", data, now)
                        elif addr == self.upstream:
                            self._incoming("down", data, now)
                        else:
                            self.counts["foreign"] += 1
        finally:
            self.front.close()
            self.back.close()
