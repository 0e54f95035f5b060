"""Where a figure was measured: the package versions, the code's commit and the machine.

:func:`environment` is what a benchmark result, a checkpoint, an exported policy and a
dataset's ``meta.json`` store, so that a figure read later says what it was measured with;
:func:`differences` says whether a saved result may be reused in the environment at hand
(the keys of :data:`FIGURE_KEYS` equal). Standard library only.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Optional

#: The packages whose versions move the figures.
PACKAGES = ("torch", "numpy", "torchrl", "tensordict", "mujoco", "dm-control")
ROOT = Path(__file__).resolve().parents[1]


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "missing"


def git_state(root: Path = ROOT) -> dict:
    """``{"commit": <sha or None>, "dirty": <bool or None>}`` of the source tree at ``root``
    (``None`` outside a git checkout)."""
    def git(*args: str) -> Optional[str]:
        try:
            out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": None if status is None else bool(status)}


#: The code a simulated figure depends on: the task, the networks and losses, the data, the
#: trainers and the evaluation (``peg_torchrl/<part>``), and the configs. Not the command
#: lines, the robot link or the emulators: they do not move a figure measured in simulation.
#: What :func:`environment` covers when not told which code a measurement runs.
FIGURE_CODE = ("envs", "modules", "objectives", "data", "collection", "artifacts", "evaluation", "trainers",
               "bounds.py", "schema.py", "cores.py", "__init__.py")
#: Where the modules a measurement may import live: the package and the benchmark scripts
#: (which import each other by name).
SOURCE_DIRS = ("peg_torchrl", "benchmarks")


def file_digest(path: Path) -> str:
    """SHA-256 (12 hex digits) of a file's content alone: a file moved or renamed unchanged
    keeps its digest."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]


def _module_file(name: str, root: Path) -> Optional[Path]:
    """The file of the dotted module ``name`` in ``root`` (a package's ``__init__.py``; a
    benchmark script by its bare name), or ``None`` when it is not this project's."""
    parts = name.split(".")
    bases = [root] if parts[0] == "peg_torchrl" else [root / "benchmarks"] if len(parts) == 1 else []
    for base in bases:
        path = base.joinpath(*parts)
        for candidate in (path.with_suffix(".py"), path / "__init__.py"):
            if candidate.is_file():
                return candidate
    return None


def _module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = rel.parts[1:] if rel.parts[0] == "benchmarks" else rel.parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, root: Path) -> set[Path]:
    """This project's files that ``path`` imports, at module level or inside a function,
    with the packages (``__init__.py``) a dotted import runs on the way."""
    import ast

    tree = ast.parse(path.read_text(), str(path))
    package = _module_name(path, root).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            module = [node.module] if node.module else []
            parent = package[:len(package) - node.level + 1]
            base = ".".join(parent + module) if node.level else node.module or ""
            names += [base, *(f"{base}.{alias.name}" for alias in node.names)]
    found = set()
    for name in names:
        parts = name.split(".")
        for i in range(1, len(parts) + 1):  # importing a.b.c runs a and a.b first
            file = _module_file(".".join(parts[:i]), root)
            if file is not None:
                found.add(file)
    return found


def code_files(entries=FIGURE_CODE, root: Path = ROOT) -> list[Path]:
    """The files a measurement's code runs: ``entries`` (files, dotted modules or parts of
    the package as :data:`FIGURE_CODE` names them), every project module they import,
    directly or through each other (read from their import statements, those inside functions
    included), the modules the configs name as ``_target_``, and the configs
    (``conf/**/*.yaml``)."""
    import re

    root = Path(root)
    package, todo = root / "peg_torchrl", []
    for entry in entries:
        entry = str(entry)
        if entry.endswith(".py") and Path(entry).is_absolute():
            todo.append(Path(entry))
        elif (package / entry).is_dir():
            todo += sorted((package / entry).rglob("*.py"))
        elif (package / entry).is_file():
            todo.append(package / entry)
        elif (file := _module_file(entry, root)) is not None:
            todo.append(file)
        else:
            raise ValueError(f"code entry {entry!r} is not a file, module or part of {package}")
    configs = sorted((root / "conf").rglob("*.yaml"))
    for config in configs:
        for target in re.findall(r"_target_:\s*(peg_torchrl[\w.]*)", config.read_text()):
            parts = target.split(".")
            files = (_module_file(".".join(parts[:i]), root) for i in range(len(parts), 0, -1))
            todo += [f for f in files if f is not None][:1]
    seen: set[Path] = set()
    while todo:
        path = todo.pop().resolve()
        if path in seen:
            continue
        seen.add(path)
        todo += _imports(path, root.resolve())
    return sorted(seen) + configs


