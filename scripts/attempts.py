#!/usr/bin/env python3
"""First-attempt success of `odip grasp-eval` runs, broken down by what the grasp was.

    python3 scripts/attempts.py OUT_DIR [OUT_DIR ...]

Reads each folder's `attempts.jsonl` (one line an attempt, written by `grasp-eval`)
and prints, per policy, the first-attempt success by category, by pre-grasp opening
(the gripper's full opening or narrower), by the approach's tilt from straight down,
and, for the novel box, by how it lay and which of its sides the fingers closed on.
The `nearest` fields are evaluation-only: the simulator's object nearest the TCP.
"""
import collections
import json
import pathlib
import sys

BOX_SIDES = "3 6 8".split()  # the box's extents along its x, y, z, cm


def breakdown(rows):
    table = collections.defaultdict(lambda: [0, 0])

    def add(key, ok):
        table[key][0] += 1
        table[key][1] += ok

    for r in rows:
        if not r["first"]:
            continue
        ok = int(r["success"])
        add(("category", r["category"]), ok)
        add(("opening", "full" if r["at_max_opening"] else "narrower"), ok)
        add(("tilt", "< 20 deg" if r["tilt_deg"] < 20 else ">= 20 deg"), ok)
        n = r.get("nearest")
        if r["category"] == "box" and n and n["category"] == "box":
            key = f"{BOX_SIDES[n['up_axis']]} cm tall, closed across {BOX_SIDES[n['closing_axis']]} cm"
            add(("box", key), ok)
    return table


def main(dirs):
    rows = []
    for d in dirs:
        path = pathlib.Path(d) / "attempts.jsonl"
        rows += [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    for policy in dict.fromkeys(r["policy"] for r in rows):
        print(f"{policy}: first attempts")
        table = breakdown([r for r in rows if r["policy"] == policy])
        for (group, key), (n, ok) in sorted(table.items()):
            print(f"  {group:9} {key:42} {n:5d}  {100.0 * ok / n:5.1f} %")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
