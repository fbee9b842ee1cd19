"""The tables of benchmarks/README.md, from the output folder of `balance-mpc map`.

    python benchmarks/map_summary.py DIR [DIR ...]

Prints, per folder: each group's threshold T and band for every criterion and for "no
fall + at rest" alone; which criteria fail, and at which magnitudes, per direction;
and, with a perturbation axis, how many perturbed runs flip the nominal run's verdict.
Not a test: nothing here passes or fails.
"""

from __future__ import annotations

import argparse
import collections
import json
import os


def _mps(x) -> str:
    return "none" if x is None else f"{x:.3f}"


def summarize(folder: str) -> None:
    """Prints the tables of one map's folder."""
    with open(os.path.join(folder, "rows.json")) as f:
        rows = json.load(f)
    with open(os.path.join(folder, "thresholds.json")) as f:
        found = json.load(f)
    with open(os.path.join(folder, "timing.json")) as f:
        timing = json.load(f)
    print(f"== {folder}: {timing['runs']} runs, {timing['wall_s']:.0f} s wall, "
          f"{timing['workers']} workers ({timing['engine']})")
    print("| model | strategy | direction | onset | criterion | T (m/s) | band (m/s) | "
          "no holes |")
    print("|---|---|---|---|---|---|---|---|")
    for t in found:
        print(f"| {t['model']} | {t['strategy']} | {t['direction_deg']:g} | {t['onset']} | "
              f"{t['criterion']} | {_mps(t['threshold_mps'])}"
              f"{' (above grid)' if t['above_grid'] else ''} | {_mps(t['band_mps'])} | "
              f"{'yes' if t['no_holes'] else 'no'} |")
    fails = collections.defaultdict(list)
    for r in rows:
        for c in r["failed"].split():
            fails[(r["model"], r["strategy"], r["direction_deg"], r["onset"], c)].append(
                r["delta_v_mps"])
    print("\nfailing criteria (magnitudes in m/s, nominal and perturbed runs):")
    for (model, strategy, d, onset, c), ms in sorted(fails.items()):
        ms = sorted(set(ms))
        print(f"  {model} {strategy} {d:g} deg {onset}: {c:10s} {len(ms):2d} magnitudes, "
              f"from {ms[0]:.3f}: " + " ".join(f"{m:.3f}" for m in ms))
    by_point = collections.defaultdict(dict)
    for r in rows:
        key = tuple(r[k] for k in ("model", "strategy", "direction_deg", "onset",
                                   "delta_v_mps"))
        by_point[key][r["seed"]] = (r["recovered"], r["recovered_verdict"])
    flips = collections.Counter()
    for seeds in by_point.values():
        if -1 not in seeds or len(seeds) == 1:
            continue
        nominal = seeds[-1]
        for seed, outcome in seeds.items():
            if seed < 0:
                continue
            flips["perturbed runs"] += 1
            flips["all criteria: nominal yes -> no"] += nominal[0] and not outcome[0]
            flips["all criteria: nominal no -> yes"] += outcome[0] and not nominal[0]
            flips["at rest: nominal yes -> no"] += nominal[1] and not outcome[1]
            flips["at rest: nominal no -> yes"] += outcome[1] and not nominal[1]
    if flips:
        print("\nperturbation: " + ", ".join(f"{k} {v}" for k, v in flips.items()))
    print()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+", help="output folders of balance-mpc map")
    for folder in ap.parse_args(argv).folders:
        summarize(folder)


if __name__ == "__main__":
    main()
