#!/usr/bin/env python3
"""Prints the figures of `scripts/push-grasp-evals.sh RUN_ID` (and of
`scripts/push-grasp-holdout-evals.sh RUN_ID`, the set "hold"): one line per test set
(completion, raw grasp success, efficiency, with counts), and per arrangement file.

    python3 scripts/push-grasp-eval-table.py RUN_DIR/RUN_ID [--files]
"""
import json
import os
import sys


def ci(m, key):
    """The 95% Wilson interval `armada eval` wrote beside a rate."""
    lo_hi = m.get(f"{key}_ci95")
    return "–" if not lo_hi else f"{lo_hi[0]:.1f}–{lo_hi[1]:.1f}"


def cell(m):
    runs, done = m["runs"], m["completed"]
    grasps, ok = m["grasps"], m["successes"]
    eff = m.get("action_efficiency")
    eff = "–" if eff is None else f"{eff:.1f}"
    return (
        f"{100 * done / runs:.1f} ({done}/{runs}, {ci(m, 'completion')}) / "
        f"{100 * ok / max(grasps, 1):.1f} ({ok}/{grasps}, {ci(m, 'raw_grasp_success')}) / {eff}"
    )


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    base = sys.argv[1]
    for name in ["r30", "n30", "arr30", "r30-adapt", "n30-adapt", "hold"]:
        path = f"{base}-{name}/metrics.json"
        if not os.path.exists(path):
            continue
        doc = json.load(open(path))
        if "metrics" in doc:
            print(f"{name:10} {cell(doc['metrics'])}")
            continue
        # Several scenario files: pooled counts, efficiency the mean over the files.
        print(f"{name:10} {cell(doc['mean'])} (efficiency: the mean over the files)")
        if "--files" in sys.argv:
            for file, m in sorted(doc["scenarios"].items()):
                print(f"    {file:34} {cell(m)}")


if __name__ == "__main__":
    main()
