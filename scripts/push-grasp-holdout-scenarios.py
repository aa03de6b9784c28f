#!/usr/bin/env python3
"""Writes scenarios/push-grasp-holdout/: hard arrangements held out from all tuning.

The eleven files of scenarios/push-grasp/ have been looked at while the defaults were
chosen; these were written afterwards, to check that what the policy does there carries
over to packings it was never judged on: other shapes (prisms, cylinders, upright long
blocks), groups turned away from the axes, groups near the workspace's edge, and groups
whose blocks touch on more than one side. Nothing in the defaults may be tuned on them.
(prisms-side-by-side-turned is no longer held out: the action mask's steep-contact rule
was fixed after looking at how policies failed on it; see docs/results/push-grasp.md.)

Each group is given in its own frame (blocks touching with 0.2 mm gaps, as in the
other files) and placed with a turn and a centre; this script does the trigonometry.

    python3 scripts/push-grasp-holdout-scenarios.py [OUT_DIR]
"""
import math
import os
import sys

GAP = 0.0002
CUBE = 0.05
STEP = CUBE + GAP

# name: (description, centre (x, y), turn in degrees, blocks [(shape, local x, local y,
# local yaw in degrees, "lying" for a long block on its side along the local x axis, or
# None)])
ARRANGEMENTS = {
    "prisms-side-by-side-turned": (
        "Three roof prisms packed side by side along their short axis, the row turned 30 degrees.",
        (-0.52, 0.04),
        30.0,
        [("prism", 0.0, -STEP, 0.0, None), ("prism", 0.0, 0.0, 0.0, None), ("prism", 0.0, STEP, 0.0, None)],
    ),
    "cylinders-diamond": (
        "Four upright cylinders touching as two triangles that share a side.",
        (-0.45, -0.08),
        0.0,
        [
            ("cylinder", 0.0, -0.0225, 0.0, None),
            ("cylinder", 0.0, 0.0225, 0.0, None),
            ("cylinder", -0.0390, 0.0, 0.0, None),
            ("cylinder", 0.0390, 0.0, 0.0, None),
        ],
    ),
    "cubes-l-near-edge": (
        "Five cubes in an L, turned 45 degrees, near the workspace's far corner.",
        (-0.60, 0.10),
        45.0,
        [
            ("cube", 0.0, 0.0, 0.0, None),
            ("cube", STEP, 0.0, 0.0, None),
            ("cube", 2 * STEP, 0.0, 0.0, None),
            ("cube", 0.0, STEP, 0.0, None),
            ("cube", 0.0, 2 * STEP, 0.0, None),
        ],
    ),
    "cube-ring": (
        "Eight cubes as a 3 x 3 square without its centre, turned 15 degrees.",
        (-0.50, 0.0),
        15.0,
        [
            ("cube", i * STEP, j * STEP, 0.0, None)
            for i in (-1, 0, 1)
            for j in (-1, 0, 1)
            if (i, j) != (0, 0)
        ],
    ),
    "long-blocks-standing-row": (
        "Three long blocks standing upright, packed in a row turned 60 degrees.",
        (-0.45, 0.10),
        60.0,
        [("long-block", i * STEP, 0.0, 0.0, None) for i in (-1, 0, 1)],
    ),
    "slab-tee-with-cubes": (
        "A slab whose end meets the middle of another slab, a cube on each side of it, turned -20 degrees.",
        (-0.52, -0.07),
        -20.0,
        [
            ("slab", 0.0, -0.0501, 0.0, None),
            ("slab", 0.0, 0.0251, 90.0, None),
            ("cube", -STEP, 0.0001, 0.0, None),
            ("cube", STEP, 0.0001, 0.0, None),
        ],
    ),
    "mixed-row": (
        "A cube, a half-cylinder, a cylinder and an arch packed in one row.",
        (-0.45, 0.0),
        0.0,
        [
            ("cube", 0.0, -0.0728, 0.0, None),
            ("half-cylinder", 0.0, -0.0226, 0.0, None),
            ("cylinder", 0.0, 0.0250, 0.0, None),
            ("arch", 0.0, 0.0726, 0.0, None),
        ],
    ),
    "cubes-2x2-against-lying-long-block": (
        "A 2 x 2 square of cubes with a long block lying along one side, turned 75 degrees.",
        (-0.55, -0.05),
        75.0,
        [
            ("cube", -0.0251, -0.0251, 0.0, None),
            ("cube", 0.0251, -0.0251, 0.0, None),
            ("cube", -0.0251, 0.0251, 0.0, None),
            ("cube", 0.0251, 0.0251, 0.0, None),
            ("long-block", 0.0, 0.0753, 0.0, "lying"),
        ],
    ),
}


def place(centre, turn_deg, x, y):
    t = math.radians(turn_deg)
    return (
        centre[0] + x * math.cos(t) - y * math.sin(t),
        centre[1] + x * math.sin(t) + y * math.cos(t),
    )


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "scenarios/push-grasp-holdout"
    os.makedirs(out, exist_ok=True)
    for name, (description, centre, turn, blocks) in ARRANGEMENTS.items():
        lines = [f"# {description}", f'name = "{name}"', f'description = "{description}"']
        for shape, x, y, yaw, euler in blocks:
            px, py = place(centre, turn, x, y)
            lines += ["", "[[object]]", f'shape = "{shape}"', f"position = [{px:.4f}, {py:.4f}]"]
            if euler == "lying":
                # Rx(90°)·Ry(b) lays the block's long (z) axis along b − 90° on the table,
                # a square face down.
                lines.append(f"euler_deg = [90.0, {yaw + turn + 90.0:.1f}, 0.0]")
            elif yaw + turn != 0.0:
                lines.append(f"yaw_deg = {yaw + turn:.1f}")
        with open(os.path.join(out, f"{name}.toml"), "w") as f:
            f.write("\n".join(lines) + "\n")
        print(os.path.join(out, f"{name}.toml"))


if __name__ == "__main__":
    main()
