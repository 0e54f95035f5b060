"""Recording demonstrations into a :class:`~peg_torchrl.data.DemoStore`: the scripted
expert headless, or a person teleoperating the task; the labeller that turns a wrench
command into one of the 4 actions. Reading, windowing, exporting and plotting the datasets
is :mod:`peg_torchrl.data`.

- :func:`record_scripted`, :func:`ensure_demos`: headless ``ScriptedExpert`` episodes.
- :func:`run_teleop`, :class:`TeleopSession` with a device (:class:`KeyboardDevice`,
  :class:`SpaceMouseDevice`, :class:`ReplayDevice`): teleoperated episodes.
- :class:`WrenchLabeller`: continuous wrench commands -> the 4 actions.
"""

from peg_torchrl.collection.devices import (
    DeviceState,
    InputDevice,
    KeyboardDevice,
    ReplayDevice,
    SpaceMouseDevice,
)
from peg_torchrl.collection.labels import WrenchLabeller, action_index
from peg_torchrl.collection.record import (
    DEFAULT_N_EPISODES,
    EpisodeSummary,
    demo_steps,
    ensure_demos,
    record_scripted,
    recording_env,
)
from peg_torchrl.collection.teleop import CommandMapping, RatePacer, TeleopSession, run_teleop

__all__ = [
    "DEFAULT_N_EPISODES",
    "CommandMapping",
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
    "record_scripted",
    "recording_env",
    "run_teleop",
]
