from __future__ import annotations

import math

import numpy as np
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.core.db import utcnow
from app.core.errors import NotFound
from app.devices.models import Device
from app.engine.recording import VehicleHints
from app.engine.results import VehicleParameters
from app.vehicles import repository
from app.vehicles.models import Vehicle, VehicleEstimate


def get_or_create_vehicle(
    *, session: Session, device_id: str, external_id: str, wheelbase_m: float | None = None
) -> Vehicle:
    """The device's vehicle ``external_id``, created on first use; a given wheelbase is kept."""
    vehicle = repository.find_vehicle(session, device_id, external_id)
    if vehicle is None:
        try:
            with session.begin_nested():
                vehicle = Vehicle(device_id=device_id, external_id=external_id,
                                  wheelbase_m=wheelbase_m, trips=0)
                session.add(vehicle)
        except IntegrityError:  # created meanwhile by a concurrent upload
            vehicle = repository.find_vehicle(session, device_id, external_id)
            assert vehicle is not None
    if wheelbase_m is not None and vehicle.wheelbase_m != wheelbase_m:
        vehicle.wheelbase_m = wheelbase_m
        vehicle.updated_at = utcnow()
    return vehicle


def get_vehicle(*, session: Session, device: Device, external_id: str) -> Vehicle:
    """The device's own vehicle (404 for anyone else's)."""
    vehicle = repository.find_vehicle(session, device.id, external_id)
    if vehicle is None:
        raise NotFound(f"This device has no vehicle {external_id!r}.", field="vehicle_id")
    return vehicle


def prior_hints(vehicle: Vehicle | None, *, wheelbase_m: float | None = None) -> VehicleHints:
    """What earlier trips tell the engine about the car (its prior), as VehicleHints."""
    if vehicle is None:
        return VehicleHints(wheelbase_m=wheelbase_m)
    known = vehicle.trips > 0 and vehicle.natural_frequency_hz is not None
    return VehicleHints(
        wheelbase_m=wheelbase_m if wheelbase_m is not None else vehicle.wheelbase_m,
        natural_frequency_hz=vehicle.natural_frequency_hz if known else None,
        damping_ratio=vehicle.damping_ratio if known else None,
    )


def _iqr(values: list[float]) -> float:
    q1, q3 = np.percentile(values, [25, 75])
    return float(q3 - q1)


def record_estimate(
    *, session: Session, vehicle_id: int, trip_id: str, parameters: VehicleParameters
) -> Vehicle | None:
    """Fold one trip's own SSI-Cov estimate into its vehicle (median over its trips,
    interquartile spread); a trip processed again replaces its earlier estimate."""
    vehicle = repository.lock_vehicle(session, vehicle_id)
    if vehicle is None:
        return None
    existing = session.get(VehicleEstimate, trip_id)
    if parameters.source != "recording":
        if existing is not None:
            session.delete(existing)
            session.flush()
            _refresh(session, vehicle)
        return vehicle
    wheelbase = parameters.wheelbase_m if parameters.wheelbase_source == "recording" else None
    if existing is None:
        existing = VehicleEstimate(trip_id=trip_id, vehicle_id=vehicle.id)
        session.add(existing)
    # the trip's own estimate, not the one weighed against this vehicle's prior:
    # folding that back in would count the prior again with every trip
    existing.natural_frequency_hz = _own(parameters.identified_frequency_hz,
                                         parameters.natural_frequency_hz)
    existing.damping_ratio = _own(parameters.identified_damping_ratio, parameters.damping_ratio)
    existing.wheelbase_m = wheelbase
    existing.windows = int(parameters.windows)
    existing.identified_seconds = float(parameters.identified_seconds)
    session.flush()
    _refresh(session, vehicle, own_spread=parameters)
    return vehicle


def forget_trip(*, session: Session, vehicle_id: int, trip_id: str) -> None:
    """Take a deleted trip's estimate out of its vehicle: the median over the others."""
    vehicle = repository.lock_vehicle(session, vehicle_id)
    existing = session.get(VehicleEstimate, trip_id)
    if existing is not None:
        session.delete(existing)
        session.flush()
    if vehicle is not None:
        _refresh(session, vehicle)


def _own(raw: float, used: float) -> float:
    return float(raw) if np.isfinite(raw) else float(used)


def _refresh(
    session: Session, vehicle: Vehicle, own_spread: VehicleParameters | None = None
) -> None:
    rows = repository.estimates(session, vehicle.id)
    vehicle.trips = len(rows)
    vehicle.updated_at = utcnow()
    if not rows:
        vehicle.natural_frequency_hz = vehicle.damping_ratio = None
        vehicle.frequency_spread_hz = vehicle.damping_spread = None
        return
    f = [r.natural_frequency_hz for r in rows]
    z = [r.damping_ratio for r in rows]
    vehicle.natural_frequency_hz = float(np.median(f))
    vehicle.damping_ratio = float(np.median(z))
    if len(rows) >= 2:
        vehicle.frequency_spread_hz = _iqr(f)
        vehicle.damping_spread = _iqr(z)
    elif own_spread is not None:
        vehicle.frequency_spread_hz = _finite_or_none(own_spread.frequency_spread_hz)
        vehicle.damping_spread = _finite_or_none(own_spread.damping_spread)
    wheelbases = [r.wheelbase_m for r in rows if r.wheelbase_m is not None]
    if vehicle.wheelbase_m is None and wheelbases:
        vehicle.wheelbase_m = float(np.median(wheelbases))


def _finite_or_none(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None
