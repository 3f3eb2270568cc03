"""Accuracy of the engine: the paper's numerical cases beside the paper's figures, then
half-car trips that were not used to tune the engine, then real phones in real cars (the
real export beside the repository, and realistic simulated trips on held-out seeds), then
the roughness (IRI) of 100 m stretches against the truth (``benchmarks/roughness.py``).

    python benchmarks/accuracy.py [--trips 24] [--quick]

Prints Markdown tables. The paper's cases use its SDOF quarter car (Newmark
linear acceleration) with the car's frequency and damping given, as the paper
did; the half-car trips give the engine nothing but the phone's recording.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.engine import EngineConfig, process_recording  # noqa: E402
from app.engine.integrate import double_integrate  # noqa: E402
from app.engine.vehicle import VehicleSettings  # noqa: E402
from app.simulator import (  # noqa: E402
    paper_double_bump,
    paper_recording,
    paper_road,
)
from app.simulator.halfcar import HalfCar, QuarterCar, body_mode  # noqa: E402
from app.simulator.quarter import (  # noqa: E402
    PAPER_DAMPING_RATIOS,
    PAPER_SPEEDS_MPS,
    PAPER_WN_RADPS,
)
from app.simulator.road import make_road  # noqa: E402
from app.simulator.scenario import score, simulated_trip  # noqa: E402
from app.simulator.trip import simulate_trip  # noqa: E402
from benchmarks._common import machine, table  # noqa: E402
from benchmarks.realworld import report as real_phones_report  # noqa: E402
from benchmarks.roughness import report as roughness_report  # noqa: E402

#: seeds 1 to 99 were used while the engine was written; these were not
HELD_OUT_SEEDS = range(1000, 1100)


def paper_max_error_cm(profile, *, fn=1.18, zeta=0.5, speed=2.24, noise=0.0, denoise="wavelet",
                       deecho=False, seed=0, **config) -> float:
    """Maximum |estimated - exact| over the paper's profile (cm), the paper's measure."""
    run = paper_recording(profile, speed_mps=speed, natural_frequency_hz=fn, damping_ratio=zeta,
                          noise_sigma_mps2=noise, seed=seed)
    cfg = EngineConfig(identify=False, deecho=deecho, denoise=denoise if noise > 0 else "none",
                       **config)
    r = process_recording(run.recording, cfg)
    p = r.profile
    s_road = p.distance_m + run.distance_m[0]  # engine distance -> the profile's own axis
    true = np.interp(s_road, run.profile.distance_m, run.profile.true_elevation_m)
    err = p.elevation_m - true
    inside = (s_road >= run.profile.distance_m[0]) & (s_road <= run.profile.distance_m[-1])
    offset = np.nanmedian(err[~inside])
    return float(100 * np.nanmax(np.abs(err[inside] - offset)))


def paper_cases(quick: bool) -> list[list[object]]:
    rows = []
    road, road2, fig3 = paper_road(), paper_road(scale=2.0), paper_double_bump()
    fig3_err = paper_max_error_cm(fig3, deecho=True, echo_keeps_static_gain=False,
                                  vehicle=VehicleSettings(two_axle_frequency_factor=1.0))
    rows.append(["Fig. 3: double bump on the road (echo), no noise, deechoed with the "
                 "paper's kernel [1, 0...0, r]", "- (shown, no figure)", f"{fig3_err:.2f}"])
    rows.append(["Fig. 4: arbitrary profile, no noise", "< 0.3",
                 f"{paper_max_error_cm(road):.2f}"])
    for sigma in (0.05, 0.3):
        seeds = range(3 if quick else 10)
        wav = max(paper_max_error_cm(road, noise=sigma, seed=s) for s in seeds)
        bp = max(paper_max_error_cm(road, noise=sigma, denoise="bandpass", seed=s) for s in seeds)
        rows.append([f"Fig. 6a: noise {sigma} m/s^2, wavelet (worst of {len(seeds)})", "1.3",
                     f"{wav:.2f}"])
        rows.append([f"Fig. 6b: noise {sigma} m/s^2, band-pass 1-3.3 Hz (worst)", "2.3",
                     f"{bp:.2f}"])
    wn_err = max(paper_max_error_cm(road, fn=w / (2 * np.pi), zeta=0.5) for w in PAPER_WN_RADPS)
    z_err = max(paper_max_error_cm(road, fn=9.68 / (2 * np.pi), zeta=z)
                for z in PAPER_DAMPING_RATIOS)
    rows.append(["Fig. 8a: wn 7.32-10.67 rad/s, zeta 0.5 (worst)", "0.5", f"{wn_err:.2f}"])
    rows.append(["Fig. 8b: zeta 0.3-0.65, wn 9.68 rad/s (worst)", "0.8", f"{z_err:.2f}"])
    low = [v for v in PAPER_SPEEDS_MPS if v <= 7.8]
    rows.append(["Fig. 10: speeds 2.6-7.8 m/s, profile x2 (worst)", "2.4",
                 f"{max(paper_max_error_cm(road2, speed=v) for v in low):.2f}"])
    for v in (9.4, 11.1, 13.6):
        paper = "5.5" if v == 13.6 else "-"
        rows.append([f"Fig. 10: speed {v} m/s, profile x2", paper,
                     f"{paper_max_error_cm(road2, speed=v):.2f}"])
    return rows


def experiment_analogue(seeds) -> list[list[object]]:
    """The paper's Section 5 on a simulated 2011 Elantra-like half car at 2.24 m/s."""
    rows = []
    car = HalfCar.from_body_modes(1.4, 1.6, 0.33)
    for kind, h, length, paper_h, paper_l in (("speed_bump", 0.075, 1.04, 2.2, 9.0),
                                              ("pothole", -0.04, 0.94, 1.4, 11.4)):
        herr, lerr, found = [], [], 0
        for s in seeds:
            bumps = kind == "speed_bump"
            road = make_road(5000 + s, 400.0, "A", n_bumps=int(bumps), n_potholes=int(not bumps),
                             bump_height_m=(h, h), bump_length_m=(length, length),
                             pothole_depth_m=(-h, -h), pothole_length_m=(length, length))
            trip = simulate_trip(road, car, seed=s, cruise_speed_mps=2.24, noise=0.05,
                                 slow_speed_mps=(2.24, 2.24))
            sc = score(trip, process_recording(trip.recording).anomalies)
            m = sc.matches[0]
            if m.detected is not None:
                found += 1
                herr.append(m.height_error_m)
                lerr.append(m.length_error_m)
        name = kind.replace("_", " ")
        rows.append([f"Sec. 5: {100 * abs(h):.1f} cm x {100 * length:.0f} cm {name}"
                     f" at 2.24 m/s (median of {len(seeds)}, found {found})",
                     f"{paper_h} / {paper_l}",
                     f"{100 * np.median(herr):.1f} / {100 * np.median(lerr):.1f}" if herr else "-"])
    return rows


