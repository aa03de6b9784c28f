#!/usr/bin/env python3
"""Grasp success by jaw angle modulo 90 degrees, per evaluation folder: for every
steps.jsonl under the given folders (an `armada eval` or `eval --suite` output), the
grasps at rotation k grouped by k mod (ROTATIONS / 4), i.e. the jaw angle modulo 90
degrees in steps of 360 / ROTATIONS, and the same pooled over each folder given. The
arrangements of scenarios/push-grasp/ are laid
out square to the axes (perturbed by a few degrees), so group 0 closes square on their
faces and group ROTATIONS / 8 (45 degrees) on their corners.

    scripts/push-grasp-grasp-angles.py runs/pg-d6-suite/learned/arrangements [ROTATIONS=16]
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


def cells(tried, held):
    return ", ".join(f"{g * step:g} deg {held[g]}/{tried[g]}" for g in sorted(tried))


for root in args or ["."]:
    all_tried = collections.Counter()
    all_held = collections.Counter()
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
        all_tried += tried
        all_held += held
        print(f"{steps.parent}: {cells(tried, held)}")
    print(f"all under {root}: {cells(all_tried, all_held)}")
