"""Progress of a long loop wherever its output goes: a tqdm bar in a terminal, and
elsewhere (a log file, ``nohup``, CI, a Slurm job) a plain line at most every
:data:`LINE_INTERVAL_S` seconds and at the end, so that no run is silent for minutes.

Example:
    >>> import io
    >>> out = io.StringIO()  # not a terminal: lines
    >>> with Progress(3, "peg-train gail", "episode", stream=out, interval_s=0) as p:
    ...     for _ in range(3):
    ...         p.update(1, success=1.0)
    >>> print(out.getvalue().splitlines()[-1].split(" (")[0])
    peg-train gail: 3/3 episodes
"""

from __future__ import annotations

import sys
import time
from typing import Any, Optional, TextIO

#: Seconds between two progress lines when the output is not a terminal.
LINE_INTERVAL_S = 20.0


def _format(value: Any) -> str:
    return f"{value:.2f}" if isinstance(value, float) else str(value)


class Progress:
    """``total`` steps of ``unit`` named ``desc``; ``enabled=False`` is silent.

    In a terminal (``stream.isatty()``) a tqdm bar with the latest values as its postfix;
    otherwise a line ``desc: n/total units (elapsed s, key value ...)`` when
    ``interval_s`` (default :data:`LINE_INTERVAL_S`) has passed since the last one, and
    always for the last step."""

    def __init__(self, total: int, desc: str, unit: str, enabled: bool = True, initial: int = 0,
                 interval_s: Optional[float] = None, stream: Optional[TextIO] = None):
        self.total, self.desc, self.unit, self.n = int(total), desc, unit, int(initial)
        self.stream = stream if stream is not None else sys.stderr
        self.interval_s = LINE_INTERVAL_S if interval_s is None else float(interval_s)
        self.values: dict[str, Any] = {}
        self._episodes = self._successes = 0
        self._t0 = self._last = time.monotonic()
        terminal = bool(getattr(self.stream, "isatty", lambda: False)())
        self._bar = None
        self._lines = enabled and not terminal
        if enabled and terminal:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, initial=self.n, desc=desc, unit=unit, file=self.stream)

    def update(self, n: int = 1, **values: Any) -> None:
        """``n`` more steps done; ``values`` (success, insertion time ...) shown beside."""
        self.n += n
        self.values.update(values)
        if self._bar is not None:
            if values:
                self._bar.set_postfix({k: _format(v) for k, v in self.values.items()}, refresh=False)
            self._bar.update(n)
        elif self._lines:
            now = time.monotonic()
            if now - self._last >= self.interval_s or self.n >= self.total:
                self._last = now
                self.write(self.line())

    def add_episode(self, result: Any, **values: Any) -> None:
        """One more episode ``result`` (anything with a boolean ``success``): shows the
        success rate so far beside ``values``; a ``progress=`` callback of the evaluations."""
        self._episodes += 1
        self._successes += bool(result.success)
        self.update(1, success=self._successes / self._episodes, **values)

    def line(self) -> str:
        extra = "".join(f", {k} {_format(v)}" for k, v in self.values.items())
        plural = "" if self.total == 1 else "s"
        elapsed = time.monotonic() - self._t0
        return f"{self.desc}: {self.n}/{self.total} {self.unit}{plural} ({elapsed:.0f} s{extra})"

    def write(self, text: str) -> None:
        """A line of its own (above the bar in a terminal)."""
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
