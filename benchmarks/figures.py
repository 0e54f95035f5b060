"""The figures of the README and the docs, generated from their result files.

Each ``docs/figures/<name>.json`` is written by the benchmark that measured it (:func:`write`:
the values, the command, the environments they were measured in). This script renders the
README's figures table and the docs' headline tables from them, between
``<!-- figures:<block>: begin -->`` and ``<!-- figures:<block>: end -->``. Next to a figure
measured with other code than this tree's (its code digest differs) or in another
environment than the lock file's (requirements/figures.txt), the rendered text says so.

    python benchmarks/figures.py            # render every block
    python benchmarks/figures.py --check    # exit 1 naming each block that differs from its JSON

``tests/test_figures.py`` runs the check: a number typed into a block, or a figure whose
code has changed since it was measured, fails it until the block is rendered again.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import re
import shlex
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parents[1]
sys.path.append(str(Path(__file__).resolve().parent))  # the benchmarks whose tables render here


# --- writing ------------------------------------------------------------------------------------
def plain_json(value):
    """``value`` with every non-finite float (a mean over no episodes) as ``None``: the figure
    files are strict JSON (``null``, never ``NaN``), which any reader parses."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: plain_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_json(v) for v in value]
    return value


def write(name: str, values: dict, command: str, environments: list, root: Path = ROOT,
          **extra) -> Path:
    """Write ``docs/figures/<name>.json``: ``values`` (plain JSON), the ``command`` that
    measured them and the distinct ``environments`` (:func:`peg_torchrl.provenance.environment`);
    a non-finite value is written as ``null`` (:func:`plain_json`)."""
    unique = []
    for env in environments:
        if env not in unique:
            unique.append(env)
    path = root / "docs" / "figures" / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"name": name, "command": command,
               "written_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M"),
               "environments": unique, **extra, "values": values}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(plain_json(payload), indent=1, sort_keys=False, allow_nan=False) + "\n")
    tmp.replace(path)
    return path


def add_figure_argument(parser: argparse.ArgumentParser) -> None:
    """``--figure NAME``: the option every benchmark that writes a figure file takes."""
    parser.add_argument("--figure", default=None, metavar="NAME",
                        help="also write docs/figures/NAME.json, which the README and docs render "
                             "(python benchmarks/figures.py)")


# Flags that change how a benchmark reports or reuses saved results, not what it measures:
# left out of the command a figure names, so that the command reproduces the figure.
NOT_MEASURING = ("--report-only", "--no-doc", "--allow-stale", "--from-runs")


def command_line(script: str, argv: Optional[list] = None, drop: tuple = NOT_MEASURING) -> str:
    """The command that ran ``benchmarks/<script>`` with ``argv`` (default: this process's),
    without the flags in ``drop`` (flags without a value)."""
    argv = sys.argv[1:] if argv is None else argv
    return shlex.join(["python", f"benchmarks/{script}", *(a for a in argv if a not in drop)])


def load(name: str, root: Path = ROOT) -> Optional[dict]:
    path = root / "docs" / "figures" / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


# --- provenance of a figure -----------------------------------------------------------------------
def provenance_note(fig: dict, root: Path = ROOT) -> str:
    """What a reader must know about where ``fig`` was measured: ``""`` when it is this
    tree's code in the lock's environment, else the differences, in words."""
    from peg_torchrl.provenance import PACKAGES, changed_code, lock_versions

    notes, pins = [], lock_versions(root)
    for env in fig["environments"]:
        changed = changed_code(env, root)
        if changed:
            notes.append(f"measured with earlier code (commit {str(env.get('commit'))[:10]}, {changed})")
        if env.get("dirty"):
            notes.append("measured in a tree with uncommitted changes")
        other = [f"{p} {env.get(p)}" for p in PACKAGES
                 if p in pins and str(env.get(p, "")).split("+")[0] != pins[p]]
        if other:
            notes.append("measured with " + ", ".join(other) + " (not the lock's)")
    return "; ".join(dict.fromkeys(notes))


