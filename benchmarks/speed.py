"""How many times faster than real time the engine processes a one-hour recording, on one core.

    python benchmarks/speed.py [--minutes 60] [--repeat 3]

The recording is a simulated half-car trip (100 Hz accelerometer with jitter,
1 Hz GPS); BLAS and OpenMP are held to one thread, and the time is that of
``process_recording`` alone (the simulation is not counted). Prints a table.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import cProfile  # noqa: E402
import pstats  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.engine import process_recording  # noqa: E402
from app.simulator.scenario import simulated_trip  # noqa: E402
from benchmarks._common import machine, table  # noqa: E402

STAGES = {
    "odometry": "1. odometry (GPS fusion)",
    "vertical_acceleration": "2. vertical acceleration (orientation)",
    "identify_body_mode": "3. the vehicle: SSI-Cov identification",
    "wavelet_denoise": "4. wavelet denoising",
    "smnd": "4. integration and SMND (both passes)",
    "road_profile": "4. the road profile on the distance grid (both passes, SMND included)",
    "estimate_echo": "5. echo lag and ratio (both passes)",
    "deecho": "5. deechoing",
    "grid_impacts": "6. impacts (the impact detector, before the profile's positions)",
    "find_anomalies": "6. anomalies (the profile's events, fused with the impacts)",
    "iri_segments": "7. IRI",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    speed = 6.0
    trip = simulated_trip(seed=7, road_seed=7, length_m=args.minutes * 60 * speed + 150.0,
                          road_class="B", cruise_speed_mps=speed, n_bumps=40, n_potholes=40)
    rec = trip.recording
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        result = process_recording(rec)
        times.append(time.perf_counter() - t0)
    best = min(times)
    print(f"Machine: {machine()} (pinned to one core, one BLAS thread)\n")
    print(table(["recording", "samples", f"engine time (best of {args.repeat})",
                 "times faster than real time", "target"], [[
        f"{rec.duration_s / 60:.0f} min, {result.distance_m / 1000:.1f} km, "
        f"{len(result.anomalies)} anomalies",
        f"{rec.accelerometer.t.size:,}", f"{best:.2f} s", f"{rec.duration_s / best:,.0f}",
        ">= 1000"]]))
    prof = cProfile.Profile()
    prof.enable()
    process_recording(rec)
    prof.disable()
    stats = pstats.Stats(prof).stats
    rows = []
    for fn, label in STAGES.items():
        cum = sum(v[3] for k, v in stats.items() if k[2] == fn)
        rows.append([label, f"{cum:.2f} s"])
    print("\nWhere the time goes (cumulative, one profiled run; the profiler slows it):\n")
    print(table(["stage", "time"], rows))


if __name__ == "__main__":
    main()
