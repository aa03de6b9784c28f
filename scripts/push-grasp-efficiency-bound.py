#!/usr/bin/env python3
"""How far the arrangements' action efficiency is from what their runs show possible.

For every arrangement file in the given `arr30` folders (`scripts/push-grasp-evals.sh`
output, several seeds pooled), each completed run's pushes (actions − grasps), the
fewest any run needed, and the efficiency a policy would score if every run took that
fewest number of pushes and no grasp failed: N / (N + fewest pushes). Their mean over
the files bounds the mean efficiency of a policy that pushes no less than these runs
did. The cube grids need at least one push (no cube has two opposite free faces), so
for them the bound is one a parallel-jaw policy cannot pass.

    python3 scripts/push-grasp-efficiency-bound.py runs/pg-rr5-arr30 runs/pg-rr7-arr30
"""
import collections
import json
import pathlib
import sys


def main():
    roots = [pathlib.Path(a) for a in sys.argv[1:]]
    if not roots:
        sys.exit(__doc__)
    files = collections.defaultdict(list)
    for root in roots:
        for metrics in sorted(root.glob("*/metrics.json")):
            files[metrics.parent.name].append(json.loads(metrics.read_text()))
    if not files:
        sys.exit(f"no <file>/metrics.json under {', '.join(map(str, roots))}")
    print(
        f"{'arrangement':34} {'objects':>7} {'runs':>5} {'fewest pushes':>13} "
        f"{'bound':>6} {'measured':>8}  pushes: runs"
    )
    bounds, measured = [], []
    for name, docs in sorted(files.items()):
        runs = [r for d in docs for r in d["runs"] if r["successes"] >= r["objects"] > 0]
        if not runs:
            print(f"{name:34} no completed run")
            continue
        n = runs[0]["objects"]
        pushes = collections.Counter(r["actions"] - r["grasps"] for r in runs)
        fewest = min(pushes)
        bound = 100 * n / (n + fewest)
        eff = sum(100 * n / r["actions"] for r in runs) / len(runs)
        bounds.append(bound)
        measured.append(eff)
        spread = " ".join(f"{p}:{c}" for p, c in sorted(pushes.items()))
        print(f"{name:34} {n:7} {len(runs):5} {fewest:13} {bound:6.1f} {eff:8.1f}  {spread}")
    print(
        f"{'mean over the files':34} {'':7} {'':5} {'':13} "
        f"{sum(bounds) / len(bounds):6.1f} {sum(measured) / len(measured):8.1f}"
    )


if __name__ == "__main__":
    main()