def drift_removal() -> list[list[object]]:
    """Which drift removal keeps a 3.5 m hump crossed at 2.2 m/s (1.6 s)?"""
    fs = 100.0
    t = np.arange(0, 40, 1 / fs)
    hump = 0.09 * np.clip(np.sin(np.pi * (t - 20) / 1.6), 0, None) * ((t > 20) & (t < 21.6))
    acc = np.gradient(np.gradient(hump, t), t)
    rng = np.random.default_rng(0)
    rows = []
    for name, kw in (("zero-phase high-pass 0.08 Hz (chosen at 0.05 m/s^2)", {"highpass_hz": 0.08}),
                     ("zero-phase high-pass 0.2 Hz", {"highpass_hz": 0.2}),
                     ("polynomial order 14 (paper)", {"method": "polynomial"})):
        heights = []
        for _ in range(10):
            x = double_integrate(acc + 0.05 * rng.standard_normal(t.size), fs, **kw)
            around = (np.abs(t - 20.8) > 2.0) & (np.abs(t - 20.8) < 5.0)
            heights.append(x[(t > 20) & (t < 21.6)].max() - np.median(x[around]))
        rows.append([name, f"{100 * np.mean(heights):.1f} of 9.0"])
    return rows


def half_car_trips(n: int):
    trips = []
    for s in list(HELD_OUT_SEEDS)[:n]:
        rng = np.random.default_rng(s)
        trips.append({"seed": s, "road_seed": s, "length_m": 1500.0, "road_class": "ABC"[s % 3],
                          "cruise_speed_mps": float(rng.uniform(2.0, 8.0)), "noise": 0.05})
    score_all, f_err, z_err, lag_err, t_engine = None, [], [], [], []
    for kw in trips:
        trip = simulated_trip(**kw)
        t0 = time.perf_counter()
        r = process_recording(trip.recording)
        t_engine.append(time.perf_counter() - t0)
        sc = score(trip, r.anomalies)
        score_all = sc if score_all is None else score_all + sc
        mode = body_mode(trip.truth.car)
        if r.vehicle.source == "recording":
            f_err.append(r.vehicle.natural_frequency_hz / mode.frequency_hz - 1)
            z_err.append(r.vehicle.damping_ratio / mode.damping_ratio - 1)
        lag_err.append(r.diagnostics.echo_lag_m - trip.truth.wheelbase_m)
    return score_all, np.array(f_err), np.array(z_err), np.array(lag_err), len(trips)


