"""Recovery maps: where a controller's limits are (`balance-mpc map`).

    from balance_mpc.diagrams.map_spec import MapSpec
    from balance_mpc.diagrams.recovery_map import run_map
    result = run_map(MapSpec(magnitudes_mps=[0.3, 0.6, 0.9]), output_dir="map")
    print(result.thresholds)

A map runs a push-recovery simulation for every combination of its spec's axes
(`map_spec.MapSpec`), judges each by the criteria of `map_outcome`, and takes, along each
direction (and every other axis but the magnitude), the threshold T: the largest
magnitude up to which every run recovers, with the band above it up to the largest
magnitude any run recovers at. Outputs (`write_outputs`): rows.csv and rows.json (every
input and outcome field), thresholds.json, spec.yaml, timing.json (wall times, kept apart
so that the others are byte-identical for one spec whatever the workers or the engine),
map.png, and scenarios/run_<index>.yaml for every row, which `balance-mpc push
--scenario` replays.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence

import yaml

from balance_mpc.diagrams.map_runs import (GROUP_FIELDS, MapRun, bisection_round,
                                           expand_grid, make_runs, near_threshold_points,
                                           scenario_for_run)
from balance_mpc.diagrams.map_spec import MapSpec, bisection_of, dump_map_spec
from balance_mpc.models.errors import require

NO_HOLES_BAND_MPS = 0.05
"""A map has no holes along a direction when its band is at most this wide (m/s)."""
FLOAT_DIGITS = 10
"""Significant digits of the floats in rows and thresholds files."""


def thresholds(rows: Sequence[Dict[str, Any]], *, key: str = "recovered",
               no_holes_band_mps: float = NO_HOLES_BAND_MPS) -> List[Dict[str, Any]]:
    """The threshold and band of each group of rows (all axes but magnitude and seed).

    With the group's magnitudes m_1 < ... < m_n, a magnitude recovers when every row at
    it has `key` true. T is the largest m_j such that m_1..m_j all recover (None when
    m_1 does not); U is the largest magnitude at which any row recovers (None when
    none does); the band is U - T, and "no holes" means it is at most
    `no_holes_band_mps` (or nothing recovers at all).

    Returns:
        One dict per group, in the order the groups first appear: the group's fields,
        threshold_mps, upper_mps, band_mps, no_holes, above_grid (every magnitude
        recovered: T is a lower bound), magnitudes (how many), runs.
    """
    by_group: Dict[tuple, Dict[float, List[bool]]] = {}
    for r in rows:
        g = tuple(r[k] for k in GROUP_FIELDS)
        by_group.setdefault(g, {}).setdefault(float(r["delta_v_mps"]), []).append(
            bool(r[key]))
    out = []
    for g, mags in by_group.items():
        ms = sorted(mags)
        t = None
        for m in ms:
            if not all(mags[m]):
                break
            t = m
        recovering = [m for m in ms if any(mags[m])]
        u = recovering[-1] if recovering else None
        band = None if t is None or u is None else u - t
        out.append({**dict(zip(GROUP_FIELDS, g)), "criterion": key, "threshold_mps": t,
                    "upper_mps": u, "band_mps": band,
                    "no_holes": u is None or (band is not None
                                              and band <= no_holes_band_mps + 1e-12),
                    "above_grid": t == ms[-1], "magnitudes": len(ms),
                    "runs": sum(len(v) for v in mags.values())})
    return out


def _plain(v):
    """A value as it goes into a file: floats to FLOAT_DIGITS digits, NaN to None."""
    if isinstance(v, bool) or v is None or isinstance(v, (int, str)):
        return v
    f = float(v)
    return None if not math.isfinite(f) else float(f"{f:.{FLOAT_DIGITS}g}")


def rows_csv(rows: Sequence[Dict[str, Any]]) -> str:
    """The rows as CSV text: one column per field, n/a where a field does not apply."""
    if not rows:
        return ""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = list(rows[0])
    w.writerow(cols)
    for r in rows:
        cells = []
        for c in cols:
            v = _plain(r[c])
            cells.append("n/a" if v is None else "true" if v is True else "false"
                         if v is False else repr(v) if isinstance(v, float) else str(v))
        w.writerow(cells)
    return buf.getvalue()


def json_text(obj) -> str:
    """JSON text of rows or thresholds, with floats to FLOAT_DIGITS digits."""
    def clean(o):
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        return _plain(o)
    return json.dumps(clean(obj), indent=1) + "\n"


def scenario_yaml(run: MapRun) -> str:
    """The run's scenario as a YAML file that `balance-mpc push --scenario` reads."""
    return yaml.safe_dump(dataclasses.asdict(scenario_for_run(run)), sort_keys=False)