def where(fig: dict) -> str:
    """The commits and CPUs ``fig`` was measured on, for the text beside it."""
    commits = sorted({str(e.get("commit"))[:10] for e in fig["environments"]})
    cpus = sorted({str(e.get("cpu")) for e in fig["environments"]})
    return f"commit {', '.join(commits)}, {', '.join(cpus)}"


# --- formatting -----------------------------------------------------------------------------------
def pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def pm(mean: float, half: Optional[float], scale: float = 1.0, digits: int = 1, unit: str = "") -> str:
    text = f"{mean * scale:.{digits}f}"
    if half is not None and not math.isnan(half):
        text += f" ± {half * scale:.{digits}f}"
    return text + unit


def _row(rows: list, step: int) -> Optional[dict]:
    return next((r for r in rows if r["step"] == step), None)


# --- the blocks -----------------------------------------------------------------------------------
def seeds_range(pair, scale: float = 100.0, digits: int = 0) -> str:
    return f"{pair[0] * scale:.{digits}f}–{pair[1] * scale:.{digits}f}" if pair else "–"


def headline_cell(r: Optional[dict]) -> str:
    """Success (mean ± CI, seed range) and mean insertion time of one step of a method."""
    if r is None:
        return "n/a"
    success = pm(r["success"][0], r["success"][1], 100, 0)
    return f"{success} % (seeds {seeds_range(r['success_range'])}), {pm(r['time'][0], r['time'][1])} s"


REFERENCES = (("expert", "scripted expert"),
              ("demonstrator", "the demonstrator (the expert with the demos' action noise)"))


def headline_rows(fig: dict) -> list[tuple[str, str]]:
    """(what, value) pairs of the headline experiment (benchmarks/sample_efficiency.py)."""
    v, out = fig["values"], []
    algos = v["algos"]
    n_seeds = max((r["n"] for rows in algos.values() for r in rows), default=0)
    if "gail" in algos:
        steps = [s for s in (5, 10, 20) if _row(algos["gail"], s)]
        out.append((f"GAIL (defaults) after {' / '.join(map(str, steps))} episodes: held-out success, "
                    f"mean insertion time ({n_seeds} seeds: mean ± 95 % CI, seed range)",
                    "; ".join(headline_cell(_row(algos["gail"], s)) for s in steps)))
    first = _row(algos.get("gail", []), 0)
    if first is not None:
        out.append(("the same GAIL policies untrained (episode 0)", headline_cell(first)))
    if "bc" in algos:
        out.append(("BC on the same 8 demos", headline_cell(_row(algos["bc"], 0))))
    if "ppo" in algos:
        steps = [s for s in (20, 100) if _row(algos["ppo"], s)]
        out.append((f"PPO (task reward) after {' / '.join(map(str, steps))} episodes",
                    "; ".join(headline_cell(_row(algos["ppo"], s)) for s in steps)))
    for key, label in REFERENCES:
        if key in v:
            e = v[key]
            success = pm(e["success"][0], e["success"][1], 100, 0)
            out.append((f"{label} on the same starts", f"{success} %, {pm(e['time'][0], e['time'][1])} s"))
    return out


def friction_rows(fig: dict) -> list[tuple[str, str]]:
    works, out = fig["values"]["works_in"], []
    for policy, label in (("expert", "scripted expert"), ("gail", "GAIL (default)")):
        if policy in works:
            text = "; ".join(f"{variant}: {rng}" for variant, rng in works[policy].items()
                             if rng != "not known yet")
            out.append((f"friction range the 4-action strategy keeps ≥ 95 % in, {label} "
                        f"({fig['values']['episodes']} starts per μ)", text))
    return out


