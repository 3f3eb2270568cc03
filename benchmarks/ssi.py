"""Benchmark of the body-mode identification (app.engine.ssi): accuracy and speed.

Prints one table: for SDOF cars, two close modes and the project's half car,
the median and 90th-percentile errors of the identified natural frequency and
damping ratio, and the share of recordings within the issue's targets (5 % and
20 % on the SDOF car, 10 % and 30 % of the bounce mode on the half car); then
the time to identify one hour of driving on one core.

Run: ``python benchmarks/ssi.py [--quick]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from app.engine.ssi import IdentificationError, identify_body_mode
from app.simulator.scenario import sdof_body_acceleration

FS = 100.0
NOISE = 0.05


def sdof_car(f_hz, zeta, seconds, rng):
    return sdof_body_acceleration(f_hz, zeta, seconds, rng, fs=FS, noise=NOISE)


def half_car_trip(seed):
    """A trip of the project's simulator and its ordinary driving (shared with the tests)."""
    from app.simulator.halfcar import body_mode
    from app.simulator.scenario import identification_case

    case = identification_case(seed, NOISE)
    mode = body_mode(case.trip.truth.car)
    return case.acc, case.fs, case.ordinary, case.delay_s, mode.frequency_hz, mode.damping_ratio


def row(name, cases, f_tol, z_tol):
    f_err, z_err, secs = [], [], []
    for run, f, z in cases:
        try:
            est = run()
        except IdentificationError:
            f_err.append(np.inf)
            z_err.append(np.inf)
            continue
        f_err.append(abs(est.frequency_hz / f - 1))
        z_err.append(abs(est.damping_ratio / z - 1))
        secs.append(est.seconds)
    f_err, z_err = np.array(f_err), np.array(z_err)
    within = np.mean((f_err < f_tol) & (z_err < z_tol))
    found = np.isfinite(f_err)
    missed = int(np.sum(~found))
    # Errors over the recordings identified; a miss counts against "within".
    fe, ze = f_err[found], z_err[found]
    print(
        f"{name:<58} {len(cases):>4} {np.median(secs):>6.0f} "
        f"{100 * np.median(fe):>6.1f} {100 * np.percentile(fe, 90):>6.1f} "
        f"{100 * np.median(ze):>6.1f} {100 * np.percentile(ze, 90):>6.1f} "
        f"{100 * within:>7.0f} {missed:>5}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer recordings")
    args = parser.parse_args()
    reps = 1 if args.quick else 4
    rng = np.random.default_rng(20261213)
    grid = [(f, z) for f in (1.0, 1.3, 1.6) for z in (0.2, 0.35, 0.5)]

    print(
        f"{'case':<58} {'n':>4} {'s':>6} {'f med':>6} {'f p90':>6} "
        f"{'z med':>6} {'z p90':>6} {'within':>7} {'miss':>5}"
    )
    print(f"{'':<58} {'':>4} {'':>6} {'%':>6} {'%':>6} {'%':>6} {'%':>6} {'%':>7}")
    for seconds in (60.0, 120.0, 600.0):
        for refine in (True, False):
            cases = []
            for _ in range(reps):
                for f, z in grid:
                    acc = sdof_car(f, z, seconds, rng)
                    cases.append(
                        (lambda a=acc, r=refine: identify_body_mode(a, FS, refine=r), f, z)
                    )
            label = "SSI-Cov + ML fit" if refine else "SSI-Cov alone"
            row(f"SDOF 1.0-1.6 Hz, zeta 0.2-0.5, {seconds:.0f} s, {label}", cases, 0.05, 0.20)
    for seconds in (60.0, 120.0):
        cases = []
        for _ in range(3 * reps):
            acc = sdof_car(1.07, 0.27, seconds, rng) + 0.6 * sdof_car(1.25, 0.24, seconds, rng)
            cases.append((lambda a=acc: identify_body_mode(a, FS), 1.07, 0.27))
        row(f"two modes 1.07/0.27 + 1.25/0.24, {seconds:.0f} s", cases, 0.10, 0.30)
    trips = [half_car_trip(seed) for seed in range(11, 11 + 3 * reps)]
    for echo in (False, True):
        cases = []
        for acc, fs, ordinary, delay, f, z in trips:
            kw = {"echo_delay_s": delay} if echo else {}
            cases.append(
                (
                    lambda a=acc, s=fs, o=ordinary, k=kw: identify_body_mode(a, s, segments=o, **k),
                    f,
                    z,
                )
            )
        label = "axle delays given" if echo else "no axle delays"
        row(f"half-car trips (simulator), {label}", cases, 0.10, 0.30)

    acc = sdof_car(1.3, 0.3, 3600.0, rng)
    speed = 6.0 + 2.0 * np.sin(np.arange(acc.size) / FS / 60.0)
    for kw, label in (({}, ""), ({"echo_delay_s": 2.7 / speed}, " with axle delays")):
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            identify_body_mode(acc, FS, **kw)
            best = min(best, time.perf_counter() - t0)
        print(f"one hour at 100 Hz{label}: {best:.3f} s ({3600.0 / best:.0f}x real time)")


if __name__ == "__main__":
    main()
