"""The ``pavetrace`` command: serve, worker, migrate, agency-key, process, simulate, fleet."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np


def _process(args: argparse.Namespace) -> int:
    from app.engine import EngineConfig, RecordingError, process_recording
    from app.geojson import feature_collection, trip_dict
    from app.importers import UploadError, load_path

    try:
        imported = load_path(args.recording)
        config = EngineConfig(denoise=args.denoise)
        result = process_recording(imported.recording, config)
    except (UploadError, RecordingError, OSError) as exc:
        print(f"pavetrace process: {args.recording}: {exc}", file=sys.stderr)
        return 2
    v = result.vehicle
    source = {"recording": "identified on this recording by SSI-Cov", "prior": "the prior given",
              "default": "a default"}[v.source]
    print(f"recording: {imported.source}, {result.duration_s:.0f} s, {result.distance_m:.0f} m, "
          f"{result.diagnostics.parts} part(s), {result.diagnostics.sample_rate_hz:.0f} Hz")
    for note in imported.notes:
        print(f"  note: {note}")
    spread = ""
    if v.source == "recording":
        known = math.isfinite(v.frequency_spread_hz) and math.isfinite(v.damping_spread)
        spread_text = (f"spread {v.frequency_spread_hz:.2f} Hz and {v.damping_spread:.2f}, "
                       "weighed against the prior" if known else
                       "too little driving to tell its spread, so it stands as identified")
        spread = (f" ({v.identified_frequency_hz:.3f} Hz and {v.identified_damping_ratio:.3f} "
                  f"from {v.identified_seconds:.0f} s of ordinary driving, {spread_text})")
    print(f"vehicle: natural frequency {v.natural_frequency_hz:.3f} Hz, damping ratio "
          f"{v.damping_ratio:.3f}, {source}{spread}")
    d = result.diagnostics
    t0 = float(imported.recording.accelerometer.t[0])
    print(f"distance: {d.distance_source or 'GPS'}, {d.gps_fixes_used} GPS fixes used, "
          f"{d.gps_fixes_rejected} left out, {d.untrusted_distance_m:.0f} m not trusted")
    for c in d.cuts:
        print(f"  cut at {c.t - t0:.1f} s ({c.kind}): {c.reason}")
    if d.echo_ratio > 0:
        print(f"rear-axle echo: lag {d.echo_lag_m:.2f} m, ratio {d.echo_ratio:.2f}")
    else:
        print("rear-axle echo: none found")
    for w in d.warnings:
        print(f"  warning: {w}")
    print()
    header = (f"{'type':<11}{'at (m)':>9}{'height (cm)':>13}{'length (cm)':>13}"
              f"{'speed (m/s)':>13}{'jolt (m/s2)':>13}{'found by':>10}{'confidence':>12}  position")
    print(header)
    print("-" * len(header))
    for a in result.anomalies:
        # a height the profile cannot resolve (a feature shorter than the tyre's
        # contact) is marked with a tilde: an estimate of what the car felt
        height = f"{'~' if not a.height_resolved else ''}{100 * a.height_m:.1f}"
        jolt = f"{a.severity_mps2:.1f}" if np.isfinite(a.severity_mps2) else "-"
        print(f"{a.type:<11}{a.centre_m:>9.1f}{height:>13}{100 * a.length_m:>13.0f}"
              f"{a.speed_mps:>13.1f}{jolt:>13}{a.detected_by:>10}{a.confidence:>12.2f}  "
              f"{a.lat:.6f}, {a.lon:.6f}")
    if not result.anomalies:
        print("(no anomaly)")
    if result.roughness:
        iri = [r.iri_m_per_km for r in result.roughness]
        print(f"\nroughness: IRI {min(iri):.1f} to {max(iri):.1f} m/km over "
              f"{len(iri)} stretches of {config.roughness_segment_m:.0f} m")
    try:
        if args.geojson:
            Path(args.geojson).write_text(
                json.dumps(feature_collection(result.anomalies), indent=1))
            print(f"wrote {args.geojson}")
        if args.json:
            report = trip_dict(result, t0=float(imported.recording.accelerometer.t[0]),
                               source=imported.source, notes=imported.notes)
            Path(args.json).write_text(json.dumps(report, indent=1, allow_nan=False))
            print(f"wrote {args.json}")
        if args.plot:
            from app.plotting import plot_trip

            plot_trip(result, args.plot, title=f"{Path(args.recording).name}: "
                      f"{len(result.anomalies)} anomalies over {result.distance_m:.0f} m")
            print(f"wrote {args.plot}")
    except (OSError, ValueError) as exc:
        print(f"pavetrace process: cannot write the output: {exc}", file=sys.stderr)
        return 2
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from app.importers.native import from_recording
    from app.simulator import scenario

    try:
        trip = scenario.simulated_trip(
            seed=args.seed, road_seed=args.road_seed, length_m=args.length,
            road_class=args.road_class, cruise_speed_mps=args.speed, noise=args.noise,
        )
        out = Path(args.out)
        body = from_recording(trip.recording, client_trip_id=f"sim-{args.road_seed}-{args.seed}",
                              vehicle_id=f"sim-car-{args.seed}")
        out.write_text(json.dumps(body))
        truth_path = out.with_name(out.stem + ".truth.json")
        truth_path.write_text(json.dumps(scenario.truth_dict(trip), indent=1))
    except (OSError, ValueError) as exc:
        print(f"pavetrace simulate: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out} ({trip.recording.duration_s:.0f} s) and its ground truth {truth_path}")
    return 0


def _fleet(args: argparse.Namespace) -> int:
    import httpx

    from app.fleet.phone import PhoneError
    from app.fleet.run import run_fleet

    if min(args.phones, args.trips, args.streets) < 1:
        print("pavetrace fleet: --phones, --trips and --streets must be at least 1",
              file=sys.stderr)
        return 2
    try:
        with httpx.Client(base_url=args.server, timeout=60.0) as client:
            report = run_fleet(client, phones=args.phones, trips=args.trips, seed=args.seed,
                               streets=args.streets, street_m=args.street_length,
                               say=lambda line: print(line, flush=True))
    except (PhoneError, httpx.HTTPError, ValueError) as exc:
        print(f"pavetrace fleet: {exc}", file=sys.stderr)
        return 2
    return 0 if report.done else 1


def _serve(args: argparse.Namespace) -> int:
    from app.run import serve

    serve(host=args.host, port=args.port, workers=args.workers)
    return 0


def _worker(args: argparse.Namespace) -> int:
    from app.run import run_worker

    run_worker(concurrency=args.concurrency, loglevel=args.loglevel)
    return 0


def _migrate(args: argparse.Namespace) -> int:
    from app.run import migrate

    migrate()
    return 0


def _agency_key(args: argparse.Namespace) -> int:
    """``agency-key create NAME`` (prints the key, once), ``list``, ``revoke NAME``, on the
    database of PAVETRACE_DATABASE_URL (the embedded default's is migrated first, as
    ``pavetrace serve`` does)."""
    from sqlalchemy.exc import IntegrityError, OperationalError, ProgrammingError

    from app.agencies import service
    from app.core.config import get_settings
    from app.core.db import as_utc, make_engine, make_session_factory
    from app.run import migrate

    settings = get_settings()
    if settings.should_migrate_on_start:
        migrate(url=settings.database_url)
    engine = make_engine(settings.database_url)
    where = f"pavetrace agency-key {args.action}"
    try:
        with make_session_factory(engine)() as session:
            if args.action == "create":
                agency_key, key = service.create_key(session=session, name=args.name)
                session.commit()
                print(f"created the agency key {agency_key.name!r}; it is shown only now, "
                      "and kept only as a hash:")
                print(key)
                print("send it as the X-API-Key header of GET /v1/anomalies")
            elif args.action == "revoke":
                agency_key = service.revoke_key(session=session, name=args.name)
                session.commit()
                print(f"revoked the agency key {agency_key.name!r}: it is refused from now on")
            else:
                keys = service.list_keys(session=session)
                if not keys:
                    print("(no agency key; pavetrace agency-key create NAME makes one)")
                for k in keys:
                    revoked = as_utc(k.revoked_at)
                    state = f"revoked {revoked:%Y-%m-%d %H:%M} UTC" if revoked else "live"
                    print(f"{k.name}\tcreated {as_utc(k.created_at):%Y-%m-%d %H:%M} UTC\t{state}")
    except service.AgencyKeyError as exc:
        print(f"{where}: {exc}", file=sys.stderr)
        return 2
    except IntegrityError:  # made at the same time by another command
        print(f"{where}: there is already a key named {args.name.strip()!r}; choose another "
              "name.", file=sys.stderr)
        return 2
    except (OperationalError, ProgrammingError) as exc:
        why = " ".join(str(exc.orig).split())
        print(f"{where}: the database cannot be used ({why}); is PAVETRACE_DATABASE_URL "
              "right, and has pavetrace migrate run?", file=sys.stderr)
        return 2
    finally:
        engine.dispose()
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pavetrace",
        description="Road profiles, speed bumps and potholes from the phones of ordinary drivers.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("serve", help="run the HTTP API")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--workers", type=int, default=1, help="uvicorn worker processes")
    p.set_defaults(func=_serve)

    p = sub.add_parser("worker", help="run a Celery worker on the broker (production)")
    p.add_argument("--concurrency", type=int, default=1)
    p.add_argument("--loglevel", default="info")
    p.set_defaults(func=_worker)

    p = sub.add_parser("migrate", help="bring the database schema up to date")
    p.set_defaults(func=_migrate)

    p = sub.add_parser("agency-key", help="make, list and revoke the API keys of agencies",
                       description="An agency's key (sent as X-API-Key) shows every anomaly, "
                       "also those not yet published (seen by fewer than "
                       "PAVETRACE_PUBLISH_MIN_DEVICES devices). Keys are kept only hashed.")
    keys = p.add_subparsers(dest="action", required=True)
    k = keys.add_parser("create", help="make a key and print it, once")
    k.add_argument("name", help="who holds it (letters, digits, spaces, . _ @ -); the request "
                   "log names it")
    keys.add_parser("list", help="the keys' names, when each was made and revoked")
    k = keys.add_parser("revoke", help="refuse a key from now on")
    k.add_argument("name")
    p.set_defaults(func=_agency_key)

    p = sub.add_parser("process", help="run the engine on one recording")
    p.add_argument("recording", help="the project's JSON, a Sensor Logger or phyphox export "
                   "(.zip, .json or a folder)")
    p.add_argument("--plot", metavar="PNG", help="draw the profile and the stabilization diagram")
    p.add_argument("--geojson", metavar="FILE", help="write the anomalies as GeoJSON")
    p.add_argument("--json", metavar="FILE", help="write the whole result as JSON, for scripts: "
                   "vehicle, diagnostics, anomalies with severity, roughness with coverage")
    p.add_argument("--denoise", choices=["wavelet", "bandpass", "none"], default="wavelet")
    p.set_defaults(func=_process)

    p = sub.add_parser("simulate", help="write a simulated recording and its ground truth")
    p.add_argument("out", help="the recording, in the project's JSON")
    p.add_argument("--seed", type=int, default=1, help="the car, the driver and the phone")
    p.add_argument("--road-seed", type=int, default=1, help="the road")
    p.add_argument("--length", type=float, default=1500.0, help="road length (m)")
    p.add_argument("--road-class", choices=list("ABCD"), default="B")
    p.add_argument("--speed", type=float, default=6.0, help="cruise speed (m/s)")
    p.add_argument("--noise", type=float, default=0.05, help="accelerometer noise (m/s^2)")
    p.set_defaults(func=_simulate)

    p = sub.add_parser("fleet", help="simulated phones drive a simulated town and upload "
                       "their trips (fills an empty map)",
                       description="Simulated phones, each registered as a device and riding "
                       "its own car, drive the streets of a simulated town with known bumps, "
                       "potholes and rough stretches, and upload their trips to the service.")
    p.add_argument("--server", default="http://127.0.0.1:8000", help="the service's URL")
    p.add_argument("--phones", type=int, default=20)
    p.add_argument("--trips", type=int, default=3, help="trips each phone drives")
    p.add_argument("--seed", type=int, default=1, help="the town and its drivers")
    p.add_argument("--streets", type=int, default=6, help="the town's streets")
    p.add_argument("--street-length", type=float, default=900.0, help="each street's length "
                   "(m; at least 550, its bumps and potholes beyond the privacy margin)")
    p.set_defaults(func=_fleet)
    return parser


def main(argv: list[str] | None = None) -> int:
    from pydantic import ValidationError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValidationError as exc:  # the PAVETRACE_* settings
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'settings'}: {e['msg']}"
                             for e in exc.errors())
        print(f"pavetrace {args.command}: the PAVETRACE_* settings are not valid: {problems}",
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