def sdof_identification(n: int):
    """Frequency and damping from 60 s of ordinary driving on the SDOF car."""
    f_err, z_err, failed = [], [], 0
    for s in list(HELD_OUT_SEEDS)[:n]:
        rng = np.random.default_rng([s, 3])
        fn, zeta = float(rng.uniform(1.0, 1.6)), float(rng.uniform(0.2, 0.5))
        speed = float(rng.uniform(4.0, 8.0))
        road = make_road(s, 60.0 * speed + 130.0, "ABC"[s % 3], 0, 0)
        trip = simulate_trip(road, QuarterCar(fn, zeta), seed=s, cruise_speed_mps=speed, noise=0.05)
        r = process_recording(trip.recording)
        if r.vehicle.source != "recording":
            failed += 1
            continue
        f_err.append(r.vehicle.natural_frequency_hz / fn - 1)
        z_err.append(r.vehicle.damping_ratio / zeta - 1)
    return np.array(f_err), np.array(z_err), failed


def pct(x, q):
    return f"{100 * np.percentile(np.abs(x), q):.1f} %" if x.size else "-"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trips", type=int, default=24, help="half-car trips (held-out seeds)")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--realistic-trips", type=int, default=40,
                    help="realistic held-out trips for 'Real phones in real cars'")
    args = ap.parse_args()
    n_trips = 6 if args.quick else args.trips
    started = time.perf_counter()
    print(f"Machine: {machine()}\n")

    print("## The paper's numerical cases (SDOF quarter car, frequency and damping given)\n")
    print("Maximum error of the profile, cm (the paper's measure: the largest distance between")
    print("the estimated and the exact profile).\n")
    rows = paper_cases(args.quick)
    print(table(["case", "paper", "pavetrace"], rows))
    print()
    print("## The paper's experiment, on a simulated car like its 2011 Elantra\n")
    print("Height / length error, cm; half car with 1.4 and 1.6 Hz axles, zeta 0.33, identified")
    print("by the engine itself, 0.05 m/s^2 of noise.\n")
    seeds = range(1000, 1003) if args.quick else range(1000, 1010)
    print(table(["case", "paper (real car)", "pavetrace (simulated)"], experiment_analogue(seeds)))
    print()
    print("## Drift removal and a long hump (9 cm x 3.5 m at 2.2 m/s, mean of 10 noisy runs)\n")
    print(table(["double integration", "height kept (cm)"], drift_removal()))
    print()

    sc, f_err, z_err, lag_err, n = half_car_trips(n_trips)
    h, length = sc.errors()
    print(f"## Half-car trips not used for tuning ({n} trips of 1.5 km, random cars, ISO 8608 A-C,")
    print("cruise 2-8 m/s, drivers slowing for bumps, 0.05 m/s^2 noise, random phone tilt)\n")
    rows = [
        ["recall, bumps >= 5 cm and potholes >= 3 cm", ">= 95 %", f"{100 * sc.recall():.1f} %"],
        ["precision (a detection that is no true feature)", ">= 95 %",
         f"{100 * sc.precision():.1f} % ({len(sc.false_positives)} of {sc.detections})"],
        ["height error, median", "<= 1 cm", f"{100 * np.median(h):.2f} cm"],
        ["height error, 90th percentile", "<= 2 cm", f"{100 * np.percentile(h, 90):.2f} cm"],
        ["length error, median", "<= 15 cm", f"{100 * np.median(length):.1f} cm"],
        ["natural frequency vs body bounce, within 10 %", "all",
         f"{np.mean(np.abs(f_err) <= 0.10) * 100:.0f} % of {f_err.size} (median |err| "
         f"{pct(f_err, 50)}, 90th {pct(f_err, 90)})"],
        ["damping ratio vs body bounce, within 30 %", "all",
         f"{np.mean(np.abs(z_err) <= 0.30) * 100:.0f} % of {z_err.size} (median |err| "
         f"{pct(z_err, 50)}, 90th {pct(z_err, 90)})"],
        ["trips identified on their own", "-", f"{f_err.size} of {n}"],
        ["echo lag vs wheelbase, median |error|", "-",
         f"{100 * np.median(np.abs(lag_err)):.1f} cm"],
    ]
    print(table(["measure", "target (issue 2)", "pavetrace"], rows))
    print()
    f_sdof, z_sdof, failed = sdof_identification(6 if args.quick else 20)
    print("## SSI-Cov on 60 s of ordinary driving, SDOF car (1.0-1.6 Hz, zeta 0.2-0.5)\n")
    print(table(["measure", "target", "pavetrace"], [
        ["frequency within 5 %", "all",
         f"{np.mean(np.abs(f_sdof) <= 0.05) * 100:.0f} % (median {pct(f_sdof, 50)}, "
         f"90th {pct(f_sdof, 90)})"],
        ["damping within 20 %", "all",
         f"{np.mean(np.abs(z_sdof) <= 0.20) * 100:.0f} % (median {pct(z_sdof, 50)}, "
         f"90th {pct(z_sdof, 90)})"],
        ["not identified", "0", str(failed)],
    ]))
    print("\n## Real phones in real cars\n")
    print(real_phones_report(10 if args.quick else args.realistic_trips))
    print("\n## Roughness\n")
    print(roughness_report(2 if args.quick else 5))
    print(f"\n(total {time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
