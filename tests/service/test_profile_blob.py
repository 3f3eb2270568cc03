"""The stored profile: written in chunks, the same bytes as the whole body at once."""

from __future__ import annotations

import json
import math
import zlib

import numpy as np
import pytest

from app.engine import process_recording
from app.simulator.scenario import realistic_trip
from app.trips import schemas


@pytest.fixture(scope="module")
def result():
    return process_recording(realistic_trip(1).recording)


def _one_shot(result) -> bytes:
    p = result.profile

    def cell(x, digits):
        return round(float(x), digits) if math.isfinite(x) else None

    body = {"distance_m": [round(float(x), 3) for x in p.distance_m],
            "elevation_m": [cell(x, 5) for x in p.elevation_m],
            "lat": [cell(x, 8) for x in p.lat], "lon": [cell(x, 8) for x in p.lon],
            "displacement_m": [cell(x, 5) for x in p.displacement_m],
            "smnd_m": [cell(x, 5) for x in p.smnd_m]}
    return zlib.compress(json.dumps(body, separators=(",", ":")).encode(), 6)


@pytest.mark.parametrize("chunk", [7, 1000, schemas.PROFILE_CHUNK])
def test_the_profile_written_in_chunks_is_the_whole_body_compressed(result, chunk, monkeypatch):
    monkeypatch.setattr(schemas, "PROFILE_CHUNK", chunk)
    blob = schemas.profile_blob(result)
    assert blob == _one_shot(result)
    back = json.loads(zlib.decompress(blob))
    p = result.profile
    assert len(back["elevation_m"]) == p.elevation_m.size > 3 * 7
    finite = np.isfinite(p.elevation_m)
    assert not finite.all()  # the gaps are there, written as null
    got = np.array([np.nan if v is None else v for v in back["elevation_m"]])
    np.testing.assert_allclose(got[finite], p.elevation_m[finite], rtol=0, atol=5e-6)
    assert np.isnan(got[~finite]).all()


def test_the_stored_profile_reads_back_as_arrays_with_nan_in_its_gaps(result):
    back = schemas.read_profile_blob(schemas.profile_blob(result))
    p = result.profile
    for name, atol in (("distance_m", 5e-4), ("elevation_m", 5e-6), ("lat", 5e-9),
                       ("lon", 5e-9), ("displacement_m", 5e-6), ("smnd_m", 5e-6)):
        assert back[name].dtype == float
        np.testing.assert_allclose(back[name], getattr(p, name), rtol=0, atol=atol,
                                   equal_nan=True, err_msg=name)
    assert np.isnan(back["elevation_m"]).any()
