#!/usr/bin/env python3
"""Grasp success by jaw angle modulo 90 degrees, per evaluation folder: for every
steps.jsonl under the given folders (an `armada eval` or `eval --suite` output), the
grasps at rotation k grouped by k mod (ROTATIONS / 4), i.e. the jaw angle modulo 90
degrees in steps of 360 / ROTATIONS. The arrangements of scenarios/push-grasp/ are laid
out square to the axes (perturbed by a few degrees), so group 0 closes square on their
faces and group ROTATIONS / 8 (45 degrees) on their corners.

    scripts/push-grasp-grasp-angles.py runs/pg-d6-suite [ROTATIONS=16]
"""
import collections
import json
import pathlib
import sys

args = [a for a in sys.argv[1:] if not a.startswith("ROTATIONS=")]
rotations = next(
    (int(a.split("=", 1)[1]) for a in sys.argv[1:] if a.startswith("ROTATIONS=")), 16
)
group = max(rotations // 4, 1)
step = 360.0 / rotations
for root in args or ["."]:
    for steps in sorted(pathlib.Path(root).rglob("steps.jsonl")):
        tried = collections.Counter()
        held = collections.Counter()
        for line in steps.open():
            r = json.loads(line)
            if r["primitive"] != "grasp":
                continue
            g = r["rotation"] % group
            tried[g] += 1
            held[g] += bool(r["grasp_success"])
        cells = ", ".join(
            f"{g * step:g} deg {held[g]}/{tried[g]}" for g in sorted(tried)
        )
        print(f"{steps.parent}: {cells}")
