"""The contact physics against theory: a plain push of a tilted peg, simulated on a grid of
friction, start tilt, clearance and the wrist's compliance-centre height, against Whitney's
quasi-static analysis of compliantly supported rigid parts (two-point contact, jamming and
wedging). Prints the table (where simulation and theory agree) and writes it as
``docs/figures/jamming.json``, from which benchmarks/figures.py renders the jamming section of
docs/robustness.md.

    python benchmarks/jamming.py                      # the full grid
    python benchmarks/jamming.py --mu 0.06 0.3 --tilt 1 2 --clearance 6 --offset 30

The theory (2-D, small angles, the square peg tilted about y): with hole width D, peg width
d, start tilt θ0, the tip first meets both walls (two-point contact) at depth
ℓ2 = (D − d)/θ0; from there the walls hold the tilt at θ = (D − d)/ℓ. The wrist is a lateral
spring K_x and a rotational spring K_θ about a compliance centre L_g above the tip, centred
at the start, so the walls must supply a moment about the tip
M = (θ0 − θ)(K_θ + K_x L_g²) and a lateral force F_x = −K_x L_g (θ0 − θ). Equilibrium of the
two contacts (the wall's top edge at depth ℓ, the tip's corner) gives their normal forces
f1 = (M + μ (d/2) F_x)/ℓ and f2 = f1 + F_x; the peg slides in while the push F exceeds the
friction μ (f1 + f2). It **jams** where it does not (the push no longer moves it; wiggle or
a retreat can free it), and it **wedges** when two-point contact comes before ℓ = μ d (the
contacts' friction cones overlap: the walls can hold it whatever the wrist does).
The simulation adds what the theory leaves out: 3-D contacts, the chamfer, contact
compliance, the wrist's inertia and damping.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "outputs" / "benchmarks" / "jamming"
sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/figures.py


def theory(mu: float, tilt_deg: float, clearance_um: float, offset_mm: float, *, peg_mm: float = 10.0,
           depth_mm: float = 20.0, chamfer_mm: float = 1.0, k_lateral: float = 1000.0,
           k_rotation: float = 1.0, push_n: float = 10.0) -> dict:
    """Whitney's quasi-static prediction for a plain push (depths from the hole's top, the
    bore starting below the chamfer): ``two_point_mm``, where two-point contact begins;
    ``wedge_possible`` (it begins before ``μ d`` into the bore); ``jam_mm``, where the walls'
    friction first reaches the push (``None``: never), with ``max_friction_n``; and
    ``outcome``: ``jam`` when there is such a depth, else ``wedge?`` when wedging is
    possible, else ``insert``."""
    theta0 = math.radians(abs(tilt_deg))
    gap = clearance_um * 1e-6            # D - d, m
    d, lg, bore = peg_mm * 1e-3, offset_mm * 1e-3, (depth_mm - chamfer_mm) * 1e-3
    out = {"two_point_mm": None, "wedge_possible": False, "jam_mm": None, "max_friction_n": 0.0}
    l2 = gap / theta0 if theta0 > 0 else math.inf
    if l2 >= bore:  # no two-point contact before the bottom
        return {**out, "outcome": "insert"}
    out["two_point_mm"] = 1e3 * l2 + chamfer_mm
    out["wedge_possible"] = bool(l2 < mu * d)
    stiffness = k_rotation + k_lateral * lg * lg
    for depth in np.geomspace(l2, bore, 4000):
        theta = gap / depth
        moment = (theta0 - theta) * stiffness
        fx = -k_lateral * lg * (theta0 - theta)
        f1 = (moment + mu * 0.5 * d * fx) / depth
        f2 = f1 + fx
        if f1 < 0 or f2 < 0:                # one wall lets go: one-point contact, no jam
            continue
        friction = mu * (f1 + f2)
        out["max_friction_n"] = max(out["max_friction_n"], float(friction))
        if friction >= push_n:
            out["jam_mm"] = 1e3 * depth + chamfer_mm
            break
    outcome = "jam" if out["jam_mm"] is not None else ("wedge?" if out["wedge_possible"] else "insert")
    return {**out, "outcome": outcome}


def simulate(mu: float, tilt_deg: float, clearance_um: float, offset_mm: float,
             time_limit_s: float) -> dict:
    """A plain push (action 1 every step) from the tip centred 1 mm above the hole, tilted
    ``tilt_deg`` about y: ``outcome`` (``insert``; ``stall`` when it stopped going in; ``slow``
    when it was still going in at the time limit) and the depth at the end (``stall_mm``)."""
    from peg_torchrl.envs import load

    env = load(clearance_um=clearance_um, friction=mu, compliance_offset_mm=offset_mm,
               time_limit_s=time_limit_s)
    env.reset()
    with env.physics.reset_context():
        env.task.start_episode(env.physics, [0.0, 0.0, 1.0, 0.0, tilt_deg, 0.0])
    depths = []
    ts = None
    while ts is None or not ts.last():
        ts = env.step(1)
        depths.append(float(ts.observation["depth"][0]))
    if env.task.success:
        return {"outcome": "insert", "stall_mm": None, "time_s": env.task.insertion_time_s}
    window = int(round(STALL_WINDOW_S / 0.01))
    moving = len(depths) > window and depths[-1] - depths[-window] >= STALL_PROGRESS_MM
    return {"outcome": "slow" if moving else "stall", "stall_mm": depths[-1], "time_s": None,
            "physics_error": bool(env.task.physics_error)}


#: A push that went less than this deep (mm) in the last STALL_WINDOW_S (s) of its time has
#: stopped; one still going in when the time ran out is ``slow`` (friction slows it, no jam).
STALL_PROGRESS_MM, STALL_WINDOW_S = 0.05, 1.0


def agree(th: dict, sim: dict) -> str:
    """How the simulation's push compares with the theory: ``yes`` (the same outcome; a stop
    within 2× of the predicted depth: the jam's, or the two-point contact's for a wedge),
    ``yes, deeper``/``yes, shallower`` (a stop, at another depth), ``not wedged`` (wedging was
    possible and did not happen: consistent), or ``no``."""
    if sim["outcome"] in ("insert", "slow"):  # slow: still going in at the time limit
        return {"insert": "yes", "wedge?": "not wedged"}.get(th["outcome"], "no")
    if th["outcome"] == "insert":
        return "no"
    predicted = th["jam_mm"] if th["outcome"] == "jam" else th["two_point_mm"]
    wedged_at_contact = th["wedge_possible"] and abs(sim["stall_mm"] - th["two_point_mm"]) <= \
        0.5 * (th["two_point_mm"] - 1.0)
    if wedged_at_contact or 0.5 <= sim["stall_mm"] / predicted <= 2.0:
        return "yes"
    return "yes, deeper" if sim["stall_mm"] > predicted else "yes, shallower"


def _mm(value) -> str:
    return "–" if value is None else f"{value:.2f}"


def figure_values(rows: list) -> dict:
    """The values of ``docs/figures/jamming.json``: per grid point what the report shows."""
    keep = {"theory": ("outcome", "jam_mm", "two_point_mm", "wedge_possible"), "sim": ("outcome", "stall_mm")}
    return {"rows": [{**{k: r[k] for k in ("mu", "tilt_deg", "clearance_um", "offset_mm", "agree")},
                      **{part: {k: r[part].get(k) for k in keys} for part, keys in keep.items()}}
                     for r in rows]}


def report(values: dict, command: str) -> str:
    """The markdown tables of ``values`` (:func:`figure_values`): per clearance, a row per
    (compliance centre, μ), a column per start tilt; each cell the theory's outcome (and
    depth, mm from the hole's top) over the simulation's (where it stopped), and whether they
    agree."""
    rows = values["rows"]
    mark = {"yes": "✓", "not wedged": "✓ (not wedged)", "no": "✗", "yes, deeper": "✓ (deeper)",
            "yes, shallower": "✓ (shallower)"}
    lines = [f"Measured with `{command}`: a plain "
             "push (10 N, no wiggle) from the tip centred 1 mm above the hole, tilted about one axis; "
             "each cell: theory (depth where it stops, mm from the hole's top: the chamfer is the first "
             "1 mm) / simulation (where it stopped).", ""]
    tilts = sorted({r["tilt_deg"] for r in rows})
    for clearance in sorted({r["clearance_um"] for r in rows}):
        lines += [f"Clearance {clearance:g} µm:", "",
                  "| compliance centre, μ | " + " | ".join(f"tilt {t:g}°" for t in tilts) + " |",
                  "|---" * (len(tilts) + 1) + "|"]
        for offset in sorted({r["offset_mm"] for r in rows}):
            for mu in sorted({r["mu"] for r in rows}):
                cells = []
                for t in tilts:
                    match = [r for r in rows if (r["clearance_um"], r["offset_mm"], r["mu"], r["tilt_deg"]) ==
                             (clearance, offset, mu, t)]
                    if not match:
                        cells.append("")
                        continue
                    r = match[0]
                    th, sim = r["theory"], r["sim"]
                    depth = th["jam_mm"] if th["outcome"] == "jam" else th["two_point_mm"]
                    left = th["outcome"] if th["outcome"] == "insert" else f"{th['outcome']} {_mm(depth)}"
                    right = {"insert": "insert", "slow": f"slow, {_mm(sim['stall_mm'])} at the limit"}.get(
                        sim["outcome"], f"stop {_mm(sim['stall_mm'])}")
                    cells.append(f"{left} / {right} {mark[r['agree']]}")
                lines.append(f"| {offset:g} mm, {mu:g} | " + " | ".join(cells) + " |")
        lines.append("")
    n, yes = len(rows), sum(r["agree"] != "no" for r in rows)
    definite = [r for r in rows if r["theory"]["outcome"] in ("insert", "jam")]
    possible = [r for r in rows if r["theory"]["outcome"] == "wedge?"]
    wedged = sum(r["sim"]["outcome"] == "stall" for r in possible)
    lines += [f"Agreement: {yes} of {n} grid points. Of the {len(definite)} the theory decides (insert or "
              f"jam), {sum(r['agree'] != 'no' for r in definite)} agree; at the {len(possible)} where it "
              f"says wedging is possible, the push stopped at {wedged} (at the two-point contact's depth "
              f"where marked ✓) and went in at {len(possible) - wedged}."]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mu", nargs="+", type=float, default=[0.02, 0.06, 0.1, 0.2, 0.3])
    parser.add_argument("--tilt", nargs="+", type=float, default=[0.25, 0.5, 1.0, 2.0],
                        help="start tilt, deg")
    parser.add_argument("--clearance", nargs="+", type=float, default=[6.0, 25.0, 100.0], help="µm")
    parser.add_argument("--offset", nargs="+", type=float, default=[0.0, 10.0, 30.0, 60.0],
                        help="compliance centre above the tip, mm")
    parser.add_argument("--time-limit", type=float, default=10.0, help="s per push")
    parser.add_argument("--no-doc", action="store_true")
    parser.add_argument("--report-only", action="store_true",
                        help="no simulation: the report of the saved grid (refused if its code or versions "
                             "differ)")
    args = parser.parse_args()
    import torch

    from peg_torchrl.provenance import environment

    torch.set_num_threads(1)
    if args.report_only:
        saved = json.loads((OUT / "grid.json").read_text())
        from peg_torchrl.provenance import differences

        changed = differences(saved["environment"], environment(entries=[__file__]))
        if changed:
            raise SystemExit(f"{OUT / 'grid.json'} was measured in another environment "
                             f"({'; '.join(changed)}): run the grid again")
        rows, argv, measured_in = saved["rows"], saved["argv"], saved["environment"]
    else:
        measured_in = environment(entries=[__file__])
        rows, argv = simulate_grid(args), sys.argv[1:]
        OUT.mkdir(parents=True, exist_ok=True)
        (OUT / "grid.json").write_text(json.dumps({"rows": rows, "environment": measured_in, "argv": argv},
                                                  indent=1))
    n = len(rows)
    yes = sum(r["agree"] != "no" for r in rows)
    print(f"agree on {yes}/{n} grid points")
    from figures import command_line

    command = command_line("jamming.py", argv)
    values = figure_values(rows)
    print(report(values, command))
    if not args.no_doc:
        import figures

        path = figures.write("jamming", values, command, [measured_in])
        figures.render()
        print(f"wrote {path}, rendered docs/robustness.md", file=sys.stderr)


def simulate_grid(args) -> list:
    rows = []
    for clearance in args.clearance:
        for offset in args.offset:
            for mu in args.mu:
                for tilt in args.tilt:
                    th = theory(mu, tilt, clearance, offset)
                    sim = simulate(mu, tilt, clearance, offset, args.time_limit)
                    row = dict(mu=mu, tilt_deg=tilt, clearance_um=clearance, offset_mm=offset, theory=th,
                               sim=sim, agree=agree(th, sim))
                    rows.append(row)
                    print(f"c {clearance:5.0f} µm  L_g {offset:4.0f} mm  μ {mu:4.2f}  tilt {tilt:4.2f}°: "
                          f"theory {th['outcome']:6s} (two-point {th['two_point_mm']}, jam {th['jam_mm']}) "
                          f"sim {sim['outcome']:6s} (stop {sim['stall_mm']}) {row['agree']}", flush=True)
    return rows


if __name__ == "__main__":
    main()
