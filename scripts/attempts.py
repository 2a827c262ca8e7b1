#!/usr/bin/env python3
"""First-attempt success of `odip grasp-eval` runs, broken down by what the grasp was.

    python3 scripts/attempts.py OUT_DIR [OUT_DIR ...] [--compare POLICY OTHER]

Reads each folder's `attempts.jsonl` (one line an attempt, written by `grasp-eval`)
and prints, per policy, the first-attempt success by category, by pre-grasp opening
(the gripper's full opening or narrower), by the approach's tilt from straight down,
and, for the novel box, by how it lay and which of its sides the fingers closed on.
The `nearest` fields are evaluation-only: the simulator's object nearest the TCP.

`--compare` pools the piles of every folder given (a pile is its folder and its seed,
so two runs of the same seeds count as two sets of piles) and prints POLICY's mean of
the categories' first-attempt success minus OTHER's,
with a paired 95 % bootstrap interval over the pooled piles: the interval `grasp-eval`
gives for one run (`comparisons.json`), over several. It then does the same for the
objects picked at the first try over all the objects in the piles (the piles' sizes
come from each folder's `results.json`): an object a policy never tried, because it
proposed nothing or ran out of attempts, counts as not picked. A first try is one made
with no miss since the pile's start or the last success, as `grasp-eval` counts it.
It also prints each policy's attempts per object removed and its cleared piles, pooled.
"""
import argparse
import collections
import json
import pathlib
import random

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


def pile_counts(rows, policy):
    """Per category, per pile (folder, seed): [first-attempt successes, first attempts]."""
    counts = collections.defaultdict(lambda: collections.defaultdict(lambda: [0, 0]))
    for r in rows:
        if r["policy"] == policy and r["first"]:
            c = counts[r["category"]][(r["run"], r["seed"])]
            c[0] += int(r["success"])
            c[1] += 1
    return counts


def pile_objects(results, policy, counts):
    """`pile_counts` with each pile's size, from `results.json`, as the trials:
    per category, per pile (folder, seed): [first-try successes, objects in the pile]."""
    out = collections.defaultdict(lambda: collections.defaultdict(lambda: [0, 0]))
    for row in results:
        if row["policy"] != policy or row["category"] == "all":
            continue
        for pile in row["per_pile"]:
            key = (row["run"], pile["seed"])
            ok = counts[row["category"]][key][0] if key in counts[row["category"]] else 0
            if ok != pile["first_successes"]:
                raise SystemExit(f"{row['run']}: {policy} {row['category']} pile {pile['seed']}: attempts.jsonl has {ok} first successes, results.json {pile['first_successes']}")
            out[row["category"]][key] = [ok, pile["objects"]]
    return out


def totals(results, policy):
    """Pooled over every folder: (attempts, objects removed, cleared piles, piles)."""
    piles = [p for r in results if r["policy"] == policy and r["category"] != "all" for p in r["per_pile"]]
    return sum(p["attempts"] for p in piles), sum(p["removed"] for p in piles), sum(p["cleared"] for p in piles), len(piles)


def mean_of_rates(counts, pick):
    """The mean over categories of each category's pooled rate over the piles `pick`."""
    rates = []
    for cat, seeds in pick.items():
        s = sum(counts[cat][k][0] for k in seeds)
        n = sum(counts[cat][k][1] for k in seeds)
        rates.append(s / n if n else 0.0)
    return sum(rates) / len(rates)


def compare(rows, policy, other, results=None, resamples=2000, seed=0):
    a, b = pile_counts(rows, policy), pile_counts(rows, other)
    paired(a, b, policy, other, "first attempts", resamples, seed)
    if results is None:
        print("picked first per object: not computed, a folder has no results.json")
        return
    a, b = pile_objects(results, policy, a), pile_objects(results, other, b)
    paired(a, b, policy, other, "picked first per object", resamples, seed)
    for name in (policy, other):
        attempts, removed, cleared, piles = totals(results, name)
        print(f"  {name}: {attempts / max(removed, 1):.2f} attempts per object removed, {cleared} of {piles} piles cleared")


def paired(a, b, policy, other, what, resamples, seed):
    # the piles both policies ran (a pile where one made no first attempt counts as 0 of 0)
    piles = {cat: sorted(set(a[cat]) | set(b[cat])) for cat in sorted(set(a) | set(b))}
    if not piles:
        raise SystemExit(f"no first attempts of {policy!r} or {other!r} in these folders")
    rng = random.Random(seed)
    diffs = []
    for _ in range(resamples):
        pick = {cat: [rng.choice(seeds) for _ in seeds] for cat, seeds in piles.items()}
        diffs.append(mean_of_rates(a, pick) - mean_of_rates(b, pick))
    diffs.sort()
    at = lambda q: diffs[min(round(q * (len(diffs) - 1)), len(diffs) - 1)]
    d = mean_of_rates(a, piles) - mean_of_rates(b, piles)
    n = sum(len(v) for v in piles.values())
    print(f"{what}: {policy} {100 * mean_of_rates(a, piles):.1f} %, {other} {100 * mean_of_rates(b, piles):.1f} % over {n} piles:")
    print(f"  {policy} - {other}: {100 * d:+.1f} points, paired 95 % interval over piles {100 * at(0.025):+.1f} to {100 * at(0.975):+.1f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", help="grasp-eval --out folders")
    ap.add_argument("--compare", nargs=2, metavar=("POLICY", "OTHER"))
    args = ap.parse_args(argv)
    rows, results = [], []
    for run, d in enumerate(args.dirs):
        path = pathlib.Path(d) / "attempts.jsonl"
        rows += [dict(json.loads(line), run=run) for line in path.read_text().splitlines() if line.strip()]
        summary = pathlib.Path(d) / "results.json"
        if results is not None and summary.exists():
            results += [dict(r, run=run) for r in json.loads(summary.read_text())]
        else:
            results = None
    if args.compare:
        compare(rows, *args.compare, results=results)
        return
    for policy in dict.fromkeys(r["policy"] for r in rows):
        print(f"{policy}: first attempts")
        table = breakdown([r for r in rows if r["policy"] == policy])
        for (group, key), (n, ok) in sorted(table.items()):
            print(f"  {group:9} {key:42} {n:5d}  {100.0 * ok / n:5.1f} %")


if __name__ == "__main__":
    main()
