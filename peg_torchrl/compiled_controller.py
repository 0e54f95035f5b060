"""``peg-robot-emulator backend=c``: the C controller of ``controller/`` (its portable core
behind a UDP socket, the task's MuJoCo model as its robot through libmujoco), built on
first use and run in place of the Python emulator.

- :func:`build` compiles ``controller/linux/sim_controller.c`` with the core against the
  ``mujoco`` wheel's ``libmujoco`` and headers (``make sim``), once per :func:`build_key`
  (the sources, the library linked and the compiler), in a cache directory
  (``$PEG_TORCHRL_CACHE`` or ``~/.cache/peg-torchrl``).
- :func:`write_model` writes the task's compiled model as a MuJoCo binary (``.mjb``): the
  compiled controller steps exactly the model the Python emulator steps.
- :func:`command` turns an :class:`~peg_torchrl.emulator.EmulatorConfig` and a task into
  the controller's command line; :func:`serve` runs it until SIGINT/SIGTERM (forwarded,
  with SIGUSR1 for the emergency stop).

Needs a C compiler and ``make`` (the sources come with a clone of the project).
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Optional

CONTROLLER_DIR = Path(__file__).resolve().parents[1] / "controller"
#: backend -> binary (``make sim motoplus-sim`` builds both): ``c`` the portable core with the
#: MuJoCo robot; ``motoplus`` the YRC1000 application itself on a fake MotoPlus backed by MuJoCo.
BINARIES = {"c": "peg-controller-sim", "motoplus": "peg-motoplus-sim"}


class ControllerBuildError(RuntimeError):
    """The compiled controller cannot be built here."""


def _sources() -> list[Path]:
    if not (CONTROLLER_DIR / "Makefile").is_file():
        raise ControllerBuildError(
            f"the C controller's sources are not in this installation ({CONTROLLER_DIR} is missing): "
            "backend=c needs the project installed from a clone (pip install -e .)")
    return sorted([CONTROLLER_DIR / "Makefile", *CONTROLLER_DIR.glob("src/*.c"),
                   *CONTROLLER_DIR.glob("include/peg/*.h"), *CONTROLLER_DIR.glob("linux/*.[ch]"),
                   *CONTROLLER_DIR.glob("motoplus/*.c"), *CONTROLLER_DIR.glob("motoplus/fake/*.h")])


def _mujoco_dir() -> Path:
    import mujoco

    return Path(mujoco.__file__).resolve().parent


def mujoco_library(mujoco_dir: Path) -> Path:
    """The ``libmujoco.so.*`` in ``mujoco_dir`` the controller links: the only one, or, of
    several, the one named for the installed ``mujoco`` version."""
    found = sorted(mujoco_dir.glob("libmujoco.so.*"))
    if len(found) == 1:
        return found[0]
    if found:
        import mujoco

        named = mujoco_dir / f"libmujoco.so.{mujoco.__version__}"
        if named in found:
            return named
    raise ControllerBuildError(
        f"{mujoco_dir} holds {[p.name for p in found]!r}: expected one libmujoco.so.* (or one named for "
        "the installed mujoco version) to link the C controller against (pip install --force-reinstall "
        "mujoco)")


def compiler() -> list[str]:
    """The C compiler command: ``$CC`` (split as a shell would) or ``cc``."""
    return shlex.split(os.environ.get("CC") or "") or ["cc"]


def build_key(sources: list[Path], library: Path, cc: list[str]) -> str:
    """The cache key (16 hex digits) of a build: the C sources (names and contents), the
    linked ``library`` (its path, its file name and a digest of its contents: a MuJoCo
    upgrade or downgrade in the same directory changes it) and the compiler ``cc`` (its
    command, the file it resolves to, that file's digest and its ``--version`` output)."""
    digest = hashlib.sha256()

    def add(label: str, data: bytes) -> None:
        digest.update(label.encode() + b"\0" + len(data).to_bytes(8, "little") + data)

    for path in sources:
        add(f"source {path.name}", path.read_bytes())
    add("library dir", str(library.parent).encode())  # the binary's rpath
    add("library name", library.name.encode())
    add("library", library.read_bytes())
    add("cc", "\0".join(cc).encode())
    resolved = shutil.which(cc[0])
    if resolved is None:
        raise ControllerBuildError(f"the C compiler {cc[0]!r} ($CC, default cc) is not on PATH: backend=c "
                                   "needs one to build the C controller (apt install gcc make, or set CC)")
    resolved = os.path.realpath(resolved)
    add("cc path", resolved.encode())
    add("cc file", Path(resolved).read_bytes())
    version = subprocess.run([*cc, "--version"], capture_output=True, timeout=60)
    add("cc version", version.stdout + version.stderr + bytes([version.returncode & 0xFF]))
    return digest.hexdigest()[:16]


def cache_dir() -> Path:
    return Path(os.environ.get("PEG_TORCHRL_CACHE") or Path.home() / ".cache" / "peg-torchrl")


def build(backend: str = "c") -> Path:
    """The compiled controller of ``backend`` (:data:`BINARIES`), built now if no build of
    the same :func:`build_key` (sources, linked libmujoco, compiler) is in the cache."""
    binary_name = BINARIES[backend]
    sources = _sources()
    mujoco_dir = _mujoco_dir()
    library = mujoco_library(mujoco_dir)
    cc = compiler()
    if shutil.which("make") is None:
        raise ControllerBuildError("backend=c needs `make` to build the C controller (apt install gcc make)")
    out = cache_dir() / "controller" / build_key(sources, library, cc)
    binary = out / binary_name
    if binary.is_file():
        return binary
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="build-", dir=out.parent))
    try:
        result = subprocess.run(["make", "-C", str(CONTROLLER_DIR), f"BUILD={work}", f"CC={shlex.join(cc)}",
                                 f"MUJOCO_DIR={mujoco_dir}", f"MUJOCO_LIB={library}", "sim", "motoplus-sim"],
                                capture_output=True, text=True)
        if result.returncode != 0:
            raise ControllerBuildError(f"building the C controller failed:\n{result.stdout[-2000:]}"
                                       f"{result.stderr[-4000:]}")
        try:
            os.replace(work, out)  # atomic: a concurrent build's result is as good
        except OSError:
            pass
    finally:
        if work.exists():
            shutil.rmtree(work, ignore_errors=True)
    if not binary.is_file():
        raise ControllerBuildError(f"the build did not produce {binary}")
    return binary


