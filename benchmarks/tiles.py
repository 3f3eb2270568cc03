"""Benchmark of the vector tiles: the time to make a tile of the anomalies layer, and its size,
at the zoom levels of a country, a region, a city and a street, over many anomalies.

    python benchmarks/tiles.py                      # SQLite and PostgreSQL, 10^6 anomalies
    python benchmarks/tiles.py --backend sqlite --anomalies 200000

The anomalies are inserted directly, uniformly over 200 km x 200 km (as benchmarks/api.py
does: about 25 per km^2, every one published), into a fresh database of each backend; then
for each zoom the tiles that hold the region's centre and others around it are made through
the service's own code (``app.tiles.service.tile``: ST_AsMVT on PostgreSQL, the
mapbox-vector-tile package on SQLite), and each tile's time (median, 95th percentile),
bytes and features are printed. A tile holds at most MAX_TILE_FEATURES features (the zoom of
a region reaches it). PostgreSQL is found at ``PAVETRACE_TEST_POSTGRES_URL`` (as
benchmarks/api.py). Prints one table.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import mapbox_vector_tile
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from api import (  # noqa: E402
    CENTRE,
    drop_postgres,
    fresh_postgres,
    insert_anomalies,
    machine,
)

from app.core.config import Settings  # noqa: E402
from app.core.db import make_engine  # noqa: E402
from app.maplayers import LAYERS  # noqa: E402
from app.run import migrate  # noqa: E402
from app.tiles import service  # noqa: E402

#: Zoom levels measured: about a country's view, a region's, a city's and a street's.
ZOOMS = (8, 11, 14, 17)
#: Tiles made at each zoom: the one holding the centre and its neighbours, in a square.
SIDE = 3


def tile_times(url: str, zoom: int) -> tuple[float, float, float, float]:
    """Median and 95th percentile of the time to make a tile (ms), mean bytes and features."""
    from sqlalchemy.orm import Session

    engine = make_engine(url)
    settings = Settings(database_url=url)
    layer = LAYERS["anomalies"]
    n = 2 ** zoom
    lat = math.radians(CENTRE[0])
    cx = int((CENTRE[1] + 180) / 360 * n)
    cy = int((1 - math.log(math.tan(lat) + 1 / math.cos(lat)) / math.pi) / 2 * n)
    times, sizes, counts = [], [], []
    try:
        for dx in range(-(SIDE // 2), SIDE // 2 + 1):
            for dy in range(-(SIDE // 2), SIDE // 2 + 1):
                with Session(engine) as session:
                    t0 = time.perf_counter()
                    data = service.tile(session=session, settings=settings, layer=layer,
                                        z=zoom, x=cx + dx, y=cy + dy, everything=True)
                    times.append(time.perf_counter() - t0)
                sizes.append(len(data))
                decoded = mapbox_vector_tile.decode(data) if data else {}
                counts.append(len(decoded.get("anomalies", {}).get("features", [])))
    finally:
        engine.dispose()
    ms = np.array(times) * 1000
    return (float(np.median(ms)), float(np.percentile(ms, 95)), float(np.mean(sizes)),
            float(np.mean(counts)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--backend", choices=["sqlite", "postgres", "both"], default="both")
    p.add_argument("--anomalies", type=int, default=1_000_000)
    args = p.parse_args()
    rows = []
    for kind in (["sqlite", "postgres"] if args.backend == "both" else [args.backend]):
        with tempfile.TemporaryDirectory() as folder:
            if kind == "sqlite":
                url = f"sqlite:///{Path(folder) / 'tiles.sqlite3'}"
            else:
                url = fresh_postgres("pavetrace_bench_tiles")
            try:
                migrate(url=url)
                insert_anomalies(url, args.anomalies)
                for zoom in ZOOMS:
                    rows.append((kind, zoom, *tile_times(url, zoom)))
            finally:
                if kind == "postgres":
                    drop_postgres("pavetrace_bench_tiles")
    names = {"sqlite": "SQLite (mapbox-vector-tile)", "postgres": "PostgreSQL (ST_AsMVT)"}
    print(f"Vector tiles of {args.anomalies:,} anomalies over 200 km x 200 km, "
          f"{SIDE * SIDE} tiles a zoom; {machine()}")
    print(f"at most {service.MAX_TILE_FEATURES:,} features a tile\n")
    print("| backend | zoom | median ms | p95 ms | bytes | features |")
    print("|---|---:|---:|---:|---:|---:|")
    for kind, zoom, med, p95, size, count in rows:
        print(f"| {names[kind]} | {zoom} | {med:.1f} | {p95:.1f} | {size:,.0f} | {count:,.0f} |")


if __name__ == "__main__":
    main()
