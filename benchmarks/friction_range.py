"""Which friction range the 4-action strategy works in, and what widens it: the scripted
expert and the default GAIL policy on the same held-out starts at each friction μ, with the
default wrist and wiggle and with a softer rotational wrist, a remote-centre-compliance (RCC)
wrist (compliance centre at the tip), a stronger wiggle, and RCC with the stronger wiggle.
Prints the tables and writes them as ``docs/figures/friction_range.json``, from which
benchmarks/figures.py renders the friction section of docs/robustness.md.

    python benchmarks/friction_range.py                         # the full sweep, 50 starts each
    python benchmarks/friction_range.py --policies expert --mu 0.1 0.3 --variants "RCC wrist" --episodes 20

The GAIL policy is the default one of ``benchmarks/robustness.py`` (trained in the ideal
cell with the default wrist and wiggle, ``outputs/benchmarks/robustness/train/gail``): a
variant changes the cell it acts in, not its training. Every (policy, variant, μ) result is
saved in ``outputs/benchmarks/friction_range/`` with the environment it was measured in and
reused only when its settings, policy file and environment are the same (as robustness.py).
Whitney's analysis (``benchmarks/jamming.py``) predicts what to expect: wedging is possible
once two-point contact comes before a depth of μ·d, whatever the wrist, so the wrist can
only move the jam threshold; the wiggle can free a jam.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import robustness  # noqa: E402  (its training, policy loading and result checks)

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "outputs" / "benchmarks" / "friction_range"

MU = (0.04, 0.06, 0.08, 0.1, 0.15, 0.2, 0.3)
#: variant -> task overrides (``make_env`` keywords); the defaults: K_θ 1 N·m/rad, the
#: compliance centre 30 mm above the tip, wiggle torques of 0.04 N·m std.
VARIANTS = {
    "default": {},
    "soft wrist": {"rotational_stiffness_nm_per_rad": 0.3},
    "RCC wrist": {"compliance_offset_mm": 0.0},
    "stronger wiggle": {"wiggle_torque_std_nm": 0.08},
    "RCC + stronger wiggle": {"compliance_offset_mm": 0.0, "wiggle_torque_std_nm": 0.08},
}
DESCRIBE = {"default": "K_θ 1 N·m/rad, compliance centre 30 mm above the tip, wiggle 0.04 N·m",
            "soft wrist": "K_θ 0.3 N·m/rad", "RCC wrist": "compliance centre at the tip (0 mm)",
            "stronger wiggle": "wiggle torques 0.08 N·m std", "RCC + stronger wiggle": "both"}
POLICIES = ("expert", "gail")
#: "works": success at or above this (point estimate) at a friction level
WORKS = 0.95


def settings_of(policy: str, variant: str, mu: float, episodes: int, batch: int, policy_file: str) -> dict:
    """Everything besides the environment one (policy, variant, μ) result is measured with:
    the wrist variant's task settings, the friction, the starts (number, seed), the simulations
    stepped together, and the policy (the scripted expert's seed, or the network it runs)."""
    actor = ({"scripted_expert_seed": robustness.EXPERT_SEED} if policy == "expert"
             else {"network": robustness.weights_digest(policy_file)})
    return {"variant": VARIANTS[variant], "friction": mu, "episodes": episodes,
            "eval_seed": robustness.eval_seed(), "batch": min(batch, episodes), "policy": actor}


def evaluate(policy: str, variant: str, settings: dict, policy_file: str, measured_in: dict) -> dict:
    import torch

    from peg_torchrl.artifacts import load_eval_policy
    from peg_torchrl.envs import ScriptedExpert, make_env
    from peg_torchrl.evaluation.metrics import evaluate_policy

    torch.set_num_threads(1)
    mu, episodes, seed = settings["friction"], settings["episodes"], settings["eval_seed"]
    env = make_env(seed, num_envs=settings["batch"], workers=1, friction=mu, **settings["variant"])
    actor = (ScriptedExpert(seed=settings["policy"]["scripted_expert_seed"]).as_module() if policy == "expert"
             else load_eval_policy(policy_file).actor)
    t0 = time.time()
    summary, results = evaluate_policy(env, actor, episodes, seed)
    env.close()
    return {"policy": policy, "variant": variant, "settings": settings, "overrides": settings["variant"],
            "friction": mu, "episodes": episodes, "seed": seed,
            "policy_file": policy_file and str(Path(policy_file).relative_to(ROOT)),
            "policy_sha256": policy_file and robustness._digest(policy_file), "summary": summary.to_dict(),
            "outcomes": [r.outcome for r in results], "wall_s": time.time() - t0, "environment": measured_in}


def result_path(policy: str, variant: str, mu: float) -> Path:
    return OUT / f"{policy}__{variant.replace(' + ', '_').replace(' ', '_')}__mu{mu:g}.json"


def saved(policy: str, variant: str, settings: dict, now: dict, allow_stale: bool = False):
    """The saved result when it was measured with ``settings`` (:func:`settings_of`) in ``now``
    (with ``allow_stale``, another environment too: ``stale`` names what changed); else
    ``None``, saying which key differs (:func:`robustness.reusable`)."""
    path = result_path(policy, variant, settings["friction"])
    return robustness.reusable(path, settings, now, allow_stale) if path.exists() else None


def write(out: dict) -> None:
    robustness.write_result(result_path(out["policy"], out["variant"], out["friction"]), out)


def works_up_to(results: dict, policy: str, variant: str, mus) -> str:
    """The friction range, from the lowest μ measured, in which success stays ≥ WORKS."""
    top = None
    for mu in mus:
        out = results.get((policy, variant, mu))
        if out is None:
            return "not known yet"
        if out["summary"]["success_rate"] < WORKS:
            break
        top = mu
    if top is None:
        return f"below {WORKS * 100:.0f} % already at μ {mus[0]:g}"
    return f"μ ≤ {top:g}" if top != mus[-1] else f"μ ≤ {top:g} (all measured)"


def figure_values(results: dict, policies, variants, mus, episodes: int) -> dict:
    """The values of ``docs/figures/friction_range.json`` (benchmarks/figures.py renders
    docs/robustness.md's friction tables from them with :func:`report`)."""
    return {"episodes": episodes, "mu": list(mus),
            "works_in": {p: {v: works_up_to(results, p, v, mus) for v in variants} for p in policies},
            "cells": [{"policy": p, "variant": v, "friction": mu, "success": r["summary"]["success_rate"],
                       "success_ci95": r["summary"]["success_ci95"],
                       "jams": r["summary"]["outcomes"].get("jam", 0), "stale": r.get("stale", [])}
                      for (p, v, mu), r in sorted(results.items())]}


def report(values: dict, command: str) -> str:
    """The tables of the friction figure file (``values``: :func:`figure_values`)."""
    mus, episodes, works = values["mu"], values["episodes"], values["works_in"]
    cells = {(c["policy"], c["variant"], c["friction"]): c for c in values["cells"]}
    lines = [f"Measured with `{command}`; each cell: success % (jams) on the same {episodes} "
             "held-out starts (`eval.seed`), the 6 µm task otherwise at its defaults; *works in*: the "
             f"friction range, from μ {mus[0]:g} up, where success stays ≥ {WORKS * 100:.0f} %.", ""]
    for p, by_variant in works.items():
        lines += [f"**{robustness.LABELS[p]}**", "",
                  "| wrist, wiggle | " + " | ".join(f"μ {mu:g}" for mu in mus) + " | works in |",
                  "|---" * (len(mus) + 2) + "|"]
        for v, works_in in by_variant.items():
            row = [f"{c['success'] * 100:.0f} % ({c['jams']})" if (c := cells.get((p, v, mu))) else "n/a"
                   for mu in mus]
            lines.append(f"| {v} ({DESCRIBE[v]}) | " + " | ".join(row) + f" | {works_in} |")
        lines.append("")
    stale = sorted({"; ".join(c["stale"]) for c in values["cells"] if c.get("stale")})
    if stale:
        lines += ["**Stale** (reused with `--allow-stale`, measured in another environment than the tree "
                  "that wrote this report): " + " / ".join(stale) + ".", ""]
    return "\n".join(lines).rstrip()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--mu", nargs="+", type=float, default=list(MU))
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--batch", type=int, default=25, help="simulations stepped together")
    parser.add_argument("--jobs", type=int, default=2, help="processes")
    parser.add_argument("--no-doc", action="store_true", help="print only; leave docs/ as it is")
    parser.add_argument("--allow-stale", action="store_true",
                        help="reuse saved results of another environment or code, named as stale in "
                             "the report")
    parser.add_argument("--report-only", action="store_true",
                        help="no evaluation: report the saved results that match this environment")
    args = parser.parse_args()
    bad = [mu for mu in args.mu if not mu > 0]
    if bad:
        raise SystemExit(f"--mu {bad} is invalid: expected friction coefficients > 0")
    if args.episodes < 1:
        raise SystemExit(f"--episodes {args.episodes} is invalid: expected >= 1")
    mus = sorted(args.mu)
    import torch

    from peg_torchrl.provenance import environment

    torch.set_num_threads(1)  # what every training and evaluation runs with
    measured_in = environment(entries=[__file__])
    if measured_in["dirty"]:
        print("the source tree has uncommitted changes: every result records dirty=True", file=sys.stderr)
    results, files, pending, settings = {}, {"expert": ""}, [], {}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        running = {}
        if "gail" in args.policies:
            gail_file = robustness.OUT / "train" / "gail" / "policy.pt"
            if args.report_only:
                files["gail"] = str(gail_file) if gail_file.exists() else None
            else:
                running[pool.submit(robustness.train_policy, "gail")] = ("train", "gail", None, None)

        def queue(p):
            if files.get(p) is None:
                return
            for v in args.variants:
                for mu in mus:
                    settings[(p, v, mu)] = settings_of(p, v, mu, args.episodes, args.batch, files[p])
                    old = saved(p, v, settings[(p, v, mu)], measured_in, args.allow_stale)
                    if old is not None:
                        results[(p, v, mu)] = old
                    elif not args.report_only:
                        pending.append((p, v, mu))

        def submit():
            while pending and sum(kind == "eval" for kind, *_ in running.values()) < args.jobs:
                p, v, mu = pending.pop(0)
                future = pool.submit(evaluate, p, v, settings[(p, v, mu)], files[p], measured_in)
                running[future] = ("eval", p, v, mu)

        for p in args.policies:
            if p == "expert" or args.report_only:
                queue(p)
        submit()
        while running:
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                kind, p, v, mu = running.pop(future)
                value = future.result()
                if kind == "train":
                    files[p] = value
                    queue(p)
                else:
                    write(value)
                    results[(p, v, mu)] = value
                    s = value["summary"]
                    print(f"{p:7s} {v:22s} μ {mu:<5g} {s['success_rate'] * 100:4.0f} % "
                          f"({s['outcomes'].get('jam', 0)} jams, {value['wall_s']:.0f} s)", flush=True)
            submit()
    from figures import command_line

    command = command_line("friction_range.py")
    values = figure_values(results, args.policies, args.variants, mus, args.episodes)
    print(report(values, command))
    if not args.no_doc:
        import figures

        path = figures.write("friction_range", values, command, [r["environment"] for r in results.values()])
        figures.render()
        print(f"wrote {path} and rendered docs/robustness.md", file=sys.stderr)


if __name__ == "__main__":
    main()
