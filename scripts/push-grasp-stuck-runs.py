#!/usr/bin/env python3
"""How the failed runs of a push-grasp evaluation ended: for every evaluation folder
(steps.jsonl and metrics.json) under the given folders (an `armada eval` or `eval
--suite` output), the runs that did not complete (fewer successful grasps than
objects), how many of them repeated one action (primitive, rotation, pixel) over their
last 11 actions without changing the scene, and how many ended with the workspace
empty (objects pushed out). A second line sorts every failed run by its first loss:
an object that left the workspace in a push, or in a grasp (a successful grasp that
took two objects from the scene, or a failed one that dropped one outside), else how
it ended: its last five actions changed nothing, or it ran out of actions failing.

    scripts/push-grasp-stuck-runs.py runs/suite-pg-m1
"""
import collections
import json
import pathlib
import sys

for root in sys.argv[1:] or ["."]:
    for steps in sorted(pathlib.Path(root).rglob("steps.jsonl")):
        runs = collections.defaultdict(list)
        for line in steps.open():
            r = json.loads(line)
            runs[r["run"]].append(r)
        counts = json.loads((steps.parent / "metrics.json").read_text())["runs"]
        failed = [
            runs[i] for i, c in enumerate(counts) if c["successes"] < c["objects"] and i in runs
        ]
        emptied = sum(1 for v in failed if v[-1]["objects_left"] == 0)
        stuck = [
            v
            for v in failed
            if len(v) >= 11
            and len({(r["primitive"], r["rotation"], r["row"], r["col"]) for r in v[-11:]}) == 1
            and not any(r["change"] for r in v[-11:])
        ]
        kinds = collections.Counter(v[-1]["primitive"] for v in stuck)
        endings = collections.Counter()
        for i, c in enumerate(counts):
            if c["successes"] >= c["objects"] or i not in runs:
                continue
            left, ending = c["objects"], None
            for r in runs[i]:
                lost = left - r["objects_left"] - (r["outcome"] == "grasped")
                left = r["objects_left"]
                if lost > 0:
                    ending = f"an object lost in a {r['primitive']}"
                    break
            if ending is None:
                tail = runs[i][-5:]
                still = len(tail) == 5 and not any(r["change"] for r in tail)
                ending = "five actions without change" if still else "failing to the end"
            endings[ending] += 1
        print(
            f"{steps.parent}: {len(runs)} runs, {len(failed)} failed, "
            f"{len(stuck)} of them repeating one action ({dict(kinds)}), "
            f"{emptied} ending with objects pushed out"
        )
        print(f"  failed runs by their first loss or their end: {dict(endings)}")
