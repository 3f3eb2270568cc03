"""Roughness against the truth: the IRI of 100 m stretches, one trip and merged over trips.

Imported by ``benchmarks/accuracy.py`` (its section "Roughness"); runs on its own too:

    python benchmarks/roughness.py [--trips 5] [--road-m 1200]

For every ISO 8608 class A to D and every speed of 8, 12, 16 and 20 m/s, one simulated
road without features is driven by ``--trips`` different cars (realistic trips: GPS
faults, the city driver's stops, the phone in each of the five mounts in turn, 50 and
100 Hz), each processed by the engine alone. Every stretch the engine reports with a
coverage of at least :data:`MIN_COVERAGE` is placed on the road where its front wheel
really was, and the trips' stretches are merged as the service would merge them: per
100 m of road, the median of the trips' IRIs. The truth is ASTM E1926 on the true
road over the same 100 m (:func:`app.engine.iri.iri`). Seeds are the benchmark's own:
nothing in the engine was tuned on them.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.engine import RecordingError, process_recording  # noqa: E402
from app.engine.iri import iri  # noqa: E402
from app.simulator.halfcar import random_car  # noqa: E402
from app.simulator.phone import MOUNT_KINDS  # noqa: E402
from app.simulator.road import make_road  # noqa: E402
from app.simulator.trip import simulate_trip  # noqa: E402
from benchmarks._common import machine, table  # noqa: E402

CLASSES = ("A", "B", "C", "D")
SPEEDS_MPS = (8.0, 12.0, 16.0, 20.0)
#: The stretches the service aggregates (m) and the engine reports.
STRETCH_M = 100.0
#: A stretch the engine covered less than this share of is left out, as the service
#: leaves it out of the roughness layer.
MIN_COVERAGE = 0.8
#: The target: the merged IRI within this share of the truth, median over stretches.
TARGET_SHARE = 0.15
#: The benchmark's own seeds (roads and cars), apart from every tuning seed.
SEED_BASE = 3_000_000


def _true_iri(road, s0: float, s1: float) -> float:
    """ASTM E1926 on the true road between two of its distances (m)."""
    d, z = np.asarray(road.distance_m), np.asarray(road.elevation_m)
    i0, i1 = np.searchsorted(d, [s0, s1])
    return iri(z[i0:i1], float(d[1] - d[0]))


def drive(road_class: str, speed: float, trips: int, road_m: float, seed: int):
    """Per trip, the engine's stretches placed on the road: (road bin, engine IRI)."""
    road = make_road(seed, road_m, road_class, 0, 0)
    placed: list[list[tuple[int, float]]] = []
    failed = 0
    for k in range(trips):
        rng = np.random.default_rng([seed, k])
        trip = simulate_trip(
            road, random_car(rng), seed=seed * 10 + k, cruise_speed_mps=speed,
            preset="realistic", mount=MOUNT_KINDS[k % len(MOUNT_KINDS)],
            fs_hz=(100.0, 50.0)[k % 2])
        try:
            result = process_recording(trip.recording)
        except RecordingError:
            failed += 1
            continue
        tr, p = trip.truth, result.profile
        rows = []
        for seg in result.roughness:
            if seg.coverage < MIN_COVERAGE or not np.isfinite(seg.iri_m_per_km):
                continue
            # where the front wheel really was when the phone's distance passed the
            # stretch's centre
            t_mid = np.interp(0.5 * (seg.start_m + seg.end_m), p.distance_m, p.t)
            centre = float(np.interp(t_mid, tr.t_s, tr.front_distance_m))
            rows.append((int(centre // STRETCH_M), float(seg.iri_m_per_km)))
        placed.append(rows)
    return road, placed, failed


def evaluate(trips: int, road_m: float) -> tuple[list[list[object]], list[list[object]], float]:
    by_class, by_speed = [], {v: [] for v in SPEEDS_MPS}
    started = time.perf_counter()
    for ci, c in enumerate(CLASSES):
        merged_err, signed, single_err, truths, n_failed = [], [], [], [], 0
        for vi, v in enumerate(SPEEDS_MPS):
            seed = SEED_BASE + 100 * ci + vi
            road, placed, failed = drive(c, v, trips, road_m, seed)
            n_failed += failed
            bins: dict[int, list[float]] = {}
            for rows in placed:
                for b, value in rows:
                    bins.setdefault(b, []).append(value)
            for b, values in bins.items():
                s0, s1 = b * STRETCH_M, (b + 1) * STRETCH_M
                if s1 > road.length_m:
                    continue
                true = _true_iri(road, s0, s1)
                truths.append(true)
                bias = (float(np.median(values)) - true) / true
                err = abs(bias)
                signed.append(bias)
                merged_err.append(err)
                by_speed[v].append(err)
                single_err.extend(abs(x - true) / true for x in values)
        m, s = np.array(merged_err), np.array(single_err)
        by_class.append([
            c, f"{np.min(truths):.1f} to {np.max(truths):.1f}", m.size,
            f"{100 * np.median(m):.1f} %", f"{100 * np.percentile(m, 90):.1f} %",
            f"{100 * np.median(signed):+.1f} %", f"{100 * np.median(s):.1f} %", n_failed])
    rows_speed = [[f"{v:.0f} m/s", len(e), f"{100 * np.median(e):.1f} %",
                   f"{100 * np.percentile(e, 90):.1f} %"] for v, e in by_speed.items()]
    return by_class, rows_speed, time.perf_counter() - started


def report(trips: int = 5, road_m: float = 1200.0) -> str:
    by_class, by_speed, seconds = evaluate(trips, road_m)
    head = (f"### Roughness: IRI of 100 m stretches against the truth (simulated; {trips} trips "
            f"per road, {road_m:.0f} m roads, speeds {', '.join(f'{v:.0f}' for v in SPEEDS_MPS)} "
            f"m/s; target: merged within {100 * TARGET_SHARE:.0f} %, median)\n")
    return "\n".join([
        head,
        table(["ISO 8608 class", "true IRI (m/km)", "stretches", "merged error, median",
               "merged error, p90", "merged bias, median", "one trip's error, median",
               "trips refused"], by_class),
        "",
        table(["speed", "stretches", "merged error, median", "merged error, p90"], by_speed),
        "",
        f"({seconds:.0f} s on {machine()})",
    ])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trips", type=int, default=5, help="trips (cars) per road")
    ap.add_argument("--road-m", type=float, default=1200.0, help="length of each road (m)")
    args = ap.parse_args()
    print(report(args.trips, args.road_m))


if __name__ == "__main__":
    main()