def code_digests(entries=FIGURE_CODE, root: Path = ROOT) -> list[str]:
    """The content digests (:func:`file_digest`) of :func:`code_files`, sorted."""
    return sorted(file_digest(p) for p in code_files(entries, root))


def code_digest(root: Path = ROOT, entries=FIGURE_CODE) -> str:
    """SHA-256 (16 hex digits) of the contents of the code ``entries`` run (:func:`code_files`:
    by default the simulated figures' :data:`FIGURE_CODE` and what it imports, and the
    configs), not of their paths: it changes when a file the measurement runs changes, not
    when docs, tests, code it does not import or a file's place do."""
    return hashlib.sha256("\n".join(code_digests(entries, root)).encode()).hexdigest()[:16]


def tree_digests(root: Path = ROOT) -> set[str]:
    """The content digests of every module and config in ``root`` (what a recorded
    ``code_files`` list is looked up in)."""
    root = Path(root)
    files = [p for d in SOURCE_DIRS for p in (root / d).rglob("*.py")] + list((root / "conf").rglob("*.yaml"))
    return {file_digest(p) for p in files}


def legacy_code_digest(root: Path = ROOT) -> str:
    """The code digest environments recorded before they listed their files (by path and
    content of :data:`FIGURE_CODE` and the configs): to tell whether such a record's code is
    still this tree's."""
    digest = hashlib.sha256()
    package = root / "peg_torchrl"
    files = [p for part in FIGURE_CODE for p in
             ((package / part).rglob("*.py") if (package / part).is_dir() else [package / part])]
    files = sorted([*files, *(root / "conf").rglob("*.yaml")])
    for path in files:
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def changed_code(recorded: dict, root: Path = ROOT) -> Optional[str]:
    """``None`` when the code ``recorded`` (an :func:`environment`) was measured with is
    still in ``root`` (every file it listed, by content: moves and renames keep it), else
    what changed, in words."""
    files = recorded.get("code_files")
    if files is None:  # recorded before environments listed their files
        now = legacy_code_digest(root)
        return None if recorded.get("code") == now else f"code {recorded.get('code')}; this tree: {now}"
    missing = set(files) - tree_digests(root)
    return f"{len(missing)} of the {len(files)} files it ran have changed since" if missing else None


def _cpuinfo(field: str) -> Optional[str]:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(field):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def cpu_model() -> str:
    """The CPU's marketing name: recorded to say where a figure was measured, never compared
    (one name covers CPUs with other vector units: :func:`float_platform` is compared)."""
    return _cpuinfo("model name") or platform.processor() or "unknown"


