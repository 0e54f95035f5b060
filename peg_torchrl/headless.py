"""A quiet rendering choice on a machine without a display (standard library only).

Without ``MUJOCO_GL``, dm_control probes GLFW first: on a headless machine that prints an
INFO line, GLFW's "DISPLAY environment variable is missing" warning and, at exit, an
exception from a half-made context, before it falls back to EGL or OSMesa.
:func:`choose_offscreen_backend` makes the fallback's choice up front, and only when the
user made none and there is no display; a choice in the environment is always kept."""

from __future__ import annotations

import ctypes.util
import os

#: What a window (MuJoCo's viewer) needs on a machine without a display.
NO_DISPLAY = ("MuJoCo's viewer needs a display and DISPLAY is not set: run on a desktop, under "
              "xvfb-run, or without the viewer")


def has_display() -> bool:
    """Whether a window can open: ``DISPLAY`` (X11, Xvfb) or ``WAYLAND_DISPLAY`` is set."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def choose_offscreen_backend() -> None:
    """Set ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM``) to ``egl``, else ``osmesa``, else
    ``disable``, when neither it nor a display (``DISPLAY``/``WAYLAND_DISPLAY``) is set."""
    if "MUJOCO_GL" in os.environ or has_display():
        return
    for backend, library in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return
    os.environ["MUJOCO_GL"] = "disable"  # rendering then says no backend is available
