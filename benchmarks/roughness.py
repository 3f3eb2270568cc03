"""Roughness against the truth: the IRI of 100 m stretches, one trip and merged over trips.

Imported by ``benchmarks/accuracy.py`` (its section "Roughness"); runs on its own too:

    python benchmarks/roughness.py [--trips 5] [--road-m 1200]
    python benchmarks/roughness.py --survey   # where the engine's band and its gain come from

For every ISO 8608 class A to D and every speed of 8, 12, 16 and 20 m/s, one simulated
road without features is driven by ``--trips`` different cars (realistic trips: GPS
faults, the city driver's stops, the phone in each of the five mounts in turn, 50 and
100 Hz), each processed by the engine alone. Every stretch the engine reports with a
coverage of at least :data:`MIN_COVERAGE` is placed on the road where its front wheel
really was, and the trips' stretches are merged as the service would merge them: per
100 m of road, the median of the trips' IRIs. The truth is ASTM E1926 on the true
road over the same 100 m (:func:`app.engine.iri.iri`). Seeds are the benchmark's own:
nothing in the engine was tuned on them.

``--survey`` drives the same kind of trips on the tuning seeds instead and prints, band
by band of wavelengths, the engine profile's amplitude over the true road's (the square
root of their power spectra's ratio, Welch, on the same distance grid): the band where
it stays closest to one across mounts and speeds is where the engine measures the
road's level, and its median there is ``EngineConfig.roughness_band_gain``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scipy.signal import welch  # noqa: E402

from app.engine import EngineConfig, RecordingError, process_recording  # noqa: E402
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
#: The seeds the survey (``--survey``) drives: the engine's roughness band and gain were
#: chosen on these.
TUNING_SEED_BASE = 5_000_000
#: Bands of wavelengths (m) the survey compares, and the Welch segment it uses (m).
SURVEY_BANDS_M = ((6.0, 22.0), (8.0, 30.0), (11.0, 22.0), (11.0, 30.0), (15.0, 30.0),
                  (11.0, 40.0))
SURVEY_SEGMENT_M = 64.0
#: Waviness of the extra class C roads that show how far the engine's w = 2 carries.
WAVINESS_CHECK = (1.5, 2.0, 2.5)


def _true_iri(road, s0: float, s1: float) -> float:
    """ASTM E1926 on the true road between two of its distances (m)."""
    d, z = np.asarray(road.distance_m), np.asarray(road.elevation_m)
    i0, i1 = np.searchsorted(d, [s0, s1])
    return iri(z[i0:i1], float(d[1] - d[0]))


def _trips(road, speed: float, trips: int, seed: int):
    """The benchmark's trips over one road, processed: (k, trip, result or None)."""
    for k in range(trips):
        rng = np.random.default_rng([seed, k])
        trip = simulate_trip(
            road, random_car(rng), seed=seed * 10 + k, cruise_speed_mps=speed,
            preset="realistic", mount=MOUNT_KINDS[k % len(MOUNT_KINDS)],
            fs_hz=(100.0, 50.0)[k % 2])
        try:
            yield k, trip, process_recording(trip.recording)
        except RecordingError:
            yield k, trip, None


def drive(road_class: str, speed: float, trips: int, road_m: float, seed: int,
          waviness: float = 2.0):
    """Per trip, the engine's stretches placed on the road: (road bin, engine IRI)."""
    road = make_road(seed, road_m, road_class, 0, 0, waviness=waviness)
    placed: list[list[tuple[int, float]]] = []
    failed = 0
    for _, trip, result in _trips(road, speed, trips, seed):
        if result is None:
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


def _merged(road_class: str, speed: float, trips: int, road_m: float, seed: int,
            waviness: float = 2.0):
    """One road's stretches: (truth, merged error signed, one trip's errors), trips refused."""
    road, placed, failed = drive(road_class, speed, trips, road_m, seed, waviness)
    bins: dict[int, list[float]] = {}
    for rows in placed:
        for b, value in rows:
            bins.setdefault(b, []).append(value)
    out = []
    for b, values in bins.items():
        s0, s1 = b * STRETCH_M, (b + 1) * STRETCH_M
        if s1 > road.length_m:
            continue
        true = _true_iri(road, s0, s1)
        out.append((true, (float(np.median(values)) - true) / true,
                    [abs(x - true) / true for x in values]))
    return out, failed


def evaluate(trips: int, road_m: float) -> tuple[list[list[object]], list[list[object]], float]:
    by_class, by_speed = [], {v: [] for v in SPEEDS_MPS}
    started = time.perf_counter()
    for ci, c in enumerate(CLASSES):
        merged_err, signed, single_err, truths, n_failed = [], [], [], [], 0
        for vi, v in enumerate(SPEEDS_MPS):
            stretches, failed = _merged(c, v, trips, road_m, SEED_BASE + 100 * ci + vi)
            n_failed += failed
            for true, bias, singles in stretches:
                truths.append(true)
                signed.append(bias)
                merged_err.append(abs(bias))
                by_speed[v].append(abs(bias))
                single_err.extend(singles)
        m, s = np.array(merged_err), np.array(single_err)
        by_class.append([
            c, f"{np.min(truths):.1f} to {np.max(truths):.1f}", m.size,
            f"{100 * np.median(m):.1f} %", f"{100 * np.percentile(m, 90):.1f} %",
            f"{100 * np.median(signed):+.1f} %", f"{100 * np.median(s):.1f} %", n_failed])
    rows_speed = [[f"{v:.0f} m/s", len(e), f"{100 * np.median(e):.1f} %",
                   f"{100 * np.percentile(e, 90):.1f} %"] for v, e in by_speed.items()]
    return by_class, rows_speed, time.perf_counter() - started


