"""Demonstrations: record (scripted, teleoperated), label, store, load, export, plot.

- :func:`record_scripted`, :func:`ensure_demos`: headless ``ScriptedExpert`` episodes.
- :func:`run_teleop`, :class:`TeleopSession` with a device (:class:`KeyboardDevice`,
  :class:`SpaceMouseDevice`, :class:`ReplayDevice`): teleoperated episodes.
- :class:`WrenchLabeller`: continuous wrench commands -> the 4 actions.
- :class:`DemoStore`: the dataset directory (memory-mapped steps + ``meta.json``).
- :func:`load_demos`: a validated, windowed TorchRL replay buffer; :func:`read_demos`.
- :func:`export_minari`, :func:`import_minari`: Minari's HDF5 layout.
- :func:`plot_episode`: an episode drawn like the paper's Fig. 6.
"""

from peg_torchrl.data.devices import DeviceState, InputDevice, KeyboardDevice, ReplayDevice, SpaceMouseDevice
from peg_torchrl.data.labels import WrenchLabeller, action_index
from peg_torchrl.data.layout import FIELDS, SCHEMA_VERSION, SOURCES
from peg_torchrl.data.load import Demos, load_demos, read_demos, transform_settings, window_demos
from peg_torchrl.data.minari_io import export_minari, import_minari
from peg_torchrl.data.plot import plot_episode
from peg_torchrl.data.record import (
    DEFAULT_N_EPISODES,
    EpisodeSummary,
    demo_steps,
    ensure_demos,
    record_scripted,
    recording_env,
)
from peg_torchrl.data.store import DemoDataError, DemoStore, validate_steps
from peg_torchrl.data.teleop import CommandMapping, RatePacer, TeleopSession, run_teleop

__all__ = [
    "DEFAULT_N_EPISODES",
    "FIELDS",
    "SCHEMA_VERSION",
    "SOURCES",
    "CommandMapping",
    "DemoDataError",
    "DemoStore",
    "Demos",
    "DeviceState",
    "EpisodeSummary",
    "InputDevice",
    "KeyboardDevice",
    "RatePacer",
    "ReplayDevice",
    "SpaceMouseDevice",
    "TeleopSession",
    "WrenchLabeller",
    "action_index",
    "demo_steps",
    "ensure_demos",
    "export_minari",
    "import_minari",
    "load_demos",
    "plot_episode",
    "read_demos",
    "record_scripted",
    "recording_env",
    "run_teleop",
    "transform_settings",
    "validate_steps",
    "window_demos",
]
