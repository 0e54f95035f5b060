"""docs/robustness.md's tables come from their figure files: robustness.py and
friction_range.py reduce their per-cell results to small JSON values, and the tables are
rendered from those values alone (benchmarks/figures.py), with their provenance."""

import shutil
from pathlib import Path

import pytest
from conftest import import_benchmark

from peg_torchrl.provenance import environment, legacy_code_digest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def robustness():
    return import_benchmark("robustness")


@pytest.fixture(scope="module")
def friction_range():
    return import_benchmark("friction_range")


@pytest.fixture(scope="module")
def figures():
    return import_benchmark("figures")


def _result(policy, condition, won, n=10, time=12.0, jams=0, frictions=None):
    episodes = [{"success": i < won, "duration_s": time if i < won else 30.0,
                 **({"cell": {"friction": frictions[i]}} if frictions else {})} for i in range(n)]
    rate = won / n
    return {"policy": policy, "condition": condition, "episodes": n, "environment": environment(),
            "summary": {"success_rate": rate, "success_ci95": [max(0.0, rate - 0.2), min(1.0, rate + 0.1)],
                        "insertion_time_mean_s": (won * time + (n - won) * 30.0) / n,
                        "outcomes": {"jam": jams}},
            "results": episodes}


def test_the_tables_render_from_the_summarised_values(robustness):
    names = ["ideal", *[f"{f}: stress" for f in robustness.FACTORS], "yrc1000"]
    results = {("gail_dr", name): _result("gail_dr", name, 10 if name == "ideal" else 9) for name in names}
    results[("gail_dr", "lag: stress")] = _result("gail_dr", "lag: stress", 4, jams=5)
    mus = [0.05] * 4 + [0.07] * 3 + [0.09] * 3
    results[("gail_dr", "yrc1000")] = _result("gail_dr", "yrc1000", 8, time=13.2, frictions=mus)
    results[("expert", "ideal")] = _result("expert", "ideal", 10, time=10.0)
    values = robustness.figure_values(results, ["expert", "gail_dr"], names, 10)
    assert len(values["cells"]) == len(names) + 1  # only what was measured
    text = robustness.report(values, "python benchmarks/robustness.py --episodes 10")
    assert "`python benchmarks/robustness.py --episodes 10`" in text
    assert "| lag: stress | n/a | 40 % [20, 50], 22.8 s, 5 jams |" in text
    assert "| GAIL + randomisation | 100 %, 12.00 s | 80 %, 13.20 s | 1.10× |" in text
    assert "- GAIL + randomisation: lag (−60 points at its stress level)" in text
    assert "| GAIL + randomisation | 4/4 | 3/3 | 1/3 |" in text  # the yrc1000 episodes by drawn μ
    assert "- scripted expert: not known yet (0 of the 8 factors' stress levels measured)" in text


def test_the_friction_tables_render_from_the_values(friction_range):
    mus = [0.04, 0.06, 0.1]
    results = {("expert", "default", mu): {**_result("expert", "default", won), "stale": []}
               for mu, won in zip(mus, (10, 10, 8))}
    values = friction_range.figure_values(results, ["expert"], ["default", "RCC wrist"], mus, 10)
    assert values["works_in"] == {"expert": {"default": "μ ≤ 0.06", "RCC wrist": "not known yet"}}
    text = friction_range.report(values, "python benchmarks/friction_range.py --episodes 10")
    assert "| 100 % (0) | 100 % (0) | 80 % (0) | μ ≤ 0.06 |" in text
    assert "| RCC wrist (compliance centre at the tip (0 mm)) | n/a | n/a | n/a | not known yet |" in text


@pytest.fixture
def tree(tmp_path):
    for part in ("peg_torchrl", "conf", "requirements", "docs"):
        shutil.copytree(ROOT / part, tmp_path / part, ignore=shutil.ignore_patterns("__pycache__", "*.png"))
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    return tmp_path


