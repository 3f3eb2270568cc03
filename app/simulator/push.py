"""A simulated :class:`~app.engine.Recording` written as Sensor Logger's HTTP Push messages.

The app pushes what it records once every batch period: JSON objects with ``messageId``
(counting up from 0), ``sessionId``, ``deviceId`` and ``payload``, the readings of that
period, each ``{"name": <lower-case sensor>, "time": <UTC epoch ns>, "values": {...}}``
(the app's PUSHING.md and its TypeScript schema; some messages put the fields beside
``name`` instead: ``nested=False``). The readings are those the app's export of the same
recording holds (:mod:`app.simulator.export`, the same sensors, platforms, numbers and
precision, parsed back into numbers as the app sends them), so that a drive pushed and the
same drive uploaded as an export can be compared reading for reading. On Android the motion
sensors carry the legacy ``accuracy`` beside ``name`` (the README's "Live Data Streaming").
"""

from __future__ import annotations

import numpy as np

from app.engine.recording import Recording
from app.simulator.export import Platform, _sensorlogger_sensors
from app.simulator.gps import GpsLog

#: The app's legacy Android accuracy of the motion sensors: 3, "maximum accuracy".
ANDROID_ACCURACY = 3


def _reading(name: str, time_ns: int, values: dict, *, nested: bool,
             accuracy: int | None) -> dict:
    out: dict = {"name": name, "time": time_ns}
    if accuracy is not None:
        out["accuracy"] = accuracy
    if nested:
        out["values"] = values
    else:
        out.update(values)
    return out


def sensorlogger_push_messages(
    rec: Recording,
    *,
    batch_s: float = 1.0,
    session_id: str = "pavetrace-simulated-session",
    device_id: str = "pavetrace-simulated-phone",
    platform: Platform = "android",
    standardised: bool = False,
    nested: bool = True,
    start_unix_s: float | None = None,
    gps_log: GpsLog | None = None,
    first_message_id: int = 0,
) -> list[dict]:
    """The recording as the messages Sensor Logger's HTTP Push sends, in the order sent.

    Each message holds the readings of one ``batch_s`` (by their time); ``messageId``
    counts up from ``first_message_id``. The other parameters are those of
    :func:`app.simulator.export.sensorlogger_zip`.

    Examples
    --------
    >>> from app.simulator import paper_recording, paper_road
    >>> messages = sensorlogger_push_messages(paper_recording(paper_road()).recording)
    >>> sorted(messages[0])
    ['deviceId', 'messageId', 'payload', 'sessionId']
    >>> messages[0]["payload"][0]["name"], sorted(messages[0]["payload"][0]["values"])
    ('accelerometer', ['x', 'y', 'z'])
    """
    if batch_s <= 0:
        raise ValueError(f"batch_s must be positive, not {batch_s}.")
    sensors, _meta = _sensorlogger_sensors(
        rec, platform=platform, standardised=standardised, gravity_every=1, in_g=False,
        start_unix_s=start_unix_s, gps_log=gps_log)
    readings: list[tuple[int, int, dict]] = []  # (time, order, reading)
    for name, (header, cols) in sensors.items():
        key = name.lower()
        columns = dict(zip(header, cols, strict=True))
        times = [int(t) for t in columns.pop("time")]
        columns.pop("seconds_elapsed", None)
        numbers = {f: np.asarray(v, dtype=float).tolist() for f, v in columns.items()}
        accuracy = ANDROID_ACCURACY if platform == "android" and key != "location" else None
        for i, t in enumerate(times):
            values = {f: numbers[f][i] for f in numbers}
            readings.append((t, len(readings), _reading(key, t, values, nested=nested,
                                                        accuracy=accuracy)))
    readings.sort(key=lambda r: (r[0], r[1]))
    start = readings[0][0]
    batch_ns = int(round(batch_s * 1e9))
    messages: list[dict] = []
    for t, _order, reading in readings:
        k = (t - start) // batch_ns
        while len(messages) <= k:
            messages.append({"messageId": first_message_id + len(messages),
                             "sessionId": session_id, "deviceId": device_id, "payload": []})
        messages[k]["payload"].append(reading)
    sent = [m for m in messages if m["payload"]]
    for i, m in enumerate(sent):  # the app counts the messages it sends
        m["messageId"] = first_message_id + i
    return sent
