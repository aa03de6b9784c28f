#!/usr/bin/env python3
"""Why grasps failed in a push-grasp evaluation: for every evaluation folder
(steps.jsonl) under the given folders (an `armada eval` or `eval --suite` output), the
grasps, the failed ones, and the failed ones by outcome ("pinched", "closed on nothing",
"descent blocked, …", "dropped during the lift"), and how many failed grasps repeated
the previous action (same rotation and pixel) of their run.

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
                    if not r["grasp_success"]:
                        failed += 1
                        outcomes[r["outcome"]] += 1
                        if previous.get(r["run"]) == key:
                            repeats += 1
                previous[r["run"]] = key
            kinds = ", ".join(f"{k} {n}" for k, n in outcomes.most_common())
            name = steps.parent.relative_to(root) if steps.parent != pathlib.Path(root) else "."
            print(f"| {root}/{name} | {grasps} | {failed} | {repeats} | {kinds} |")


if __name__ == "__main__":
    main()