def waviness_rows(trips: int, road_m: float) -> list[list[object]]:
    """Class C roads whose spectrum falls faster or slower than ISO 8608's w = 2, which
    the engine's IRI assumes: how far the assumption carries."""
    rows = []
    for w in WAVINESS_CHECK:
        errors, signed = [], []
        for vi, v in enumerate(SPEEDS_MPS):
            stretches, _ = _merged("C", v, trips, road_m, SEED_BASE + 10_000 + vi, w)
            errors += [abs(b) for _, b, _ in stretches]
            signed += [b for _, b, _ in stretches]
        rows.append([f"{w:g}", len(errors), f"{100 * np.median(errors):.1f} %",
                     f"{100 * np.median(signed):+.1f} %"])
    return rows


def report(trips: int = 5, road_m: float = 1200.0) -> str:
    by_class, by_speed, seconds = evaluate(trips, road_m)
    started = time.perf_counter()
    by_waviness = waviness_rows(trips, road_m)
    seconds += time.perf_counter() - started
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
        "Class C roads of another waviness (ISO 8608's w; the engine assumes 2), all speeds:",
        "",
        table(["waviness w", "stretches", "merged error, median", "merged bias, median"],
              by_waviness),
        "",
        f"({seconds:.0f} s on {machine()})",
    ])


def _band_ratios(trip, result, road) -> dict[tuple[float, float], float]:
    """The profile's amplitude over the true road's in each survey band, on the longest
    run of the profile (the true road sampled where the front wheel really was)."""
    p, tr = result.profile, trip.truth
    front = np.interp(p.t, tr.t_s, tr.front_distance_m)
    truth = np.interp(front, road.distance_m, road.elevation_m)
    finite = np.flatnonzero(np.isfinite(p.elevation_m))
    if finite.size == 0:
        return {}
    run = max(np.split(finite, np.flatnonzero(np.diff(finite) > 1) + 1), key=len)
    dx = p.spacing_m
    if run.size * dx < 4 * SURVEY_SEGMENT_M:
        return {}

    def spectrum(z):
        x = np.arange(z.size)
        return welch(z - np.polyval(np.polyfit(x, z, 1), x), 1.0 / dx,
                     nperseg=int(SURVEY_SEGMENT_M / dx))

    n, engine = spectrum(p.elevation_m[run])
    _, true = spectrum(truth[run])
    out = {}
    for lo, hi in SURVEY_BANDS_M:
        m = (n >= 1.0 / hi) & (n <= 1.0 / lo)
        out[(lo, hi)] = float(np.sqrt(np.sum(engine[m]) / np.sum(true[m])))
    return out


def survey(trips: int = 5, road_m: float = 1200.0) -> str:
    """The table that chose the engine's roughness band and its gain (tuning seeds)."""
    by_band: dict[tuple[float, float], list[float]] = {b: [] for b in SURVEY_BANDS_M}
    by_mount: dict[str, list[float]] = {}
    chosen = EngineConfig().roughness_band_m
    for ci, c in enumerate(CLASSES):
        for vi, v in enumerate(SPEEDS_MPS):
            seed = TUNING_SEED_BASE + 100 * ci + vi
            road = make_road(seed, road_m, c, 0, 0)
            for k, trip, result in _trips(road, v, trips, seed):
                ratios = _band_ratios(trip, result, road) if result is not None else {}
                for band, r in ratios.items():
                    by_band[band].append(r)
                if chosen in ratios:
                    by_mount.setdefault(MOUNT_KINDS[k % len(MOUNT_KINDS)], []).append(
                        ratios[chosen])

    def row(name, values):
        x = np.array(values)
        return [name, x.size, f"{np.median(x):.2f}", f"{np.percentile(x, 10):.2f}",
                f"{np.percentile(x, 90):.2f}", f"{np.median(np.abs(np.log(x))):.2f}"]

    head = ["band (m)", "trips", "amplitude ratio, median", "p10", "p90", "median |log|"]
    return "\n".join([
        f"### Survey: the engine profile's amplitude over the road's, by band (simulated, "
        f"tuning seeds {TUNING_SEED_BASE:,}+)\n",
        table(head, [row(f"{lo:g} to {hi:g}", v) for (lo, hi), v in by_band.items()]),
        "",
        table(["mount (band " + " to ".join(f"{b:g}" for b in chosen) + " m)"] + head[1:],
              [row(m, v) for m, v in by_mount.items()]),
        "",
        f"(engine: band {chosen[0]:g} to {chosen[1]:g} m, gain "
        f"{EngineConfig().roughness_band_gain:g}; {machine()})",
    ])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trips", type=int, default=5, help="trips (cars) per road")
    ap.add_argument("--road-m", type=float, default=1200.0, help="length of each road (m)")
    ap.add_argument("--survey", action="store_true",
                    help="print the band survey on the tuning seeds instead")
    args = ap.parse_args()
    print(survey(args.trips, args.road_m) if args.survey else report(args.trips, args.road_m))


if __name__ == "__main__":
    main()
