"""Real phones in real cars: the engine on the real export and on realistic simulated trips.

Imported by ``benchmarks/accuracy.py`` (its section "Real phones in real cars"); runs on
its own too:

    python benchmarks/realworld.py [--trips 40] [--tuning] [--misses]

The real recording is found at ``$PAVETRACE_REALDATA`` or in a folder
``shared/realdata`` next to the clone; it is not part of the repository. The simulated
trips are :func:`app.simulator.scenario.realistic_trip` on its held-out seeds, which
nothing in the engine was tuned on.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import signal
from scipy.integrate import trapezoid

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.engine import RecordingError, process_recording  # noqa: E402
from app.engine.orientation import vertical_acceleration  # noqa: E402
from app.engine.robust import robust_sigma  # noqa: E402
from app.simulator.phone import MOUNT_KINDS  # noqa: E402
from app.simulator.scenario import (  # noqa: E402
    HELD_OUT_SEEDS,
    REALISTIC_KINDS,
    TUNING_SEEDS,
    is_target,
    realistic_trip,
    score,
)
from benchmarks._common import machine, table  # noqa: E402

#: A feature shorter than this is "short and sharp": shorter than a tyre's contact
#: patch plus its own rounding (metal bumps 0.3 to 0.6 m, expansion joints, pothole
#: edges), which the car feels as an impact rather than a shape.
SHORT_FEATURE_M = 0.6
#: Features longer than this are "longer than the tyre contact": heights are scored.
TYRE_CONTACT_M = 0.3
#: Grooves narrower than this are expansion joints: a tyre of radius 0.3 m dips into a
#: 8 cm groove by about 3 mm (R - sqrt(R^2 - (w/2)^2)), and the simulator models no
#: impact at their edges, so the simulated car hardly feels them; they are counted
#: apart from the short sharp features a car feels.
JOINT_M = 0.1
#: A naive detection within this many seconds of a wheel crossing a feature is a hit.
NAIVE_MATCH_S = 0.5


def realdata_dir() -> Path:
    beside = Path(__file__).resolve().parents[2] / "shared" / "realdata"
    return Path(os.environ.get("PAVETRACE_REALDATA", beside))


def naive_peaks(t: np.ndarray, xyz: np.ndarray, *, cutoff_hz: float = 3.0,
                sigmas: float = 5.0, merge_s: float = 1.0) -> np.ndarray:
    """The baseline the issue compares with: peaks of the vertical acceleration high-passed
    above 3 Hz beyond five robust sigmas, one per second. Returns their times."""
    v = vertical_acceleration(t, xyz)
    sos = signal.butter(4, cutoff_hz, "highpass", fs=v.fs, output="sos")
    hp = signal.sosfiltfilt(sos, v.acc)
    over = np.flatnonzero(np.abs(hp) > sigmas * robust_sigma(hp))
    times: list[float] = []
    for i in over:
        ti = v.t0 + i / v.fs
        if not times or ti - times[-1] > merge_s:
            times.append(ti)
    return np.array(times)


@dataclass
class Tally:
    """Counts over the simulated trips."""

    km: float = 0.0
    trips: int = 0
    one_part: int = 0
    score: object = None
    short_found: int = 0
    short_total: int = 0
    joints_found: int = 0
    joints_total: int = 0
    naive_short_found: int = 0
    naive_false: int = 0
    engine_false: int = 0
    heights: list[float] = field(default_factory=list)
    severity: list[float] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    seconds: float = 0.0
    by_kind: dict[str, list[int]] = field(default_factory=dict)
    #: One line per target feature missed and per false anomaly (``--misses``).
    misses: list[str] = field(default_factory=list)


def simulated(n: int, seeds=HELD_OUT_SEEDS) -> Tally:
    tally = Tally()
    for seed in list(seeds)[:n]:
        trip = realistic_trip(seed)
        kind = REALISTIC_KINDS[seed % len(REALISTIC_KINDS)]
        mount = MOUNT_KINDS[(seed // len(REALISTIC_KINDS)) % len(MOUNT_KINDS)]
        rec = trip.recording
        t0 = time.perf_counter()
        try:
            result = process_recording(rec)
        except RecordingError as exc:
            tally.failed.append(f"{seed} ({kind}): {exc}")
            continue
        tally.seconds += time.perf_counter() - t0
        tally.trips += 1
        tally.km += result.distance_m / 1000
        tally.one_part += result.diagnostics.parts == 1
        sc = score(trip, result.anomalies)
        tally.score = sc if tally.score is None else tally.score + sc
        tally.engine_false += len(sc.false_positives)
        where = f"seed {seed} ({kind}, {mount})"
        tally.misses += [f"missed: {where}: {m.type} {100 * m.true_height_m:.1f} cm x "
                         f"{m.true_length_m:.2f} m" for m in sc.matches
                         if m.detected is None and is_target(m)]
        tally.misses += [f"false: {where}: {a.type} {100 * a.height_m:.1f} cm x {a.length_m:.2f} m "
                         f"at {a.speed_mps:.1f} m/s ({a.detected_by})" for a in sc.false_positives]
        found = tally.by_kind.setdefault(kind, [0, 0])
        found[0] += sum(m.detected is not None for m in sc.matches)
        found[1] += len(sc.matches)
        # short sharp features: by the engine, and by the naive detector
        naive = naive_peaks(rec.accelerometer.t, rec.accelerometer.xyz)
        hit = np.zeros(naive.size, bool)
        for f, m in zip(trip.truth.features, sc.matches, strict=True):
            length = f.feature.length_m
            near = (np.abs(naive - f.t_centre_s) <= NAIVE_MATCH_S) | (
                np.abs(naive - f.t_rear_centre_s) <= NAIVE_MATCH_S)
            hit |= near
            if length < JOINT_M:
                tally.joints_total += 1
                tally.joints_found += m.detected is not None
            elif length < SHORT_FEATURE_M:
                tally.short_total += 1
                tally.short_found += m.detected is not None
                tally.naive_short_found += bool(near.any())
            elif m.detected is not None and length <= 8.0 and m.detected.height_resolved:
                tally.heights.append(m.height_error_m)
            if m.detected is not None and np.isfinite(m.detected.severity_mps2):
                tally.severity.append(m.detected.severity_mps2)
        tally.naive_false += int((~hit).sum())
    return tally


def real_rows() -> list[list[object]]:
    from app.importers import load_path

    path = realdata_dir() / "phyphox-city-drive-bad-road.zip"
    if not path.is_file():
        return [["(the real export is missing)", "-", str(path)]]
    rec = load_path(str(path)).recording
    result = process_recording(rec)
    ok = np.isfinite(rec.gps.speed)
    doppler = trapezoid(rec.gps.speed[ok], rec.gps.t[ok])
    d = result.diagnostics
    iri = [r.iri_m_per_km for r in result.roughness]
    return [
        ["distance against the GPS's own speed", "within 3 %",
         f"{100 * (result.distance_m / doppler - 1):+.1f} % ({result.distance_m:.0f} m against "
         f"{doppler:.0f} m)"],
        ["parts (the phone stayed in its holder)", "1", str(d.parts)],
        ["GPS fixes left out", "-", f"{d.gps_fixes_rejected} of "
         f"{d.gps_fixes_used + d.gps_fixes_rejected}; {d.untrusted_distance_m:.0f} m of "
         "distance not trusted and left out"],
        ["100 m stretches, lowest IRI", "no stretch under 0.5 m/km",
         f"{len(iri)} stretches, IRI {min(iri):.1f} to {max(iri):.1f} m/km"],
        ["anomalies", "-", f"{len(result.anomalies)} ("
         f"{sum(a.detected_by != 'profile' for a in result.anomalies)} felt as impacts)"],
    ]


def simulated_rows(tally: Tally) -> list[list[object]]:
    sc = tally.score
    h = np.array(tally.heights)
    rows = [
        ["parts, phone left in its holder", "1",
         f"1 in {tally.one_part} of {tally.trips} trips"],
        ["recall, bumps >= 5 cm and potholes >= 3 cm", "97 %", f"{100 * sc.recall():.1f} %"],
        ["precision", "97 %",
         f"{100 * sc.precision():.1f} % ({len(sc.false_positives)} false of {sc.detections})"],
        ["height error, features 0.3 to 8 m, median / p90", "1 cm / 2 cm",
         f"{100 * np.median(h):.2f} / {100 * np.percentile(h, 90):.2f} cm ({h.size} features)"
         if h.size else "-"],
        ["short sharp features found: metal bumps, potholes under 0.6 m (naive peak detector)",
         "95 % (91 %)",
         f"{100 * tally.short_found / max(tally.short_total, 1):.0f} % of {tally.short_total} "
         f"({100 * tally.naive_short_found / max(tally.short_total, 1):.0f} %)"],
        ["expansion joints (grooves under 10 cm, which the simulated tyre bridges)", "-",
         f"{tally.joints_found} of {tally.joints_total}"],
        ["false anomalies per km (naive peak detector)", "under 0.5 (0.7)",
         f"{tally.engine_false / tally.km:.2f} ({tally.naive_false / tally.km:.2f}) over "
         f"{tally.km:.1f} km"],
    ]
    for kind, (found, total) in sorted(tally.by_kind.items()):
        rows.append([f"features found, {kind} trips", "-", f"{found} of {total}"])
    if tally.severity:
        s = np.array(tally.severity)
        rows.append(["severity of the features found (m/s^2), median / p90", "-",
                     f"{np.median(s):.1f} / {np.percentile(s, 90):.1f}"])
    if tally.failed:
        rows.append(["trips refused", "0", "; ".join(tally.failed)])
    return rows


def report(n: int, tuning: bool = False, misses: bool = False) -> str:
    started = time.perf_counter()
    out = ["### A real recording (phyphox, 6 minutes of city driving on a rough road)\n",
           table(["measure", "target", "pavetrace (real)"], real_rows()), ""]
    tally = simulated(n, TUNING_SEEDS if tuning else HELD_OUT_SEEDS)
    split = "tuning seeds (what the engine's settings were set on)" if tuning else "held-out seeds"
    out += [f"### Realistic simulated trips, {split} ({tally.trips} trips, "
            f"{tally.km:.1f} km: short passes over metal bumps at 20-80 km/h, city drives with "
            "corners and stops, 3 cm potholes at 12 m/s, humps and tables 3.7-8 m; GPS faults; "
            "phones in holders, on the dashboard, the floor and in pockets; 50 and 100 Hz)\n",
            table(["measure", "target", "pavetrace (simulated)"], simulated_rows(tally)),
            f"\n(engine {tally.seconds:.0f} s; section {time.perf_counter() - started:.0f} s)"]
    if misses:
        out += ["", "Target features missed and false anomalies:", *tally.misses]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trips", type=int, default=40, help="realistic held-out trips")
    ap.add_argument("--tuning", action="store_true",
                    help="the tuning seeds instead (0, 1, ...): where settings are set, never "
                    "a held-out figure")
    ap.add_argument("--misses", action="store_true",
                    help="list every target feature missed and every false anomaly")
    args = ap.parse_args()
    print(f"Machine: {machine()}\n")
    print(report(args.trips, args.tuning, args.misses))


if __name__ == "__main__":
    main()