def write_model(task, path: Path) -> Path:
    """The compiled MuJoCo model of ``task`` (a :class:`~peg_torchrl.envs.config.SimTaskConfig`)
    as a binary ``.mjb`` at ``path``."""
    import mujoco

    from peg_torchrl.envs.task import make_physics

    physics = make_physics(task)
    mujoco.mj_saveModel(physics.model.ptr, str(path), None)
    return path


def command(binary: Path, model: Path, task, config, duration_s: Optional[float] = None) -> list[str]:
    """The controller's command line for ``task`` and :class:`~peg_torchrl.emulator.EmulatorConfig`
    ``config``."""
    if config.reply_delay_s:
        raise ValueError(f"reply_delay_s={config.reply_delay_s!r} is invalid with backend=c: expected 0 (the "
                         "compiled controller answers at once)")
    args = [str(binary), "--model", str(model), "--host", config.host, "--port", str(config.port),
            "--peer", config.peer_host if config.peer_host is not None else "any",
            "--substeps", str(task.n_substeps),
            "--period-us", str(int(round(task.episode.control_timestep_s * 1e6))),
            "--watchdog-periods", str(config.watchdog_periods),
            "--session-timeout-ms", str(max(1, int(round(config.session_timeout_s * 1e3)))),
            "--max-force-n", repr(float(config.robot_max_force_n)),
            "--max-torque-nm", repr(float(config.robot_max_torque_nm)),
            "--workspace-xy-mm", repr(float(config.workspace_xy_mm)),
            "--workspace-z-min-mm", repr(float(config.workspace_z_min_mm)),
            "--workspace-z-max-mm", repr(float(config.workspace_z_max_mm)),
            "--max-penetration-um", repr(float(task.episode.max_penetration_um)),
            "--height-mm", repr(float(task.start.height_mm))]
    if config.auth_key_file is not None:
        from peg_torchrl.robot.auth import load_key

        load_key(config.auth_key_file)  # the same checks as the Python end (private, hex, 16-64 bytes)
        args += ["--key-file", config.auth_key_file]
    if duration_s is not None:
        args += ["--duration-s", repr(float(duration_s))]
    return args + cell_arguments(task, config, model)


