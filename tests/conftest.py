import os

os.environ.setdefault("MUJOCO_GL", "egl")

import functools  # noqa: E402
import warnings  # noqa: E402


def retry_on_load(attempts: int = 3):
    """Rerun a real-time test (10 ms deadlines, the 30 ms watchdog) up to ``attempts``
    times: a 2-core machine shared with other work misses a deadline now and then, which
    is not what the test is about. A test that fails every attempt fails."""

    def decorate(test):
        @functools.wraps(test)
        def wrapper(*args, **kwargs):
            from peg_torchrl.robot.link import LinkLost
            from peg_torchrl.robot.machine import cpu_steal_s

            for attempt in range(1, attempts + 1):
                steal = cpu_steal_s()
                try:
                    return test(*args, **kwargs)
                except (AssertionError, LinkLost) as exc:
                    if attempt == attempts:
                        raise
                    after = cpu_steal_s()
                    stolen = "" if steal is None or after is None else \
                        f"; CPU steal time during the attempt {(after - steal) * 1e3:.0f} ms"
                    warnings.warn(f"{test.__name__}: attempt {attempt} of {attempts} failed "
                                  f"({type(exc).__name__}: {exc}{stolen}); rerunning", stacklevel=2)

        return wrapper

    return decorate