def test_a_robustness_figure_of_other_code_says_so_and_a_typed_number_fails(robustness, figures, tree):
    results = {("expert", "ideal"): _result("expert", "ideal", 9)}
    values = robustness.figure_values(results, ["expert"], ["ideal"], 10)
    recorded_then = {k: v for k, v in environment().items() if k != "code_files"}  # from before the list
    old = {**recorded_then, "code": "0123456789abcdef", "commit": "feedc0de" * 5, "dirty": False}
    figures.write("robustness", values, "python benchmarks/robustness.py --episodes 10", [old], root=tree)
    assert "docs/robustness.md: robustness" in figures.render(tree)
    doc = (tree / "docs" / "robustness.md").read_text()
    assert "| ideal | 90 % [70, 100], 13.8 s, 0 jams |" in doc
    assert ("measured with earlier code (commit feedc0defe, code 0123456789abcdef; "
            f"this tree: {legacy_code_digest(tree)})") in doc
    assert "Measured in: code 0123456789abcdef, commit feedc0de" in doc
    assert figures.render(tree, check=True) == []
    (tree / "docs" / "robustness.md").write_text(doc.replace("| ideal | 90 %", "| ideal | 95 %"))
    assert figures.render(tree, check=True) == ["docs/robustness.md: robustness"]


def test_the_jamming_table_renders_from_the_values():
    jamming = import_benchmark("jamming")
    th = jamming.theory(0.3, 2.0, 6.0, 30.0)
    rows = [{"mu": 0.3, "tilt_deg": 2.0, "clearance_um": 6.0, "offset_mm": 30.0, "theory": th,
             "sim": {"outcome": "stall", "stall_mm": th["two_point_mm"], "time_s": None}, "agree": "yes"},
            {"mu": 0.3, "tilt_deg": 0.25, "clearance_um": 6.0, "offset_mm": 30.0,
             "theory": jamming.theory(0.3, 0.25, 6.0, 30.0),
             "sim": {"outcome": "insert", "stall_mm": None, "time_s": 4.0}, "agree": "no"}]
    values = jamming.figure_values(rows)
    assert set(values["rows"][0]["sim"]) == {"outcome", "stall_mm"}  # only what the table shows
    text = jamming.report(values, "python benchmarks/jamming.py --mu 0.3")
    depth = th["jam_mm"] if th["outcome"] == "jam" else th["two_point_mm"]
    row = next(line for line in text.splitlines() if line.startswith("| 30 mm, 0.3 | "))
    assert row.endswith(f"| {th['outcome']} {depth:.2f} / stop {th['two_point_mm']:.2f} ✓ |")  # tilt 2°, last
    assert "Agreement: 1 of 2 grid points." in text


def test_a_policy_trained_in_another_environment_is_trained_again(robustness, tmp_path):
    import torch

    from peg_torchrl.artifacts.policy import FORMAT

    here, old, bare = tmp_path / "here.pt", tmp_path / "old.pt", tmp_path / "bare.pt"
    torch.save({"format": FORMAT, "environment": environment(), "state_dict": {}}, here)
    other = {**environment(), "code": "0123456789abcdef"}
    torch.save({"format": FORMAT, "environment": other, "state_dict": {}}, old)
    torch.save({"format": FORMAT, "state_dict": {}}, bare)
    assert robustness.trained_elsewhere(here) == []
    assert any("0123456789abcdef" in change for change in robustness.trained_elsewhere(old))
    assert robustness.trained_elsewhere(bare) == ["no environment recorded"]


