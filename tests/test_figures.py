"""The README's and docs' generated figures match their figure files (docs/figures/*.json),
and say so when they were measured with other code or outside the lock's environment."""

import json
import shutil
from pathlib import Path

import pytest
from conftest import import_benchmark

from peg_torchrl.provenance import PACKAGES, code_digest, environment, lock_versions

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def figures():
    return import_benchmark("figures")


def test_every_generated_block_matches_its_figure_files(figures):
    differ = figures.render(ROOT, check=True)
    assert not differ, f"{differ} differ from docs/figures/: render them with python benchmarks/figures.py"


def _headline(success=0.95, time=12.3):
    row = {"step": 20, "n": 2, "success": [success, 0.05], "success_range": [0.9, 1.0], "time": [time, 0.4],
           "time_range": [12.0, 12.6], "per_seed": [[0.9, 12.0], [1.0, 12.6]], "seeds": [0, 1]}
    return {"algos": {"gail": [row]}, "expert": {"success": [1.0, None], "time": [10.6, None], "n": 1}}


@pytest.fixture
def tree(tmp_path):
    """A copy of the package, configs, lock and the files with blocks."""
    for part in ("peg_torchrl", "conf", "requirements", "docs"):
        shutil.copytree(ROOT / part, tmp_path / part, ignore=shutil.ignore_patterns("__pycache__", "*.png"))
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    for stale in (tmp_path / "docs" / "figures").glob("*.json"):
        stale.unlink()
    return tmp_path


def test_a_typed_number_fails_the_check_until_rendered_again(figures, tree):
    env = {**environment(), "code": code_digest(tree), "dirty": False}
    command = "python benchmarks/sample_efficiency.py --seeds 0 1"
    figures.write("headline", _headline(), command, [env], root=tree)
    assert {"README.md: figures", "docs/results.md: headline"} <= set(figures.render(tree))
    assert figures.render(tree, check=True) == []
    readme = (tree / "README.md").read_text()
    assert "95 ± 5 % (seeds 90–100), 12.3 ± 0.4 s" in readme and "earlier code" not in readme
    (tree / "README.md").write_text(readme.replace("12.3 ± 0.4 s", "11.8 ± 0.4 s"))
    assert figures.render(tree, check=True) == ["README.md: figures"]
    figures.render(tree)
    assert figures.render(tree, check=True) == []


def test_a_figure_of_other_code_or_versions_says_so_next_to_the_number(figures, tree):
    now = environment()
    locked = {p: v for p, v in lock_versions().items() if p in PACKAGES}  # whatever is installed here
    old = {**now, **locked, "code": "0123456789abcdef", "commit": "feedc0ffee" + "0" * 30, "numpy": "1.0.0",
           "code_files": ["000000000000", *now["code_files"][1:]]}  # one file it ran has changed since
    figures.write("headline", _headline(), "python benchmarks/sample_efficiency.py", [old], root=tree)
    figures.render(tree)
    readme = (tree / "README.md").read_text()
    assert (f"measured with earlier code (commit feedc0ffee, 1 of the {len(now['code_files'])} files it ran "
            "have changed since)") in readme
    assert "measured with numpy 1.0.0 (not the lock's)" in readme
    results = (tree / "docs" / "results.md").read_text()
    assert "**Note: measured with earlier code" in results
    saved = json.loads((tree / "docs" / "figures" / "headline.json").read_text())
    assert saved["environments"] == [old] and saved["command"].startswith("python benchmarks/")


def test_the_floating_point_block_pairs_the_same_seeds(figures, tree):
    env = {**environment(), "code": code_digest(tree), "dirty": False}
    figures.write("headline", _headline(), "python benchmarks/sample_efficiency.py", [env], root=tree)
    other = _headline()
    other["algos"]["gail"][0].update(seeds=[1], per_seed=[[1.0, 12.9]], success=[1.0, None],
                                     time=[12.9, None])
    figures.write("headline_fp", other, "python benchmarks/sample_efficiency.py --seeds 1",
                  [{**env, "numpy": "2.4.5"}], root=tree)
    figures.render(tree)
    results = (tree / "docs" / "results.md").read_text()
    assert f"differs only in numpy {env['numpy']} → 2.4.5" in results
    assert "| 20 | 1 | 100 → 100 | 100 → 100 | 12.6 → 12.9 | 12.60 → 12.90 |" in results


def test_a_block_without_its_markers_is_named(figures, tree):
    text = (tree / "docs" / "results.md").read_text()
    (tree / "docs" / "results.md").write_text(text.replace("<!-- figures:headline: end -->", ""))
    assert any(d.startswith("docs/results.md: headline (no ") for d in figures.render(tree, check=True))


def test_the_timestep_row_compares_each_cell_with_its_half_timestep(figures):
    cell = {"cell": ["grid", 6.0, 2.0, 0.000125], "push": {"n": 100, "success": 0.53},
            "expert": {"n": 100, "success": 0.99}}
    half = {"cell": ["grid", 6.0, 2.0, 0.0000625], "push": {"n": 100, "success": 0.61},
            "expert": {"n": 100, "success": 0.98}}
    alone = {"cell": ["grid", 25.0, 2.0, 0.000125], "push": {"n": 100, "success": 0.9}}
    rows = figures.timestep_rows({"values": {"cells": [cell, half, alone]}})
    assert rows == [("halving the timestep (0.125 → 0.0625 ms), 6 µm ±2°, 100 starts: change of push / "
                     "expert success", "+8 / −1 points")]


