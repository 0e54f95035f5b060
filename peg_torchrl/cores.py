"""CPU cores and worker counts (standard library only: the command lines check
``env.workers`` before importing MuJoCo)."""

from __future__ import annotations

import numbers
import os
from typing import Union

#: ``env.workers``: ``"auto"`` or a thread count.
Workers = Union[int, str]


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def resolve_workers(workers: Workers, n: int, name: str = "workers",
                    error: type[Exception] = ValueError) -> int:
    """Worker threads for ``n`` simulations: ``"auto"`` is the cores available to the
    process, at most ``n``; an int must lie in ``1..n``. A bad value raises ``error``
    naming ``name`` (``env.workers`` when a config is checked)."""
    if workers == "auto":
        return max(1, min(available_cores(), n))
    if isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or not 1 <= workers <= n:
        raise error(f"{name}={workers!r} is invalid: expected 'auto' or an int in 1..{n} "
                    f"(at most one thread per simulation; the largest batch here has {n})")
    return int(workers)
