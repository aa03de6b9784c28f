#!/usr/bin/env python3
"""Markdown table of scripts/bench-before-after.sh output: per benchmark, every
round's value from the "before" and the "after" build, and after / before of the
medians.

    python3 scripts/bench-before-after-table.py FILE
"""
import json
import statistics
import sys
from collections import defaultdict


def main(path):
    values = defaultdict(lambda: {"before": [], "after": []})
    units = {}
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line.startswith("{"):
                continue
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue
            if "bench" not in r or "value" not in r:
                continue
            values[r["bench"]][r["build"]].append(r["value"])
            units[r["bench"]] = r.get("unit", "")
    print("| bench | unit | before | after | after / before (medians) |")
    print("|---|---|---|---|---|")
    for name, v in values.items():
        if not v["before"] or not v["after"]:
            continue
        ratio = statistics.median(v["after"]) / statistics.median(v["before"]) if statistics.median(v["before"]) else float("nan")
        fmt = lambda xs: " / ".join(f"{x:.4g}" for x in xs)
        print(f"| `{name}` | {units[name]} | {fmt(v['before'])} | {fmt(v['after'])} | {ratio:.3f} |")


if __name__ == "__main__":
    main(sys.argv[1])
