#!/usr/bin/env python3
"""Grasp success per block of actions of a push-grasp training run's action log, split
by how the grasp was chosen: greedy (the network), explored (masked random) and the
heuristic bootstrap.

    scripts/push-grasp-action-log.py runs/RUN_ID/actions.jsonl [BLOCK]

BLOCK: actions per row (default 1000).
"""
import json
import sys


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    block = int(sys.argv[2]) if len(sys.argv) > 2 else 1000
    rows = []
    with open(sys.argv[1]) as f:
        for line in f:
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                pass  # a torn last line
    print(f"| actions | greedy grasps | explored grasps | heuristic grasps | pushes | mean ε |")
    print("|---|---|---|---|---|---|")
    for start in range(0, len(rows), block):
        part = rows[start:start + block]
        grasps = [r for r in part if r["primitive"] == "grasp"]
        kinds = {
            "greedy": [r for r in grasps if not r["explored"] and not r["heuristic"]],
            "explored": [r for r in grasps if r["explored"] and not r["heuristic"]],
            "heuristic": [r for r in grasps if r["heuristic"]],
        }

        def cell(xs):
            if not xs:
                return "–"
            ok = sum(r["grasp_success"] for r in xs)
            return f"{100 * ok / len(xs):.1f}% ({ok}/{len(xs)})"

        pushes = sum(r["primitive"] == "push" for r in part)
        eps = sum(r["epsilon"] for r in part) / len(part)
        print(
            f"| {start + 1}–{start + len(part)} | {cell(kinds['greedy'])} | "
            f"{cell(kinds['explored'])} | {cell(kinds['heuristic'])} | {pushes} | {eps:.2f} |"
        )


if __name__ == "__main__":
    main()
