"""The robot behind the YRC1000 UDP link (``env=hardware``) and its emulator.

- :mod:`~peg_torchrl.envs.hardware.protocol`: packets (``docs/protocol.md``).
- :mod:`~peg_torchrl.envs.hardware.link`: :class:`ControllerLink`, the PC end (100 Hz,
  sequence tracking, watchdog).
- :mod:`~peg_torchrl.envs.hardware.safety`: :class:`SafetyFilter` (limits before sending).
- :mod:`~peg_torchrl.envs.hardware.env`: :class:`HardwareEnv`, :func:`make_hardware_env`.
- :mod:`~peg_torchrl.envs.hardware.emulator`: :class:`RobotEmulator`, ``peg-robot-emulator``.
- :mod:`~peg_torchrl.envs.hardware.proxy`: :class:`FaultProxy`, a lossy UDP proxy for tests.

Protocol, link, safety and proxy import only the standard library; the emulator imports
MuJoCo but not torch; the env imports torch and TorchRL. Names load on first use.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "LinkConfig": "config",
    "SafetyConfig": "config",
    "Command": "protocol",
    "State": "protocol",
    "Mode": "protocol",
    "ControllerState": "protocol",
    "Status": "protocol",
    "PacketError": "protocol",
    "decode": "protocol",
    "encode": "protocol",
    "ControllerLink": "link",
    "LinkError": "link",
    "LinkLost": "link",
    "ControllerUnreachable": "link",
    "ControllerRefused": "link",
    "SafetyFilter": "safety",
    "SafetyStop": "safety",
    "HardwareEnv": "env",
    "make_hardware_env": "env",
    "RobotEmulator": "emulator",
    "EmulatorConfig": "emulator",
    "FaultProxy": "proxy",
    "FaultConfig": "proxy",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
