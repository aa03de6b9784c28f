#!/usr/bin/env python3
"""Why grasps failed in a push-grasp evaluation: for every evaluation folder
(steps.jsonl) under the given folders (an `armada eval` or `eval --suite` output), the
grasps, the failed ones, and the failed ones by outcome ("pinched", "closed on nothing",
"descent blocked, …", "dropped during the lift"), and how many failed grasps repeated
the previous action (same rotation and pixel) of their run; then the grasps by the
shape under the grasp pixel (`target` in steps.jsonl; "table" where no block was).

    scripts/push-grasp-failures.py runs/suite-pg-s5
"""
import collections
import json
import pathlib
import sys


def main():
    roots = sys.argv[1:] or ["."]
    print("| folder | grasps | failed | repeats of the previous action | failed by outcome |")
    print("|---|---|---|---|---|")
    by_shape = collections.defaultdict(collections.Counter)
    for root in roots:
        for steps in sorted(pathlib.Path(root).rglob("steps.jsonl")):
            grasps = failed = repeats = 0
            outcomes = collections.Counter()
            previous = {}
            for line in steps.open():
                try:
                    r = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a torn last line
                key = (r["primitive"], r["rotation"], r["row"], r["col"])
                if r["primitive"] == "grasp":
                    grasps += 1
                    shape = r.get("target", "unknown")
                    if isinstance(shape, dict):  # {"generated": seed}
                        shape = "generated"
                    shape = shape or "table"
                    by_shape[shape]["grasps"] += 1
                    by_shape[shape][r["outcome"]] += not r["grasp_success"]
                    if not r["grasp_success"]:
                        failed += 1
                        outcomes[r["outcome"]] += 1
                        if previous.get(r["run"]) == key:
                            repeats += 1
                previous[r["run"]] = key
            kinds = ", ".join(f"{k} {n}" for k, n in outcomes.most_common())
            name = steps.parent.relative_to(root) if steps.parent != pathlib.Path(root) else "."
            print(f"| {root}/{name} | {grasps} | {failed} | {repeats} | {kinds} |")
    print()
    print("| shape under the grasp | grasps | failed | failed by outcome |")
    print("|---|---|---|---|")
    for shape, c in sorted(by_shape.items(), key=lambda kv: -kv[1]["grasps"]):
        n = c.pop("grasps")
        fails = {k: v for k, v in c.items() if v}
        kinds = ", ".join(f"{k} {v}" for k, v in sorted(fails.items(), key=lambda kv: -kv[1]))
        print(f"| {shape} | {n} | {sum(fails.values())} | {kinds} |")


if __name__ == "__main__":
    main()
