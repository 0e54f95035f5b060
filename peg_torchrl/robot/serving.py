"""``Serving``: run a ``serve_forever`` loop in a daemon thread, as a context manager."""

from __future__ import annotations

import threading
from typing import Optional


class Serving:
    """Mixin for a socket server with ``serve_forever()`` that returns once ``self._stop``
    (a ``threading.Event``) is set: :meth:`start` serves in a daemon thread named
    ``thread_name``, :meth:`shutdown` stops and joins it; ``with server:`` does both."""

    thread_name = "server"
    _thread: Optional[threading.Thread] = None

    def start(self):
        """Serve in a daemon thread."""
        self._thread = threading.Thread(target=self.serve_forever, name=self.thread_name, daemon=True)
        self._thread.start()
        return self

    def shutdown(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.shutdown()