def _numpy_simd() -> str:
    """The SIMD targets numpy dispatches to here (its baseline and the dispatched ones the CPU has)."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:
        return "unknown"
    features = getattr(umath, "__cpu_features__", {})
    used = [*getattr(umath, "__cpu_baseline__", []),
            *(f for f in getattr(umath, "__cpu_dispatch__", []) if features.get(f))]
    return ",".join(used) or "none"


def torch_platform() -> str:
    """What decides the last bits of torch's CPU results here, e.g. ``"x86_64 AuthenticAMD,
    torch AVX2"``: the architecture, the CPU's vendor (MKL, torch's BLAS, picks its kernels
    by vendor as well as by instruction set) and the kernels torch dispatches to (its CPU
    capability: ``DEFAULT``, ``AVX2``, ``AVX512``, ...)."""
    try:
        import torch

        capability = torch.backends.cpu.get_cpu_capability()
    except ImportError:
        capability = "missing"
    vendor = _cpuinfo("vendor_id")
    return f"{platform.machine()}{f' {vendor}' if vendor else ''}, torch {capability}"


def float_platform() -> str:
    """What decides the last bits of a float result on this machine, e.g. ``"x86_64
    AuthenticAMD, torch AVX2, numpy X86_V2,X86_V3"``: :func:`torch_platform` and numpy's
    SIMD targets in use. Not the CPU's name: one name covers CPUs with other vector units,
    and so other floats. With torch's intra-op thread count (:func:`environment`'s
    ``threads``) it keys a recorded bit-exact value."""
    return f"{torch_platform()}, numpy {_numpy_simd()}"


@functools.cache
def _source(root: Path, entries: tuple) -> tuple:
    """The commit, dirty flag, code digest and files of ``root``'s ``entries``, read once per
    process: the code that runs is the code imported at the start, whatever the tree holds later."""
    state = git_state(root)
    digests = code_digests(entries, root)
    code = hashlib.sha256("\n".join(digests).encode()).hexdigest()[:16]
    return state["commit"], state["dirty"], code, tuple(digests)


#: The keys of :func:`environment` that move a figure: a saved result is reused only when
#: they are equal. The commit and the dirty flag are compared through the code's digest; the
#: CPU through what decides its floats (``floats``, :func:`float_platform`) and torch's
#: threads (a reduction split over other threads sums in another order); the cores are
#: recorded, not compared (they change the time, not the outcome), as is the CPU's name.
FIGURE_KEYS = ("python", *PACKAGES, "code", "floats", "threads")


def environment(root: Path = ROOT, entries=FIGURE_CODE) -> dict:
    """The environment of a measurement: Python and :data:`PACKAGES` versions, the git commit
    and whether the tree had uncommitted changes, the digest of the code ``entries`` run
    (:func:`code_digest`; a benchmark passes its own file) and the content digests of its
    files (``code_files``), what decides its floats (:func:`float_platform`), the CPU's name,
    the cores available and torch's intra-op threads (``None`` when torch is not imported:
    read it after ``torch.set_num_threads``)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    torch = sys.modules.get("torch")
    threads = torch.get_num_threads() if torch is not None and hasattr(torch, "get_num_threads") else None
    entries = tuple(str(Path(e).resolve()) if str(e).endswith(".py") and Path(e).is_file() else str(e)
                    for e in entries)
    commit, dirty, code, files = _source(Path(root), entries)
    return {"python": platform.python_version(), **{name: _version(name) for name in PACKAGES},
            "commit": commit, "dirty": dirty, "code": code, "code_files": list(files),
            "floats": float_platform(), "cpu": cpu_model(), "cores": cores, "threads": threads}


def differences(recorded: Optional[dict], now: dict, keys=FIGURE_KEYS) -> list[str]:
    """``"name recorded -> now"`` for each of ``keys`` that differs between a saved
    result's environment and ``now`` (a result that recorded none: one entry saying so)."""
    if not recorded:
        return ["no environment recorded"]
    return [f"{k} {recorded.get(k, 'not recorded')} -> {now.get(k)}" for k in keys
            if recorded.get(k, "not recorded") != now.get(k)]


def environment_id(env: dict) -> str:
    """A short id (12 hex digits) of an environment's :data:`FIGURE_KEYS` values: equal ids,
    reusable results."""
    import json

    return hashlib.sha256(json.dumps([env.get(k) for k in FIGURE_KEYS]).encode()).hexdigest()[:12]


def lock_versions(root: Path = ROOT) -> dict:
    """The lock file's pins (``requirements/figures.txt``: the environment the figures are
    measured in), ``{name: version}`` with names normalised (``dm-control``)."""
    pins = {}
    lock = Path(root) / "requirements" / "figures.txt"
    if lock.exists():
        for line in lock.read_text().splitlines():
            if "==" in line and not line.startswith("#"):
                name, version = line.strip().split("==")
                pins[name.lower().replace("_", "-")] = version
    return pins


def lock_differences(root: Path = ROOT) -> list[str]:
    """``"name installed (lock: pinned)"`` for each of :data:`PACKAGES` whose installed
    release is not the lock's (a local label such as ``+cpu`` ignored): ``[]`` in the lock's
    environment, where the recorded bit-exact values hold."""
    pins = lock_versions(root)
    return [f"{name} {_version(name)} (lock: {pins[name]})" for name in PACKAGES
            if name in pins and _version(name).split("+")[0] != pins[name]]


def describe(env: dict) -> str:
    """One line naming an environment: versions, commit (``+dirty``), code digest, CPU and
    what decides its floats."""
    commit = (env.get("commit") or "unknown")[:12] + ("+dirty" if env.get("dirty") else "")
    versions = ", ".join(f"{k} {env.get(k)}" for k in ("python", *PACKAGES))
    floats = f" ({env['floats']}, {env.get('threads')} threads)" if env.get("floats") else ""
    return f"{versions}; commit {commit}, code {env.get('code')}; {env.get('cpu')}{floats}"
