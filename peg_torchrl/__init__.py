"""peg-torchrl: imitation learning for micrometre-clearance peg-in-hole insertion."""

from importlib import metadata as _metadata

__version__ = "0.1.0"

#: Distributions whose release changes the simulated trajectories (contact dynamics).
SIMULATOR_PACKAGES = ("mujoco", "dm-control")


def simulator_versions() -> dict[str, str]:
    """Installed versions of :data:`SIMULATOR_PACKAGES` (``"missing"`` where absent), e.g.
    ``{"mujoco": "4.0.1", "dm-control": "1.0.52"}``: recorded in checkpoints and benchmark
    results, since a MuJoCo release can move insertion times with the same seed."""
    out = {}
    for name in SIMULATOR_PACKAGES:
        try:
            out[name] = _metadata.version(name)
        except _metadata.PackageNotFoundError:
            out[name] = "missing"
    return out
