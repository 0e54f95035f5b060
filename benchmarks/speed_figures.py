"""The README's speed and latency rows, rendered from their figure files (benchmarks/figures.py).

``ROWS``: (figure file name, function of its JSON -> [(what, value), ...]), in the README's order.
"""

from __future__ import annotations

ROWS: list = []
