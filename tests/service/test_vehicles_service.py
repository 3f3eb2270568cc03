"""Vehicles keep their natural frequency and damping across trips (median and IQR)."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.errors import NotFound
from app.trips.models import Trip
from app.vehicles.service import get_or_create_vehicle, get_vehicle, prior_hints, record_estimate

from .builders import vehicle


def _trip(session, device, vehicle_id, n):
    trip = Trip(device_id=device.id, client_trip_id=f"trip-{n}", vehicle_id=vehicle_id,
                status="processing", source="pavetrace-json", notes=[], start_time_known=True,
                attempts=1)
    session.add(trip)
    session.flush()
    return trip


def test_estimates_fold_into_median_and_spread(session, device_factory):
    d = device_factory()
    car = get_or_create_vehicle(session=session, device_id=d.id, external_id="car",
                                wheelbase_m=2.6)
    assert prior_hints(car).natural_frequency_hz is None  # nothing known yet
    freqs, damps = [1.20, 1.30, 1.28, 1.50], [0.25, 0.30, 0.28, 0.35]
    for n, (f, z) in enumerate(zip(freqs, damps, strict=True)):
        trip = _trip(session, d, car.id, n)
        record_estimate(session=session, vehicle_id=car.id, trip_id=trip.id,
                        parameters=vehicle(f, z))
    assert car.trips == 4
    np.testing.assert_allclose(car.natural_frequency_hz, np.median(freqs))
    np.testing.assert_allclose(car.damping_ratio, np.median(damps))
    q1, q3 = np.percentile(freqs, [25, 75])
    np.testing.assert_allclose(car.frequency_spread_hz, q3 - q1)
    hints = prior_hints(car)
    assert (hints.natural_frequency_hz, hints.damping_ratio, hints.wheelbase_m) == (
        car.natural_frequency_hz, car.damping_ratio, 2.6)


def test_a_trip_processed_again_replaces_its_estimate(session, device_factory):
    d = device_factory()
    car = get_or_create_vehicle(session=session, device_id=d.id, external_id="van")
    trip = _trip(session, d, car.id, 0)
    for f in (1.1, 1.4, 1.4):
        record_estimate(session=session, vehicle_id=car.id, trip_id=trip.id,
                        parameters=vehicle(f, 0.3))
    assert car.trips == 1
    np.testing.assert_allclose(car.natural_frequency_hz, 1.4)


def test_prior_and_default_trips_do_not_update_the_estimate(session, device_factory):
    d = device_factory()
    car = get_or_create_vehicle(session=session, device_id=d.id, external_id="car")
    first = _trip(session, d, car.id, 0)
    record_estimate(session=session, vehicle_id=car.id, trip_id=first.id,
                    parameters=vehicle(1.25, 0.3))
    for n, source in enumerate(("prior", "default"), start=1):
        trip = _trip(session, d, car.id, n)
        record_estimate(session=session, vehicle_id=car.id, trip_id=trip.id,
                        parameters=vehicle(1.9, 0.1, source=source))
    assert car.trips == 1
    np.testing.assert_allclose(car.natural_frequency_hz, 1.25)


def test_vehicles_belong_to_their_device(session, device_factory):
    a, b = device_factory(), device_factory()
    mine = get_or_create_vehicle(session=session, device_id=a.id, external_id="car")
    theirs = get_or_create_vehicle(session=session, device_id=b.id, external_id="car")
    assert mine.id != theirs.id
    assert get_or_create_vehicle(session=session, device_id=a.id, external_id="car").id == mine.id
    with pytest.raises(NotFound, match="no vehicle"):
        get_vehicle(session=session, device=b, external_id="truck")