def test_a_policy_network_has_one_digest_whatever_commit_its_file_records(robustness, tmp_path):
    import torch

    from peg_torchrl.artifacts.policy import FORMAT

    def save(path, weight, commit):
        torch.save({"format": FORMAT, "builder": "b", "kwargs": {"hidden": 8}, "input_shapes": {"x": [3]},
                    "n_actions": 4, "environment": {**environment(), "commit": commit},
                    "state_dict": {"w": torch.full((2, 3), weight)}}, path)
        return str(path)

    a, b, c = save(tmp_path / "a.pt", 0.5, "a" * 40), save(tmp_path / "b.pt", 0.5, "b" * 40), \
        save(tmp_path / "c.pt", 0.25, "a" * 40)
    assert robustness._digest(a) != robustness._digest(b)  # the files differ
    assert robustness.weights_digest(a) == robustness.weights_digest(b) != robustness.weights_digest(c)
    assert robustness.weights_digest("") == ""  # the scripted expert


def test_a_cell_of_the_committed_figure_is_reused_only_as_the_same_measurement(robustness, figures, tree):
    """A fresh clone has no outputs/: the figure file's cells stand in for their saved results
    when robot, starts, network and environment are the same, and render the same tables."""
    now = environment()
    settings = robustness.cell_settings("gail", "yrc1000", 10, 25, "w1")
    key = robustness.cell_key(settings, now)
    mus = [0.05] * 4 + [0.07] * 3 + [0.09] * 3
    results = {("gail", "yrc1000"): {**_result("gail", "yrc1000", 8, frictions=mus), "key": key},
               ("gail", "ideal"): _result("gail", "ideal", 10)}  # no key: never reused
    values = robustness.figure_values(results, ["gail"], ["ideal", "yrc1000"], 10)
    command = "python benchmarks/robustness.py --episodes 10"
    envs = robustness.cell_environments(results, ["gail"], ["ideal", "yrc1000"])
    figures.write("robustness", values, command, envs, root=tree)
    figure = figures.load("robustness", tree)

    kept = robustness.from_figure(figure, "gail", "yrc1000", key)
    assert kept["environment"] == now and kept["figure_cell"]["friction_bins"] == [[4, 4], [3, 3], [1, 3]]
    assert robustness.success_time(kept) == robustness.success_time(results[("gail", "yrc1000")])
    again = robustness.figure_values({("gail", "yrc1000"): kept}, ["gail"], ["yrc1000"], 10)
    assert again["cells"] == [c for c in values["cells"] if c["condition"] == "yrc1000"]
    assert "| GAIL (default) | 4/4 | 3/3 | 1/3 |" in robustness.report(again, command)

    other = {"code": {**now, "code": "0123456789abcdef"}, "threads": {**now, "threads": 7},
             "floats": {**now, "floats": "x86_64, torch DEFAULT"}}
    for env in other.values():
        assert robustness.from_figure(figure, "gail", "yrc1000", robustness.cell_key(settings, env)) is None
    for changed in (robustness.cell_settings("gail", "ideal", 10, 25, "w1"),
                    robustness.cell_settings("gail", "yrc1000", 100, 25, "w1"),
                    robustness.cell_settings("gail", "yrc1000", 10, 5, "w1"),  # another batch
                    robustness.cell_settings("gail", "yrc1000", 10, 25, "w2"),
                    robustness.cell_settings("gail_dr_rcc", "yrc1000", 10, 25, "w1")):  # the RCC wrist
        assert changed != settings
        assert robustness.from_figure(figure, "gail", "yrc1000", robustness.cell_key(changed, now)) is None
    # the commit is not the code, nor the CPU's name what decides its floats
    assert robustness.cell_key(settings, {**now, "commit": "f" * 40, "cpu": "another CPU"}) == key
    assert robustness.from_figure(figure, "bc", "yrc1000", key) is None
    assert robustness.from_figure(None, "gail", "yrc1000", key) is None


def test_the_expert_is_keyed_by_its_seed_and_task_not_an_empty_network(robustness, monkeypatch):
    plain = robustness.cell_settings("expert", "ideal", 10, 25, "")
    rcc = robustness.cell_settings("expert_rcc", "ideal", 10, 25, "")
    assert plain["policy"] == {"scripted_expert_seed": robustness.EXPERT_SEED} and plain["task"] == {}
    assert rcc["task"] == robustness.RCC and robustness.cell_key(plain, {}) != robustness.cell_key(rcc, {})
    monkeypatch.setattr(robustness, "EXPERT_SEED", 1)
    assert robustness.cell_settings("expert", "ideal", 10, 25, "")["policy"] != plain["policy"]


