"""The PC side of the YRC1000 UDP link (``docs/protocol.md``): packets, the 100 Hz link with
its watchdog, the PC-side safety filter, and a fault-injecting UDP proxy for tests.

It imports only the standard library (and the project's stdlib-only ``bounds``): a
process that talks to the robot needs neither torch nor MuJoCo for it. The robot as a
TorchRL env is :mod:`peg_torchrl.envs.hardware`; the controller emulated around the
simulated task is :mod:`peg_torchrl.emulator`.

- :mod:`~peg_torchrl.robot.protocol`: packets.
- :mod:`~peg_torchrl.robot.link`: :class:`ControllerLink`, the PC end (100 Hz, sequence
  tracking, watchdog).
- :mod:`~peg_torchrl.robot.safety`: :class:`SafetyFilter` (limits before sending).
- :mod:`~peg_torchrl.robot.config`: :class:`LinkConfig`, :class:`SafetyConfig`.
- :mod:`~peg_torchrl.robot.proxy`: :class:`FaultProxy`, a lossy UDP proxy for tests.
"""

from peg_torchrl.robot.config import LinkConfig, SafetyConfig
from peg_torchrl.robot.link import (
    ControllerLink,
    ControllerRefused,
    ControllerUnreachable,
    LinkError,
    LinkLost,
)
from peg_torchrl.robot.protocol import (
    Command,
    ControllerState,
    Mode,
    PacketError,
    State,
    Status,
    decode,
    encode,
)
from peg_torchrl.robot.proxy import FaultConfig, FaultProxy
from peg_torchrl.robot.safety import SafetyFilter, SafetyStop

__all__ = [
    "Command", "ControllerLink", "ControllerRefused", "ControllerState", "ControllerUnreachable",
    "FaultConfig", "FaultProxy", "LinkConfig", "LinkError", "LinkLost", "Mode", "PacketError",
    "SafetyConfig", "SafetyFilter", "SafetyStop", "State", "Status", "decode", "encode",
]