@dataclass
class MapResult:
    """What run_map produced.

    Attributes:
        spec: the spec.
        runs: the runs, by index.
        rows: their rows, by index.
        thresholds: thresholds(rows) for the map's "recovered" (every criterion)
            followed by those for "recovered_verdict" (no fall, at rest).
        wall_s: wall time of the map (s).
        workers: the worker count.
        engine: "local" or "dask".
    """

    spec: MapSpec
    runs: List[MapRun]
    rows: List[Dict[str, Any]]
    thresholds: List[Dict[str, Any]]
    wall_s: float
    workers: int
    engine: str


def print_progress(done: int, total: int, elapsed_s: float) -> None:
    """A progress bar with an ETA on stderr (total is the runs known so far)."""
    width = 30
    filled = int(width * done / total) if total else width
    eta = elapsed_s / done * (total - done) if done else math.nan
    eta_text = f"ETA {eta:5.0f} s" if math.isfinite(eta) else "ETA    ? s"
    sys.stderr.write(f"\r  map [{'#' * filled}{'.' * (width - filled)}] {done}/{total} "
                     f"runs, {elapsed_s:5.0f} s, {eta_text}")
    sys.stderr.flush()
    if done == total:
        sys.stderr.write("\n")


def run_map(spec: MapSpec, *, output_dir: Optional[str] = None, workers: int = 1,
            engine: str = "local", progress: Optional[Callable[[int, int, float], None]]
            = print_progress, engine_options: Optional[dict] = None) -> MapResult:
    """Runs a recovery map and (when `output_dir` is given) writes its outputs.

    Args:
        spec: the map.
        output_dir: the folder for write_outputs, or None for none.
        workers: worker processes (1: runs in this process).
        engine: "local" (worker processes on this machine) or "dask" (a Dask
            cluster: the `map-cluster` extra).
        progress: progress(done, total, elapsed_s) after each run, or None.
        engine_options: for "dask", {"address": a scheduler's address} to use a
            running cluster; without it a LocalCluster of `workers` processes.

    Returns:
        The MapResult; rows and thresholds depend only on the spec.
    """
    from balance_mpc.diagrams.map_engines import make_engine
    require(isinstance(workers, int) and workers >= 1, "workers", workers,
            "an integer >= 1")
    start = time.perf_counter()
    runs: List[MapRun] = []
    rows: List[Dict[str, Any]] = []
    with make_engine(engine, workers, **(engine_options or {})) as ev:
        def evaluate(new: List[MapRun], planned: int) -> None:
            base = len(rows)

            def tick(done: int) -> None:
                if progress is not None:
                    progress(base + done, base + planned, time.perf_counter() - start)
            runs.extend(new)
            rows.extend(ev.run(new, tick))

        # Perturbations near the threshold: the nominal map first, then the
        # perturbed runs at the magnitudes near each group's nominal threshold.
        near = spec.perturbation.count > 0 and \
            spec.perturbation.near_threshold_mps is not None
        seeds = "nominal" if near else "all"
        if bisection_of(spec) is None:
            grid = expand_grid(spec, seeds=seeds)
            evaluate(grid, len(grid))
        else:
            brackets, points = bisection_round(spec, None, rows)
            while points:
                new = make_runs(spec, points, first_index=len(runs), seeds=seeds)
                evaluate(new, len(new))
                brackets, points = bisection_round(spec, brackets, rows)
        if near:
            new = make_runs(spec, near_threshold_points(spec, rows), first_index=len(runs),
                            seeds="perturbed")
            evaluate(new, len(new))
    found = thresholds(rows) + thresholds(rows, key="recovered_verdict")
    result = MapResult(spec, runs, rows, found, time.perf_counter() - start, workers,
                       engine)
    if output_dir is not None:
        write_outputs(result, output_dir)
    return result


def write_outputs(result: MapResult, output_dir: str) -> List[str]:
    """Writes a map's files into `output_dir` (created if missing).

    Returns:
        The names written (scenarios/ counted once).
    """
    from balance_mpc.diagrams.map_plots import plot_map
    os.makedirs(os.path.join(output_dir, "scenarios"), exist_ok=True)
    files = {"rows.csv": rows_csv(result.rows), "rows.json": json_text(result.rows),
             "thresholds.json": json_text(result.thresholds),
             "spec.yaml": dump_map_spec(result.spec)}
    n = len(result.rows)
    files["timing.json"] = json.dumps({
        "runs": n, "wall_s": result.wall_s, "workers": result.workers,
        "engine": result.engine,
        "runs_per_s": n / result.wall_s if result.wall_s > 0 else None}, indent=1) + "\n"
    for name, text in files.items():
        with open(os.path.join(output_dir, name), "w", encoding="utf-8") as f:
            f.write(text)
    for run in result.runs:
        with open(os.path.join(output_dir, "scenarios", f"run_{run.index:04d}.yaml"), "w",
                  encoding="utf-8") as f:
            f.write(scenario_yaml(run))
    fig = plot_map(result.rows, result.thresholds, title=result.spec.name)
    fig.savefig(os.path.join(output_dir, "map.png"), dpi=110)
    return list(files) + ["map.png", "scenarios/"]
