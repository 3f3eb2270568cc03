"""Peak memory (RSS) of a long trip's stages, each process fresh: the API's decode, the worker's.

    python benchmarks/memory.py [--hours 1 3] [--cache DIR]

For each length a simulated trip at 100 Hz (the half car at a cruise of 12 m/s over
a class-B road with bumps and potholes, 1 Hz GPS) is written as the project's JSON,
gzipped as a phone sends it, and each process below starts fresh:

- ``api``: imports the API (``app.main``), then decodes the gzipped body as an upload
  is decoded before its 202 (``app.trips.service.decode_request``);
- ``worker``: imports the worker (``workers.celery_app``), then the stages of a trip's
  job: the stored upload decompressed and decoded again (``decode_upload``), the
  engine (``process_recording``), and the result turned into what is stored (the
  trip's JSON and its compressed profile).

RSS is the process's resident set (``VmRSS``); a stage's peak is ``VmHWM`` reset
(``/proc/self/clear_refs``) when it starts, so each figure is the stage's own high
water mark with everything the process holds. Prints one table. The trips are
cached in ``--cache`` (simulating a 3-hour trip takes about 20 s).
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._common import machine, table  # noqa: E402

#: The trip of the measurements: a cruise of 12 m/s over 2.2 x 12 m a second of road
#: lasts about as long as asked (slowing for the features, starting and stopping).
CRUISE_MPS = 12.0
ROAD_PER_S_M = 2.2 * CRUISE_MPS / 3.0
#: Bumps and potholes per hour of road.
FEATURES_PER_HOUR = 60


def _status(key: str) -> float:
    """``VmRSS`` or ``VmHWM`` of this process, MiB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024
    raise RuntimeError(f"/proc/self/status has no {key}")


def _reset_peak() -> None:
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # resets VmHWM to the current RSS (Linux 4.0 and later)


def _stage(rows: list, name: str, fn):
    """Run ``fn`` as one stage: its result, and a row of RSS before, peak, time."""
    import gc

    gc.collect()
    _reset_peak()
    before = _status("VmRSS")
    t0 = time.perf_counter()
    out = fn()
    rows.append([name, before, _status("VmHWM"), time.perf_counter() - t0])
    return out


def run_api(body_path: Path) -> list:
    import app.main  # noqa: F401  (the whole API, as a server process holds it)
    from app.core.config import Settings
    from app.trips.transport import decode_request

    settings = Settings()
    body = body_path.read_bytes()
    rows = [["API imported, body in memory", _status("VmRSS"), _status("VmHWM"), 0.0]]
    _stage(rows, "API: decode of the gzipped upload", lambda: decode_request(
        body, content_encoding="gzip", content_type="application/json", filename=None,
        client_trip_id=None, vehicle_id=None, wheelbase_m=None, received_at=time.time(),
        settings=settings))
    return rows


def run_worker(body_path: Path) -> list:
    import workers.celery_app  # noqa: F401  (the worker, as its process holds it)
    from app.engine import process_recording
    from app.trips.decoding import decode_upload
    from app.trips.schemas import profile_blob, result_json

    stored = body_path.read_bytes()  # the upload as the API stored it (gzip)
    rows = [["worker imported, stored upload in memory", _status("VmRSS"), _status("VmHWM"),
             0.0]]
    decoded = _stage(rows, "worker: decode of the stored upload", lambda: decode_upload(
        gzip.decompress(stored), content_type="application/json"))
    rec = decoded.recording
    del decoded
    result = _stage(rows, "worker: engine (process_recording)", lambda: process_recording(rec))
    _stage(rows, "worker: result and profile to store", lambda: (
        result_json(result, set(range(len(result.anomalies))), 0.0), profile_blob(result)))
    return rows


def build(hours: float, cache: Path) -> tuple[Path, dict]:
    """The gzipped body of a trip of about ``hours`` (cached), and what it is."""
    body_path = cache / f"trip-{hours:g}h.json.gz"
    meta_path = cache / f"trip-{hours:g}h.meta.json"
    if body_path.exists() and meta_path.exists():
        return body_path, json.loads(meta_path.read_text())
    import numpy as np

    from app.importers.native import from_recording
    from app.simulator.halfcar import random_car
    from app.simulator.road import make_road
    from app.simulator.trip import simulate_trip

    features = int(round(FEATURES_PER_HOUR * hours))
    road = make_road(5, length_m=ROAD_PER_S_M * 3600.0 * hours, n_bumps=features,
                     n_potholes=features, margin_m=240.0)
    rec = simulate_trip(road, random_car(np.random.default_rng(1)), seed=2,
                        cruise_speed_mps=CRUISE_MPS).recording
    data = json.dumps(from_recording(rec, client_trip_id=f"memory-{hours:g}h"),
                      separators=(",", ":")).encode()
    body_path.write_bytes(gzip.compress(data, 6))
    meta = {"duration_s": rec.duration_s, "samples": int(rec.accelerometer.t.size),
            "json_mb": len(data) / 1e6, "gzip_mb": body_path.stat().st_size / 1e6}
    meta_path.write_text(json.dumps(meta))
    return body_path, meta


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, nargs="+", default=[1.0, 3.0])
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "pavetrace-mem")
    ap.add_argument("--process", choices=["api", "worker"], help=argparse.SUPPRESS)
    ap.add_argument("--body", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.process:
        rows = (run_api if args.process == "api" else run_worker)(args.body)
        print(json.dumps(rows))
        return
    args.cache.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = []
    for hours in args.hours:
        body, meta = build(hours, args.cache)
        trip = (f"{meta['duration_s'] / 3600:.2f} h, {meta['samples'] / 1e6:.2f} M samples, "
                f"{meta['json_mb']:.0f} MB JSON ({meta['gzip_mb']:.0f} MB gzipped)")
        for process in ("api", "worker"):
            res = subprocess.run(
                [sys.executable, str(Path(__file__).resolve()), "--process", process,
                 "--body", str(body)], cwd=ROOT, env=env, capture_output=True, text=True,
                check=False)
            if res.returncode != 0:
                raise RuntimeError(f"the {process} process failed:\n{res.stderr}")
            for name, before, peak, seconds in json.loads(res.stdout.splitlines()[-1]):
                out.append([trip, name, f"{before:.0f}", f"{peak:.0f}",
                            f"{seconds:.1f} s" if seconds else ""])
    print(f"Machine: {machine()}\n")
    print(table(["trip", "stage (fresh process per column of stages)", "RSS before (MiB)",
                 "peak RSS (MiB)", "time"], out))


if __name__ == "__main__":
    main()
