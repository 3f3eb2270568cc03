"""Sensor Logger's push messages read two ways: by the compiled schema
(``read_push_message``, the messages as the app sends them) and value by value
(``push_readings``, everything else, with a sentence for what is wrong). Both must give the
same readings wherever the first one reads a message, and the session's export must hold
them exactly."""

from __future__ import annotations

import copy
import io
import zipfile

import numpy as np
import orjson
import pytest

from app.importers import UploadError
from app.importers.sensorlogger import (
    PUSH_SENSORS,
    push_export_zip,
    push_readings,
    read_push_message,
)
from app.simulator.push import sensorlogger_push_messages


@pytest.fixture(scope="module", params=[(True, "android"), (False, "android"), (True, "ios"),
                                        (False, "ios")], ids=lambda p: f"nested={p[0]}-{p[1]}")
def messages(request, drive):
    nested, platform = request.param
    recording = drive[0]
    return sensorlogger_push_messages(recording, session_id="s", nested=nested,
                                      platform=platform)


def _same(a, b) -> None:
    assert list(a) == list(b)
    for key in a:
        np.testing.assert_array_equal(a[key].time, b[key].time)
        np.testing.assert_array_equal(a[key].values, b[key].values)


def test_the_compiled_schema_reads_what_the_checked_path_reads(messages):
    for message in messages:
        plain = read_push_message(orjson.dumps(message))
        assert plain is not None
        columns, samples = push_readings(message["payload"])
        _same(plain.columns, columns)
        assert (plain.samples, plain.message_id, plain.session_id) == (
            samples, message["messageId"], "s")


def _with(message: dict, index: int, **changes) -> bytes:
    out = copy.deepcopy(message)
    reading = out["payload"][index]
    target = reading.get("values", reading)
    for name, value in changes.items():
        (reading if name in ("time", "name", "values") else target)[name] = value
    return orjson.dumps(out)


def test_what_the_schema_does_not_take_is_left_to_the_checked_path(messages):
    message = messages[1]
    i = next(k for k, r in enumerate(message["payload"]) if r["name"] == "accelerometer")
    refused = {  # the checked path says what is wrong with these
        "a number as text": _with(message, i, x="0.5"),
        "a number missing": _with(message, i, x=None),
        "a time as text": _with(message, i, time="yesterday"),
        "a time before 1973": _with(message, i, time=5),
        "a time past int64": _with(message, i, time=2**63),
        "values that are null": _with(message, i, values=None),
        "a list for a number": _with(message, i, x=[1.0]),
    }
    for case, body in refused.items():
        assert read_push_message(body) is None, case
    assert read_push_message(orjson.dumps(message).replace(b'"x":', b'"x":1e999,"w":', 1)) \
        is None  # not finite
    with pytest.raises(UploadError) as exc:
        push_readings(orjson.loads(refused["a number missing"])["payload"])
    assert exc.value.field == f"payload[{i}].x"


def test_a_location_value_not_known_is_nan_both_ways(messages):
    message, i = next((m, k) for m in messages for k, r in enumerate(m["payload"])
                      if r["name"] == "location")
    body = _with(message, i, latitude=None, speed=None)
    plain = read_push_message(body)
    columns, _ = push_readings(orjson.loads(body)["payload"])
    _same(plain.columns, columns)
    row = plain.columns["location"].values[0]
    fields = PUSH_SENSORS["location"][1]
    assert np.isnan(row[fields.index("latitude")])
    assert np.isnan(row[fields.index("speed")])
    assert np.isfinite(row[fields.index("longitude")])


def test_the_export_holds_the_readings_in_time_order_exactly_as_pushed(messages):
    parts = [read_push_message(orjson.dumps(m)).columns for m in messages]
    arrived = parts[::-1] + parts[3:5]  # late ones, and two that came twice
    with zipfile.ZipFile(io.BytesIO(push_export_zip(arrived))) as zf:
        for key, (stem, fields) in PUSH_SENSORS.items():
            pushed = [p[key] for p in arrived if key in p]
            if not pushed:
                assert f"{stem}.csv" not in zf.namelist()
                continue
            lines = zf.read(f"{stem}.csv").decode().splitlines()
            assert lines[0] == "time," + ",".join(fields)
            rows = [line.split(",") for line in lines[1:]]
            times = np.array([int(r[0]) for r in rows])
            values = np.array([[float(c) if c else np.nan for c in r[1:]] for r in rows])
            expected_t = np.concatenate([c.time for c in pushed])
            order = np.argsort(expected_t, kind="stable")
            np.testing.assert_array_equal(times, expected_t[order])
            np.testing.assert_array_equal(values, np.concatenate(
                [c.values for c in pushed])[order])