def penetration_rows(fig: dict) -> list[tuple[str, str]]:
    """The deepest wall penetration, read once per control step and after every substep."""
    out = []
    for cell in fig["values"]["cells"]:
        kind, clearance, tilt, dt = cell["cell"]
        policies = [p for p in ("push", "expert") if p in cell]
        n = sum(cell[p]["n"] for p in policies)
        step = max(cell[p]["penetration_max_um"] for p in policies)
        text = f"{step:.2f} µm per step"
        if all(cell[p].get("penetration_substep_max_um") is not None for p in policies):
            sub = max(cell[p]["penetration_substep_max_um"] for p in policies)
            over = sum(cell[p]["penetration_substep_over_target"] for p in policies)
            text += f" / {sub:.2f} µm per substep ({over} of {n} episodes over 1 µm)"
        out.append((f"max wall penetration, {clearance:g} µm ±{tilt:g}°, dt {dt * 1e3:g} ms, {n} episodes "
                     f"({' and '.join(policies)}): read after each 10 ms step / after every substep", text))
        if "push" in cell:
            push = cell["push"]
            out.append((f"plain push, the same cell: jams / succeeds ({push['n']} starts)",
                        f"{pct(push['jam'])} / {pct(push['success'])}"))
        if "expert" in cell:
            e = cell["expert"]
            lo, hi = e["success_ci95"]
            out.append(("`ScriptedExpert`, the same cell: success, insertion time median / p90 "
                        f"({e['n']} starts)",
                        f"{pct(e['success'])} (95 % CI {100 * lo:.0f}–{100 * hi:.0f}), "
                        f"{e['time_median_s']:.1f} s / {e['time_p90_s']:.1f} s"))
    return out


def timestep_rows(fig: dict) -> list[tuple[str, str]]:
    """Halving the physics timestep: the change of the plain push's and the expert's success
    per (clearance, tilt) cell of a fidelity grid run with its dt/2 column."""
    cells = {tuple(c["cell"]): c for c in fig["values"]["cells"]}
    out = []
    for (kind, clearance, tilt, dt), cell in sorted(cells.items()):
        half = cells.get((kind, clearance, tilt, dt / 2))
        if half is None:
            continue
        change = [f"{100 * (half[p]['success'] - cell[p]['success']):+.0f}".replace("-", "−")
                  for p in ("push", "expert") if p in cell and p in half]
        n = cell.get("push", cell.get("expert"))["n"]
        out.append((f"halving the timestep ({dt * 1e3:g} → {dt * 5e2:g} ms), {clearance:g} µm ±{tilt:g}°, "
                    f"{n} starts: change of push / expert success", " / ".join(change) + " points"))
    return out


def readme_rows() -> list[tuple[str, Callable[[dict], list]]]:
    """(figure file, its rows) of the README's table, in order: the learning figures here, the
    speed and latency figures of ``speed_figures.py``."""
    from speed_figures import ROWS as SPEED_ROWS

    return [("headline", headline_rows), ("penetration", penetration_rows), ("timestep", timestep_rows),
            ("friction_range", friction_rows), *SPEED_ROWS]


def readme_figures(root: Path = ROOT) -> str:
    """The README's table of generated figures."""
    lines = ["| figure (6 µm, ±1 mm, ±2°; held-out starts) | value | measured at | command |",
             "| --- | --- | --- | --- |"]
    for name, rows in readme_rows():
        fig = load(name, root)
        if fig is None:
            continue
        note = provenance_note(fig, root)
        for i, (what, value) in enumerate(rows(fig)):
            value = value + (f" (**{note}**)" if note and i == 0 else " (the same)" if note else "")
            at, command = (where(fig), f"`{fig['command']}`") if i == 0 else ("same", "same")
            lines.append(f"| {what} | {value} | {at} | {command} |")
    if len(lines) == 2:
        lines.append("| (no figure file yet) | | | |")
    return "\n".join(lines)


