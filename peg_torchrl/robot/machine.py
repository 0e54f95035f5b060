"""What the PC's own machine does to a real-time loop: CPU steal time.

On a virtual machine the host can deschedule the guest's CPUs to run other guests; the
guest kernel counts that time as *steal*. While it lasts nothing on the guest runs: the
link's loop, its ``select`` wake-ups, an emulator on the same machine. A steal burst of
tens of milliseconds looks exactly like a lost link, so the link reports the steal time
around a watchdog trip. A PC that drives a robot should show none.
"""

from __future__ import annotations

import os
from typing import Optional

_STAT = "/proc/stat"
_HZ = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def cpu_steal_s() -> Optional[float]:
    """Steal time summed over all CPUs since boot, s (Linux; ``None`` where unknown)."""
    try:
        with open(_STAT, "rb") as f:
            fields = f.readline().split()
    except OSError:
        return None
    # "cpu user nice system idle iowait irq softirq steal ...": steal is the 8th number
    if len(fields) < 9 or fields[0] != b"cpu":
        return None
    return int(fields[8]) / _HZ
