"""The package's layers point one way: a module imports only from its own layer or lower
ones, at module level and inside functions (lazy imports count), read with ``ast`` from
the source of every ``peg_torchrl/**/*.py``.

Layers, lowest first (``LAYERS``): robot ← envs ← modules ← objectives ← data ←
collection ← artifacts ← evaluation ← trainers ← cli. ``modules`` and ``objectives``
also import nothing of the envs layer (they are torch/torchrl only).

``import peg_torchrl`` and ``from peg_torchrl import NAME`` for a NAME the package root
defines itself (``__version__``, ``simulator_versions``) are allowed everywhere: the root
is imported before any subpackage anyway and imports none of them.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parents[1] / "peg_torchrl"
PACKAGE = "peg_torchrl"

#: Top-level subpackages / modules of ``peg_torchrl`` by layer, lowest first.
LAYERS: list[tuple[str, ...]] = [
    # the robot link, and stdlib-only helpers every layer uses (config bounds, schemas)
    ("robot", "bounds", "schema", "cores", "headless", "progress", "provenance"),
    ("envs", "emulator", "compiled_controller"),  # envs/hardware counts as envs
    ("config_checks",),         # a composed config's checks before torch is imported
    ("modules",),
    ("objectives",),
    ("data",),                  # dataset store, loading, Minari, plots
    ("collection",),            # recording demos: scripted, teleop devices, labeller
    ("artifacts",),             # checkpoint and exported-policy formats, loading a policy
    ("evaluation",),
    ("trainers",),
    ("cli", "conf_schema", "conf_snapshot", "conf", "__init__"),  # the root package's own __init__.py too
]
LAYER = {name: i for i, names in enumerate(LAYERS) for name in names}
#: importer -> subpackages it must not import even though they are lower.
FORBIDDEN = {"modules": {"envs", "emulator", "compiled_controller"},
             "objectives": {"envs", "emulator", "compiled_controller"}}


def _unit(path: Path, root: Path) -> str:
    """The top-level unit a file belongs to (``envs`` for ``envs/hardware/link.py``,
    ``cli`` for ``cli.py``, ``__init__`` for the root ``__init__.py``)."""
    parts = path.relative_to(root).parts
    return parts[0] if len(parts) > 1 else Path(parts[0]).stem


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([PACKAGE, *parts])


def _root_names(root: Path) -> set[str]:
    """Names the root ``__init__.py`` defines itself (assignments, defs, classes)."""
    names = set()
    for node in ast.parse((root / "__init__.py").read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
                names |= {n.id for n in ast.walk(target) if isinstance(n, ast.Name)}
    return names


def _is_unit(root: Path, name: str) -> bool:
    return (root / name).is_dir() or (root / f"{name}.py").is_file()


def _targets(node: ast.AST, module: str, is_package: bool, root: Path) -> list[tuple[str, str]]:
    """``(imported module path, top-level unit or "" for the root's own names)`` of one
    import statement."""
    if isinstance(node, ast.Import):
        mods = [a.name for a in node.names]
        return [(m, m.split(".")[1] if "." in m else "") for m in mods if m.split(".")[0] == PACKAGE]
    if not isinstance(node, ast.ImportFrom):
        return []
    base = node.module or ""
    if node.level:  # relative: resolve against the importing module's package
        package = module.split(".") if is_package else module.split(".")[:-1]
        package = package[:len(package) - node.level + 1]
        base = ".".join(package + ([base] if base else []))
    parts = base.split(".")
    if parts[0] != PACKAGE:
        return []
    if len(parts) > 1:
        return [(base, parts[1])]
    out = []  # from peg_torchrl import X: a subpackage/module, or a name of the root
    for alias in node.names:
        out.append((f"{PACKAGE}.{alias.name}", alias.name if _is_unit(root, alias.name) else
                    ("" if alias.name in _root_names(root) else alias.name)))
    return out


def layering_violations(root: Path = ROOT) -> list[str]:
    """Every import under ``root`` that points up the layers, or to a unit without a
    layer, as ``"file:line: importer (layer) imports module (layer)"``."""
    problems = []
    for path in sorted(root.rglob("*.py")):
        rel = f"{PACKAGE}/{path.relative_to(root).as_posix()}"
        unit = _unit(path, root)
        mine: Optional[int] = LAYER.get(unit)
        if mine is None:
            problems.append(f"{rel}: {unit!r} is in no layer (add it to LAYERS)")
            continue
        module = _module_name(path, root)
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            for target, other in _targets(node, module, path.name == "__init__.py", root):
                if other == "":  # import peg_torchrl / the root's own names
                    continue
                theirs = LAYER.get(other)
                if theirs is None:
                    problems.append(f"{rel}:{node.lineno}: imports {target}, whose {other!r} is in no layer")
                elif theirs > mine:
                    problems.append(f"{rel}:{node.lineno}: {unit} (layer {mine}) imports {target} "
                                    f"({other}, layer {theirs}): a higher layer")
                elif other in FORBIDDEN.get(unit, ()):
                    problems.append(f"{rel}:{node.lineno}: {unit} imports {target}: {unit} must not "
                                    f"import {other}")
    return problems


def test_imports_point_down_the_layers():
    problems = layering_violations()
    assert not problems, f"{len(problems)} imports break the layering:\n" + "\n".join(problems)


def test_the_check_sees_lazy_relative_and_root_imports(tmp_path):
    root = tmp_path / PACKAGE
    for d in ("data", "trainers", "modules", "envs"):
        (root / d).mkdir(parents=True)
        (root / d / "__init__.py").write_text("")
    (root / "__init__.py").write_text("__version__ = '0'\n")
    (root / "data" / "store.py").write_text(
        "from peg_torchrl import __version__\n"          # the root's own name: fine
        "from peg_torchrl.envs import make_env\n"        # lower: fine
        "def f():\n    from peg_torchrl.trainers.run import train\n")   # lazy, upward
    (root / "data" / "load.py").write_text("from ..trainers import run\nfrom . import store\n")
    (root / "modules" / "net.py").write_text("import peg_torchrl.envs.config\n")
    (root / "envs" / "x.py").write_text("from peg_torchrl import data, nowhere\n")
    (root / "extra.py").write_text("")
    problems = layering_violations(root)
    text = "\n".join(problems)
    assert len(problems) == 6, text
    assert "data/store.py:4: data (layer 5) imports peg_torchrl.trainers.run (trainers, layer 9)" in text
    assert "data/load.py:1: data (layer 5) imports peg_torchrl.trainers (trainers" in text
    assert "modules/net.py:1: modules imports peg_torchrl.envs.config: modules must not import envs" in text
    assert "envs/x.py:1: envs (layer 1) imports peg_torchrl.data (data, layer 5)" in text
    assert "envs/x.py:1: imports peg_torchrl.nowhere, whose 'nowhere' is in no layer" in text
    assert "extra.py: 'extra' is in no layer" in text