def results_headline(root: Path = ROOT) -> str:
    """docs/results.md's headline table: every step of every method, with the seeds' range."""
    fig = load("headline", root)
    if fig is None:
        return "No figure file yet (`docs/figures/headline.json`)."
    v = fig["values"]
    note = provenance_note(fig, root)
    lines = [f"Measured with `{fig['command']}` ({where(fig)}); mean ± 95 % t-interval over seeds and "
             "the seeds' range, on the same held-out starts (a failure counts its full 30 s)."
             + (f" **Note: {note}.**" if note else ""), "",
             "| method | training episodes | seeds | success (%) | success, seed range (%) | "
             "mean insertion time (s) | time, seed range (s) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for algo, rows in v["algos"].items():
        for r in rows:
            success = pm(r["success"][0], r["success"][1], 100, 0)
            lines.append(f"| {algo} | {r['step']} | {r['n']} | {success} "
                         f"| {seeds_range(r['success_range'])} | {pm(r['time'][0], r['time'][1])} "
                         f"| {seeds_range(r['time_range'], 1.0, 1)} |")
    for key, label in REFERENCES:
        if key in v:
            e = v[key]
            label += f", ε = {e['epsilon']}" if "epsilon" in e else ""
            lines.append(f"| {label} | – | {e.get('n', 1)} | {pm(e['success'][0], e['success'][1], 100, 0)} "
                         f"| {seeds_range(e.get('success_range'))} | {pm(e['time'][0], e['time'][1])} "
                         f"| {seeds_range(e.get('time_range'), 1.0, 1)} |")
    return "\n".join(lines)


def floating_point(root: Path = ROOT) -> str:
    """The same GAIL seeds in two environments that differ only in patch releases
    (``headline.json`` and ``headline_fp.json``): per seed and step, success and time in
    each, and how far the means move."""
    a, b = load("headline", root), load("headline_fp", root)
    if a is None or b is None:
        return "No figure files yet (`docs/figures/headline.json` and `docs/figures/headline_fp.json`)."
    from peg_torchrl.provenance import PACKAGES

    env_a, env_b = a["environments"][0], b["environments"][0]
    changed = [f"{p} {env_a.get(p)} → {env_b.get(p)}" for p in ("python", *PACKAGES)
               if env_a.get(p) != env_b.get(p)]
    rows_a = {r["step"]: r for r in a["values"]["algos"].get("gail", [])}
    rows_b = {r["step"]: r for r in b["values"]["algos"].get("gail", [])}
    lines = [f"GAIL (defaults), the same seeds, in the headline's environment and in one that differs only "
             f"in {', '.join(changed) or 'nothing'} (`{b['command']}`; {where(b)}):", "",
             "| episodes | seeds | success per seed (%): headline → other | mean (%) | "
             "insertion time per seed (s): headline → other | mean (s) |",
             "| --- | --- | --- | --- | --- | --- |"]
    for step in sorted(set(rows_a) & set(rows_b)):
        by_seed = dict(zip(rows_a[step]["seeds"], rows_a[step]["per_seed"]))
        other = zip(rows_b[step]["seeds"], rows_b[step]["per_seed"])
        pairs = [(by_seed[seed], theirs) for seed, theirs in other if seed in by_seed]
        if not pairs:
            continue
        n = len(pairs)
        success = ", ".join(f"{100 * x[0]:.0f} → {100 * y[0]:.0f}" for x, y in pairs)
        times = ", ".join(f"{x[1]:.1f} → {y[1]:.1f}" for x, y in pairs)
        means = [sum(pair[i][k] for pair in pairs) / n for i in (0, 1) for k in (0, 1)]
        lines.append(f"| {step} | {n} | {success} | {100 * means[0]:.0f} → {100 * means[2]:.0f} | {times} | "
                     f"{means[1]:.2f} → {means[3]:.2f} |")
    return "\n".join(lines)


def measured_in(fig: dict) -> str:
    """The environments of ``fig``, every key but the core count and the files' digests (the
    code digest stands for them), for the line under a table."""
    envs = sorted({", ".join(f"{k} {v}" for k, v in sorted(e.items()) if k not in ("cores", "code_files"))
                   for e in fig["environments"]})
    return "Measured in: " + "; ".join(envs)


def benchmark_block(name: str, script: str) -> Callable[[Path], str]:
    """The renderer of a block that ``benchmarks/<script>.py``'s ``report(values, command)``
    writes from ``docs/figures/<name>.json``, with the provenance note and environments."""
    def render_block(root: Path = ROOT) -> str:
        fig = load(name, root)
        if fig is None:
            return f"No figure file yet (`docs/figures/{name}.json`: `python benchmarks/{script}.py`)."
        import importlib

        text = importlib.import_module(script).report(fig["values"], fig["command"])
        note = provenance_note(fig, root)
        return "\n" + text + (f"\n\n**Note: {note}.**" if note else "") + "\n\n" + measured_in(fig) + "\n"

    return render_block


#: (file, block) -> its renderer
BLOCKS: dict[tuple[str, str], Callable[[Path], str]] = {
    ("README.md", "figures"): readme_figures,
    ("docs/results.md", "headline"): results_headline,
    ("docs/results.md", "floating-point"): floating_point,
    ("docs/robustness.md", "robustness"): benchmark_block("robustness", "robustness"),
    ("docs/robustness.md", "robustness_rcc"): benchmark_block("robustness_rcc", "robustness"),
    ("docs/robustness.md", "jamming"): benchmark_block("jamming", "jamming"),
    ("docs/robustness.md", "friction_range"): benchmark_block("friction_range", "friction_range"),
}


def markers(block: str) -> tuple[str, str]:
    return f"<!-- figures:{block}: begin -->", f"<!-- figures:{block}: end -->"


def render(root: Path = ROOT, check: bool = False) -> list[str]:
    """Render every block (``check``: only compare); returns ``"file: block"`` of each block
    that differed from what its JSON renders to (or has no markers)."""
    differ = []
    for (file, block), renderer in BLOCKS.items():
        path = root / file
        begin, end = markers(block)
        text = path.read_text() if path.exists() else ""
        if begin not in text or end not in text:
            differ.append(f"{file}: {block} (no {begin} ... {end} markers)")
            continue
        head, rest = text.split(begin, 1)
        current, tail = rest.split(end, 1)
        wanted = "\n" + renderer(root) + "\n"
        if current != wanted:
            differ.append(f"{file}: {block}")
            if not check:
                path.write_text(head + begin + wanted + end + tail)
    return differ


# --- numbers in prose -------------------------------------------------------------------------------
# A number the prose restates from a figure file is rendered from it, in a span:
#     <!-- fig robustness: cells[policy=gail,condition=ideal].success -->98 %<!-- /fig -->
# EXPR is a path into the file's "values" (keys, list indices, [key=value,...] picking the
# list element with those fields, or [a key] holding dots, spaces or operators), paths joined
# by " + ", " - " and " / " (left to right), or a range "A to B" of two such (rendered
# "a–b"); the span's text gives the format: its decimals, its unit (a "%" or "points" value
# is a fraction, shown times 100) and a "−" sign. Every other
# figure-like number of the prose (%, s, µm, N) is listed in the file's numbers block with
# what it is, so that a measured number cannot be typed in unchecked:
#     <!-- numbers
#     given (the task's settings): 6 µm | 30 s
#     paper (the paper's robot figures): > 20 s
#     -->
PROSE_FILES = ("README.md", "docs/*.md")
SPAN = re.compile(r"<!-- fig (?P<name>[\w-]+): (?P<expr>.+?) -->(?P<text>.*?)<!-- /fig -->", re.S)
NUMBERS_BLOCK = re.compile(r"<!-- numbers\n(?P<body>.*?)-->", re.S)
#: a figure-like number: an optional comparator or sign, a number or range, a unit
FIGURE_LIKE = re.compile(r"(?<![\w.])(?:[-−+±≈~<>≤≥]\s?)?\d+(?:\.\d+)?(?:\s?[–-]\s?\d+(?:\.\d+)?)?"
                         r"\s?(?:%|µm|N·m|N|s)(?![\w/])")
_SELECT = re.compile(r"^(?P<key>[^\[\]]*)(?:\[(?P<select>[^\]]+)\])?$")


def lookup(values, path: str):
    """The value at ``path`` in a figure's ``values`` (see :data:`SPAN`); a ``KeyError``
    naming the segment that is not there."""
    node = values
    for segment in _OUTSIDE_BRACKETS_DOT.split(path):
        match = _SELECT.match(segment)
        if match is None:
            raise KeyError(f"{path}: {segment!r} is not a key or key[selector]")
        key, select = match["key"], match["select"]
        if key:
            if isinstance(node, list) and key.isdigit():
                node = node[int(key)]
            elif isinstance(node, dict) and key in node:
                node = node[key]
            else:
                raise KeyError(f"{path}: no {key!r}")
        if select is not None:
            if select.isdigit():
                node = node[int(select)]
                continue
            if "=" not in select:  # [a key with dots or operators in it]
                if not isinstance(node, dict) or select not in node:
                    raise KeyError(f"{path}: no {select!r}")
                node = node[select]
                continue
            wanted = dict(part.split("=", 1) for part in select.split(","))
            found = [item for item in node if isinstance(item, dict)
                     and all(str(item.get(k)) == v for k, v in wanted.items())]
            if len(found) != 1:
                raise KeyError(f"{path}: {len(found)} elements match [{select}], expected 1")
            node = found[0]
    return node


_OPERATOR = re.compile(r" ([-+/]) (?![^\[]*\])")
_OUTSIDE_BRACKETS_DOT = re.compile(r"\.(?![^\[]*\])")


def _evaluate(values, expr: str):
    """The value of ``expr``: paths joined by `` + ``, `` - `` and `` / ``, left to right."""
    parts = _OPERATOR.split(expr.strip())
    value = lookup(values, parts[0])
    for op, path in zip(parts[1::2], parts[2::2]):
        other = lookup(values, path)
        value = value + other if op == "+" else value - other if op == "-" else value / other
    return value


_NUMBER = re.compile(r"[−-]?\d+(?:\.(\d+))?")


def format_like(text: str, values: list) -> str:
    """``values`` written as ``text`` writes its numbers: the same decimals, the same text
    around them, times 100 where the unit is ``%`` or ``points``, ``−`` where ``text`` uses it."""
    numbers = list(_NUMBER.finditer(text))
    if len(numbers) != len(values):
        raise ValueError(f"{text!r} holds {len(numbers)} numbers, the expression gives {len(values)}")
    scale = 100.0 if re.search(r"%|points", text) else 1.0
    out, end = "", 0
    for match, value in zip(numbers, values):
        digits = len(match.group(1) or "")
        number = f"{value * scale:.{digits}f}"
        if number.startswith("-"):
            number = ("−" if "−" in text else "-") + number[1:]
        out += text[end:match.start()] + number
        end = match.end()
    return out + text[end:]


def render_span(figure: Optional[dict], name: str, expr: str, text: str) -> str:
    """The span's text as its figure file gives it (see :data:`SPAN`)."""
    if figure is None:
        raise KeyError(f"no figure file docs/figures/{name}.json")
    parts = [part.strip() for part in re.split(r" to (?![^\[]*\])", expr)]
    values = [_evaluate(figure["values"], part) for part in parts]
    if len(values) == 1 and isinstance(values[0], str):
        return values[0]
    if any(v is None for v in values):
        raise ValueError(f"{expr} is null in the figure file (no successes)")
    return format_like(text, values)


def render_spans(text: str, root: Path = ROOT, where: str = "") -> tuple[str, list[str]]:
    """``text`` with every span rendered from its figure file, and the problems
    (``"where: span ...: typed X, the figure gives Y"``, or why it cannot be rendered)."""
    problems, figures_cache = [], {}

    def one(match):
        name, expr, typed = match["name"], match["expr"], match["text"]
        if name not in figures_cache:
            figures_cache[name] = load(name, root)
        try:
            wanted = render_span(figures_cache[name], name, expr, typed)
        except (KeyError, ValueError, TypeError, IndexError, ZeroDivisionError) as exc:
            problems.append(f"{where}: span {name}: {expr}: cannot be rendered ({exc})")
            return match.group(0)
        if wanted != typed:
            problems.append(f"{where}: span {name}: {expr}: typed {typed!r}, the figure file gives "
                            f"{wanted!r}")
        return match.group(0).replace(f"-->{typed}<!--", f"-->{wanted}<!--")

    return SPAN.sub(one, text), problems


def _tokens(text: str) -> list[str]:
    return [" ".join(m.group(0).split()) for m in FIGURE_LIKE.finditer(text)]


def listed_numbers(text: str) -> dict[str, str]:
    """The file's numbers block: ``{number: kind (why)}``."""
    listed = {}
    for block in NUMBERS_BLOCK.finditer(text):
        for line in block["body"].splitlines():
            match = _LISTED.match(line)
            if match is None:
                continue
            for number in match["numbers"].split("|"):
                if number.strip():
                    listed[" ".join(number.split())] = match["kind"].strip()
    return listed


#: a line of the numbers block: ``kind (what they are, may hold colons): a | b``
_LISTED = re.compile(r"^\s*(?P<kind>[\w-]+\s*(?:\(.*\))?)\s*:(?P<numbers>.*)$")


def prose(text: str) -> str:
    """``text`` without what is not prose: generated blocks, spans, code, HTML comments."""
    text = re.sub(r"<!-- figures:(\S+): begin -->.*?<!-- figures:\1: end -->", "", text, flags=re.S)
    text = SPAN.sub("", text)
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def prose_problems(path: Path, root: Path = ROOT) -> list[str]:
    """What is wrong with the numbers of one README or docs file: a span that differs from
    its figure file, a figure-like number neither in a span nor in the numbers block, a
    listed number the prose no longer has."""
    path, root = Path(path).resolve(), Path(root).resolve()
    text, rel = path.read_text(), path.relative_to(root).as_posix()
    _, problems = render_spans(text, root, rel)
    listed, body = listed_numbers(text), prose(text)
    seen = set()
    for number in _tokens(body):
        seen.add(number)
        if number not in listed:
            problems.append(f"{rel}: {number!r} is neither rendered from a figure file (<!-- fig ... -->) "
                            "nor listed in its <!-- numbers --> block")
    problems += [f"{rel}: {number!r} is listed in its <!-- numbers --> block ({kind}) but not in its prose"
                 for number, kind in listed.items() if number not in seen]
    return list(dict.fromkeys(problems))


def prose_files(root: Path = ROOT) -> list[Path]:
    return sorted(p for pattern in PROSE_FILES for p in Path(root).glob(pattern))


def render_prose(root: Path = ROOT, check: bool = False) -> list[str]:
    """Render every span of the README and docs (``check``: only compare); the problems of
    every file (:func:`prose_problems`, as they stand after rendering)."""
    problems = []
    for path in prose_files(root):
        text = path.read_text()
        rendered, _ = render_spans(text, root, path.relative_to(root).as_posix())
        if not check and rendered != text:
            path.write_text(rendered)
        problems += prose_problems(path, root)
    return problems


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="compare only; exit 1 if a block differs")
    args = parser.parse_args()
    differ = render(check=args.check)
    problems = render_prose(check=args.check)
    if args.check and differ:
        print("these blocks differ from what their figure files render to (run python "
              "benchmarks/figures.py):\n  " + "\n  ".join(differ), file=sys.stderr)
    if problems:
        print("numbers of the prose:\n  " + "\n  ".join(problems), file=sys.stderr)
    if (args.check and differ) or problems:
        sys.exit(1)
    print("rendered: " + (", ".join(differ) if differ else "nothing changed"))


if __name__ == "__main__":
    main()