def test_the_command_a_figure_names_leaves_out_the_reporting_flags(figures):
    argv = ["--episodes", "100", "--report-only", "--jobs", "2", "--no-doc", "--allow-stale", "--from-runs"]
    assert figures.command_line("robustness.py", argv) == \
        "python benchmarks/robustness.py --episodes 100 --jobs 2"
    assert figures.command_line("x.py", ["--note", "two words"], drop=()) == \
        "python benchmarks/x.py --note 'two words'"


# --- numbers in prose ---------------------------------------------------------------------------
def test_every_number_in_the_prose_is_rendered_from_its_figure_or_listed(figures):
    """README and docs: a figure-like number (%, s, µm, N) restating a figure is a span
    rendered from its figure file; every other one is listed, with what it is, in the file's
    numbers block."""
    problems = figures.render_prose(ROOT, check=True)
    assert not problems, "\n".join(problems)


def _doc(tree, text):
    path = tree / "docs" / "note.md"
    path.write_text(text)
    return path


NOT_LISTED = ("is neither rendered from a figure file (<!-- fig ... -->) nor listed in its <!-- numbers --> "
              "block")


def test_a_restated_number_that_differs_from_its_figure_fails_until_rendered(figures, tree):
    env = {**environment(), "dirty": False}
    figures.write("headline", _headline(success=0.95, time=12.3), "python benchmarks/sample_efficiency.py",
                  [env], root=tree)
    span = "<!-- fig headline: algos.gail[step=20].success.0 -->{}<!-- /fig -->"
    path = _doc(tree, f"GAIL reaches {span.format('95 %')} after 20 episodes.\n")
    assert figures.prose_problems(path, tree) == []
    path.write_text(path.read_text().replace("-->95 %<", "-->98 %<"))
    assert figures.prose_problems(path, tree) == [
        "docs/note.md: span headline: algos.gail[step=20].success.0: typed '98 %', the figure file gives "
        "'95 %'"]
    figures.render_prose(tree)
    assert path.read_text() == f"GAIL reaches {span.format('95 %')} after 20 episodes.\n"
    # a difference, a range and the decimals typed render; a path that is not there fails
    row = "algos.gail[step=20]"
    seeds = f"{row}.success_range.0 to {row}.success_range.1"
    path = _doc(tree, f"<!-- fig headline: {row}.success_range.1 - {row}.success.0 -->5 points<!-- /fig --> "
                      f"above the mean; seeds <!-- fig headline: {seeds} -->90–100 %<!-- /fig -->, "
                      f"<!-- fig headline: {row}.time.0 -->12.30 s<!-- /fig -->; "
                      "<!-- fig headline: algos.bc[step=0].time.0 -->9 s<!-- /fig -->\n")
    (problem,) = figures.prose_problems(path, tree)
    assert problem.startswith("docs/note.md: span headline: algos.bc[step=0].time.0: cannot be rendered")


def test_an_unlisted_figure_like_number_in_prose_fails(figures, tree):
    path = _doc(tree, "The peg goes in within 11.9 s at 6 µm (`env.clearance_um=6`, not prose).\n\n"
                      "<!-- numbers\ngiven (the task's clearance): 6 µm\n-->\n")
    assert figures.prose_problems(path, tree) == [f"docs/note.md: '11.9 s' {NOT_LISTED}"]
    path.write_text("At 6 µm.\n\n<!-- numbers\ngiven (the task's clearance): 6 µm | ≥ 95 %\n-->\n")
    (problem,) = figures.prose_problems(path, tree)
    assert problem == "docs/note.md: '≥ 95 %' is listed in its <!-- numbers --> block (given (the task's " \
                      "clearance)) but not in its prose"
    # a target is not a figure: '95 %' alone is another number than the listed '≥ 95 %'
    path.write_text("At 6 µm, 95 % against the ≥ 95 % target.\n\n<!-- numbers\ngiven (the task): 6 µm\n"
                    "target (the goal): ≥ 95 %\n-->\n")
    assert figures.prose_problems(path, tree) == [f"docs/note.md: '95 %' {NOT_LISTED}"]


def test_a_span_path_picks_elements_by_fields_and_keys_holding_dots_or_operators(figures):
    values = {"cells": [{"variant": "RCC + stronger wiggle", "mu": 0.06, "success": 0.9},
                        {"variant": "default", "mu": 0.06, "success": 0.7}],
              "works_in": {"RCC + stronger wiggle": "μ ≤ 0.08"}}
    fig = {"values": values}
    rcc = "cells[variant=RCC + stronger wiggle,mu=0.06].success"
    default = "cells[variant=default,mu=0.06].success"
    assert figures.render_span(fig, "f", f"{rcc} - {default}", "3 points") == "20 points"
    assert figures.render_span(fig, "f", f"{default} to {rcc}", "1–2 %") == "70–90 %"
    assert figures.render_span(fig, "f", f"{default} + {rcc} / {rcc}", "0.0") == "1.8"  # left to right
    assert figures.render_span(fig, "f", "works_in[RCC + stronger wiggle]", "μ ≤ 0.1") == "μ ≤ 0.08"
    with pytest.raises(KeyError, match="2 elements match"):
        figures.lookup(values, "cells[mu=0.06].success")