def _saved_cell(robustness, monkeypatch, tmp_path, settings, env):
    monkeypatch.setattr(robustness, "OUT", tmp_path / "out")
    out = {**_result("expert", "ideal", 9), "settings": settings, "environment": env}
    robustness.write(out)
    return robustness.result_path("expert", "ideal")


def test_a_saved_result_of_another_setting_is_measured_again_naming_it(robustness, monkeypatch, tmp_path,
                                                                     capsys):
    now = environment()
    settings = robustness.cell_settings("expert", "ideal", 10, 25, "")
    _saved_cell(robustness, monkeypatch, tmp_path, settings, now)
    assert robustness.saved("expert", "ideal", settings, now)["settings"] == settings
    other = robustness.cell_settings("expert", "ideal", 10, 5, "")
    assert robustness.saved("expert", "ideal", other, now) is None
    assert "measured with other settings (batch 10 -> 5): measuring it again" in capsys.readouterr().err


def test_a_saved_result_of_other_benchmark_code_is_measured_again(robustness, monkeypatch, tmp_path, capsys):
    from peg_torchrl import provenance

    tree = tmp_path / "tree"
    for part in ("peg_torchrl", "conf", "benchmarks"):
        shutil.copytree(ROOT / part, tree / part, ignore=shutil.ignore_patterns("__pycache__"))
    script = tree / "benchmarks" / "robustness.py"
    before = environment(tree, entries=[script])
    settings = robustness.cell_settings("expert", "ideal", 10, 25, "")
    _saved_cell(robustness, monkeypatch, tmp_path, settings, before)
    script.write_text(script.read_text().replace("EXPERT_SEED = 0", "EXPERT_SEED = 0  # one line changed"))
    provenance._source.cache_clear()  # the code a new process would import
    after = environment(tree, entries=[script])
    assert after["code"] != before["code"]
    assert robustness.saved("expert", "ideal", settings, before) is not None
    assert robustness.saved("expert", "ideal", settings, after) is None
    why = f"measured in another environment (code {before['code']} -> {after['code']})"
    assert why in capsys.readouterr().err


def test_a_damaged_saved_result_is_measured_again(robustness, monkeypatch, tmp_path, capsys):
    path = _saved_cell(robustness, monkeypatch, tmp_path, {}, environment())
    path.write_text(path.read_text()[:40])
    assert robustness.saved("expert", "ideal", {}, environment()) is None
    assert "not a result this benchmark can reuse (JSONDecodeError" in capsys.readouterr().err


def test_a_cell_without_successes_is_strict_json_and_renders(robustness, figures, tree):
    import json
    import math

    names = ["ideal", "yrc1000"]
    results = {("expert", "ideal"): _result("expert", "ideal", 10, time=10.0),
               ("expert", "yrc1000"): _result("expert", "yrc1000", 0, jams=10)}
    values = robustness.figure_values(results, ["expert"], names, 10)
    path = figures.write("robustness", values, "python benchmarks/robustness.py --episodes 10",
                         [environment()], root=tree)
    text = path.read_text()
    assert "NaN" not in text
    cell = json.loads(text)["values"]["cells"][1]  # strict JSON: null, not NaN
    assert cell["condition"] == "yrc1000" and cell["time_successes_mean_s"] is None
    success, mean = robustness.success_time({"figure_cell": cell})  # a reused cell: as measured
    assert success == 0.0 and math.isnan(mean)
    table = robustness.report(json.loads(text)["values"], "python benchmarks/robustness.py --episodes 10")
    assert "| scripted expert | 100 %, 10.00 s | 0 %, no successes | – |" in table