def cell_arguments(task, config, model: Path) -> list[str]:
    """The ``--cell`` arguments of a non-ideal robot model (``task.robot``; none for the ideal
    cell), with ``--model-wider`` when the clearance varies (the model 1 µm wider, written
    beside ``model``). Domain randomisation is the simulation's: refused here."""
    import dataclasses

    robot = task.robot
    if task.randomize.ranges():
        raise ValueError(f"randomize={task.randomize.ranges()!r} is invalid with backend=c: expected none "
                         "(domain randomisation is for training in simulation; give the compiled "
                         "controller a robot model, task.robot)")
    if robot.is_ideal():
        return []
    args = ["--cell", f"seed={int(config.cell_seed)}",
            "--cell", f"period_s={float(task.episode.control_timestep_s)!r}",
            "--cell", f"nominal_clearance_um={float(task.geometry.clearance_um)!r}"]
    for f in dataclasses.fields(robot):
        value = getattr(robot, f.name)
        if value is None or value == f.default:
            continue
        text = f"{float(value[0])!r}:{float(value[1])!r}" if isinstance(value, list) else repr(float(value))
        args += ["--cell", f"{f.name}={text}"]
    if robot.clearance_range_um is not None:
        from peg_torchrl.envs.config import SimTaskConfig
        from peg_torchrl.envs.model import CLEARANCE_STEP_UM

        wider = SimTaskConfig.from_overrides(base=task,
                                             clearance_um=task.geometry.clearance_um + CLEARANCE_STEP_UM)
        args += ["--model-wider", str(write_model(wider, model.with_name(model.stem + "-wider.mjb")))]
    return args


def motoplus_command(binary: Path, model: Path, task, config) -> list[str]:
    """The command line of the MotoPlus application on the fake library. Its limits, watchdog
    and peer are the application's compile-time settings (docs/controller.md): other values
    are refused here rather than ignored."""
    defaults = type(config)()  # the EmulatorConfig defaults (the emulator sits above this module)
    for name in ("watchdog_periods", "robot_max_force_n", "robot_max_torque_nm", "session_timeout_s",
                 "workspace_xy_mm", "workspace_z_min_mm", "workspace_z_max_mm", "auth_key_file",
                 "reply_delay_s"):
        value = getattr(config, name)
        if value != getattr(defaults, name):
            raise ValueError(f"{name}={value!r} is invalid with backend=motoplus: expected the default "
                             f"{getattr(defaults, name)!r} (the MotoPlus application's settings are "
                             "compile-time; use backend=c, or CONFIGURE for the limits)")
    if not task.robot.is_ideal() or task.randomize.ranges():
        raise ValueError("robot/randomize are invalid with backend=motoplus: expected the ideal cell "
                         "(the fake MotoPlus steps its own 4 ms ticks; a robot model runs in backend=c "
                         "or python)")
    if config.host != "127.0.0.1" or config.peer_host != "127.0.0.1":
        raise ValueError("backend=motoplus listens on 127.0.0.1 and takes commands from 127.0.0.1 only")
    return [str(binary), "--model", str(model), "--port", str(config.port),
            "--substeps", str(task.n_substeps),
            "--period-us", str(int(round(task.episode.control_timestep_s * 1e6))),
            "--max-penetration-um", repr(float(task.episode.max_penetration_um)),
            "--height-mm", repr(float(task.start.height_mm))]


def serve(task, config, duration_s: Optional[float] = None, backend: str = "c") -> int:
    """Run the compiled controller of ``backend`` for ``task`` until SIGINT/SIGTERM (or
    ``duration_s``); its output is this process's. Returns its exit status."""
    binary = build(backend)
    with tempfile.TemporaryDirectory(prefix="peg-controller-") as tmp:
        model = write_model(task, Path(tmp) / "task.mjb")
        if backend == "motoplus":
            args = motoplus_command(binary, model, task, config)
        else:
            args = command(binary, model, task, config, duration_s)
        proc = subprocess.Popen(args, stdout=sys.stdout, stderr=sys.stderr)
        if backend == "motoplus" and duration_s is not None:
            import threading

            def stop():
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)

            timer = threading.Timer(duration_s, stop)
            timer.daemon = True
            timer.start()

        def forward(signum, frame):
            if proc.poll() is None:
                proc.send_signal(signum)

        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
            signal.signal(sig, forward)
        return proc.wait()
