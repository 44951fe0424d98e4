"""Falsification methods compared over seeds at equal budget, in the style of ARCH-COMP's
falsification category: per method, the falsification rate (seeds whose search found a
violating plant), the median and worst simulations to the first violation (and the same in
forward-equivalent cost: a gradient pass counted at its measured cost), the rate within a
smaller budget (a search stops at its first violation, and its course does not depend on
the budget, so one run at the larger budget answers both), and the median smallest score
over the seeds where none was found.

    python scripts/falsify_compare.py --scenario sim-uncertain --controller annc \\
        --seeds 10 --budget 512 --small-budget 64 [--box m1=0.3:1.7,...] [--until budget]
        [--json results.json] [--figure seed0.png]

With ``--until budget`` every search spends the whole budget, and the table adds, per seed,
whether each method's smallest score is no larger than random search's.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import ehaarm.sweep as sw

sw.set_cpu_devices("auto")  # (before JAX starts: one CPU device per core, as ehaarm falsify)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="sim-uncertain")
    ap.add_argument("--controller", default="annc")
    ap.add_argument("--box", default=None, help="NAME=LO:HI,... (default: the sweep's box)")
    ap.add_argument("--gains", default=None, help="'bench': the shipped bench sets")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds FIRST, FIRST + 1, ...")
    ap.add_argument("--budget", type=int, default=512)
    ap.add_argument("--small-budget", type=int, default=64)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--methods", default="cmaes,corners,gradient,random")
    ap.add_argument("--until", default="violation")
    ap.add_argument("--json", default=None, help="write every search's record here")
    ap.add_argument("--figure", default=None, help="plot the first seed's searches here")
    args = ap.parse_args()
    if args.box:
        vary = sw.VarySpec(*sw.parse_vary(args.box.split(",")), paper_sample0=False)
    else:
        vary = sw.VarySpec(paper_sample0=False)
    methods = args.methods.split(",")
    runs = {m: [] for m in methods}
    t0 = time.perf_counter()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    for seed in seeds:
        cfg = sw.SweepConfig(scenario=args.scenario, controllers=(args.controller,),
                             samples=args.budget, seed=seed, vary=vary,
                             gains=args.gains)  # fmt: skip
        for m in methods:
            r = sw.falsify(cfg, m, args.budget, population=args.population, until=args.until)
            runs[m].append(r)
            first = "-" if r.first_violation is None else r.first_violation
            print(f"seed {seed} {m:9s}: first violation {first}, {r.rollouts} simulations, "
                  f"{r.forward_equivalent:.0f} forward-equivalent, best score "
                  f"{r.worst['score']:.4f}, {r.wall_s:.1f} s", file=sys.stderr, flush=True)  # fmt: skip
    print(f"\n{args.scenario}, {args.controller.upper()}, box "
          f"{', '.join(f'{n} [{a:g}, {b:g}]' for n, a, b in zip(vary.names, vary.lo, vary.hi))}; "
          f"seeds {seeds.start}-{seeds.stop - 1}, budget {args.budget}, population {args.population}, until "
          f"{args.until} ({time.perf_counter() - t0:.0f} s in all)\n")  # fmt: skip
    print(
        f"| method | rate at {args.budget} | rate at {args.small_budget} | median sims | worst "
        "sims | median fwd-equiv | worst fwd-equiv | median best score (none found) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for m in methods:
        rs = runs[m]
        hit = [r for r in rs if r.first_violation is not None]
        sims = [r.first_violation for r in hit]
        # the forward-equivalent cost up to the first violation: the whole search's cost,
        # which stops there (for a gradient search, its passes at their measured cost)
        cost = [r.forward_equivalent for r in hit]
        small = sum(s <= args.small_budget for s in sims)
        none = [r.worst["score"] for r in rs if r.first_violation is None]

        def med(v):
            return f"{statistics.median(v):.0f}" if v else "-"

        print(f"| {m} | {len(hit)}/{len(rs)} | {small}/{len(rs)} | {med(sims)} | "
              f"{max(sims) if sims else '-'} | {med(cost)} | "
              f"{f'{max(cost):.0f}' if cost else '-'} | "
              f"{f'{statistics.median(none):.4f}' if none else '-'} |")  # fmt: skip
    if "random" in runs and args.until == "budget":
        print("\nsmallest score no larger than random search's, per seed:")
        for m in methods:
            if m == "random":
                continue
            ok = [a.worst["score"] <= b.worst["score"] for a, b in zip(runs[m], runs["random"])]
            scores = ", ".join(f"{a.worst['score']:.4f}/{b.worst['score']:.4f}"
                               for a, b in zip(runs[m], runs["random"]))  # fmt: skip
            print(f"  {m}: {sum(ok)}/{len(ok)} seeds ({m}/random: {scores})")
    if args.figure:
        title = (
            f"{args.scenario}, {args.controller.upper()}, seed {seeds.start}: best score "
            f"(budget {args.budget})"
        )
        sw.plot_falsification([runs[m][0] for m in methods], title).savefig(args.figure, dpi=110)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({m: [r.to_dict() for r in rs] for m, rs in runs.items()}, f, indent=1)


if __name__ == "__main__":
    main()
