"""Demonstration datasets: store, load, export, plot. Recording them (scripted,
teleoperated) and labelling is :mod:`peg_torchrl.collection`.

- :class:`DemoStore`: the dataset directory (memory-mapped steps + ``meta.json``).
- :func:`load_demos`: a validated, windowed TorchRL replay buffer; :func:`read_demos`.
- :func:`export_minari`, :func:`import_minari`: Minari's HDF5 layout.
- :func:`plot_episode`: an episode drawn like the paper's Fig. 6.
"""

from peg_torchrl.data.layout import FIELDS, SCHEMA_VERSION, SOURCES
from peg_torchrl.data.load import Demos, load_demos, read_demos, transform_settings, window_demos
from peg_torchrl.data.minari_io import export_minari, import_minari
from peg_torchrl.data.store import DemoDataError, DemoStore, validate_steps

__all__ = [
    "FIELDS",
    "SCHEMA_VERSION",
    "SOURCES",
    "DemoDataError",
    "DemoStore",
    "Demos",
    "export_minari",
    "import_minari",
    "load_demos",
    "plot_episode",
    "read_demos",
    "transform_settings",
    "validate_steps",
    "window_demos",
]


def __getattr__(name: str):
    """``plot_episode`` on first use: ``python -m peg_torchrl.data.plot`` then runs the module
    once, as ``__main__`` (no runpy warning), and loading data does not import matplotlib."""
    if name == "plot_episode":
        from peg_torchrl.data.plot import plot_episode

        return plot_episode
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
