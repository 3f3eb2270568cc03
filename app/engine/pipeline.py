"""One recording in, the road out: the whole engine, step by step.

:func:`process_recording` reads as the method (docs/method.md), each step a
function with a frozen result:

1. odometry: the GPS fixes fused into distance, position and the car's own
   horizontal acceleration, with the stretches that cannot be trusted marked
   (:mod:`app.engine.odometry`); it comes first because the next step uses the
   car's acceleration to tell a turn or a braking from a phone being handled;
2. vertical parts: the vertical acceleration at any phone orientation, split at
   pauses and where the phone was really moved in the car
   (:mod:`app.engine.orientation`);
3. the vehicle: SSI-Cov on ordinary driving, weighed against a prior
   (:mod:`app.engine.vehicle`);
4. the road profile: denoising, double integration and SMND in one filter, on
   the distance grid (:mod:`app.engine.denoise`, :mod:`app.engine.smnd`);
5. deechoing: the rear axle's echo, lag and ratio found automatically
   (:mod:`app.engine.deecho`);
6. anomalies: profile and impact detections, fused (:mod:`app.engine.detect`);
7. roughness: IRI every 100 m with its coverage (:mod:`app.engine.iri`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from app.engine.deecho import EchoEstimate, deecho, estimate_echo
from app.engine.denoise import denoise, noise_sigma
from app.engine.detect import DetectionSettings, find_anomalies, grid_impacts
from app.engine.integrate import drift_cutoff_hz
from app.engine.iri import iri_segments, level_iri
from app.engine.odometry import (
    STANDING_SPEED_MPS,
    Odometry,
    OdometrySettings,
    distance_grid,
    odometry,
)
from app.engine.orientation import (
    MAX_GAP_S,
    OrientationSettings,
    VerticalSignal,
    nominal_rate,
    split_parts,
    vertical_acceleration,
)
from app.engine.recording import Recording, RecordingError, validate
from app.engine.results import (
    Cut,
    Diagnostics,
    Profile,
    RoughnessSegment,
    TripResult,
)
from app.engine.robust import runs
from app.engine.smnd import SmndResult, smnd
from app.engine.vehicle import VehicleSettings, identify_vehicle


@dataclass(frozen=True)
class EngineConfig:
    """Settings of the engine; the defaults need no tuning per car or trip."""

    #: Spacing of the distance grid (m): under a tenth of the shortest feature
    #: reported (0.2 m, a tyre's contact patch) and of IRI's 250 mm moving average.
    spacing_m: float = 0.05
    #: "wavelet" (the default), "bandpass" (the paper's 1-3.3 Hz) or "none".
    denoise: str = "wavelet"
    #: Cut-off of the drift high-pass (Hz); None chooses it from the noise level.
    highpass_hz: float | None = None
    #: False skips SSI-Cov: the vehicle's prior (or the default car) is used.
    identify: bool = True
    deecho: bool = True
    #: Normalise the echo kernel so a uniform rise stays one (a phone between two
    #: axles); False is the paper's kernel [1, 0 ... 0, r].
    echo_keeps_static_gain: bool = True
    #: A part of a recording shorter than this (s) is not processed: the shortest
    #: pass over one feature that phones record (5 to 10 s, measured on real passes).
    min_part_s: float = 5.0
    #: Seconds at each end of a part that the detector leaves alone: the drift
    #: filters' mirror padding makes the last second or so less certain.
    edge_guard_s: float = 1.5
    #: A grid point is usable when every sample it is interpolated from is (the
    #: interpolated share of usable samples is above this).
    usable_share: float = 0.999
    #: The car must have moved this far (m, trusted distance) for a profile.
    min_distance_m: float = 20.0
    #: Length of the roughness stretches (m); 100 m is the usual reporting
    #: interval of road agencies (ASTM E1926, section 8).
    roughness_segment_m: float = 100.0
    #: Wavelengths (m) in which the road's ISO 8608 level is measured for the IRI:
    #: the band where the profile's amplitude stays closest to the road's across the
    #: simulated mounts and speeds (``benchmarks/roughness.py``'s survey; shorter
    #: waves fall into the wheelbase's nulls and the wheels' hop, longer ones into the
    #: drift filter at city speeds).
    roughness_band_m: tuple[float, float] = (11.0, 30.0)
    #: How far either side of a stretch (m) its level is measured: 500 m of road in
    #: all, some 60 degrees of freedom in the band (about 9 % of sampling error in the
    #: IRI; 300 m gave 12 to 16 % on true ISO 8608 roads): a change of roughness shows
    #: over some 500 m, a short rough block between smooth ones is averaged with them.
    roughness_pad_m: float = 200.0
    #: The profile's amplitude over the road's in that band: the median over 80
    #: simulated trips (ISO 8608 classes A to D, 8 to 20 m/s, five mounts) on seeds
    #: apart from the benchmark's (``python benchmarks/roughness.py --survey``: 0.96,
    #: p10 0.73, p90 1.22; a phone on a compliant holder 0.77, in a pocket 1.22).
    roughness_band_gain: float = 0.96
    orientation: OrientationSettings = field(default_factory=OrientationSettings)
    odometry: OdometrySettings = field(default_factory=OdometrySettings)
    vehicle: VehicleSettings = field(default_factory=VehicleSettings)
    detection: DetectionSettings = field(default_factory=DetectionSettings)


@dataclass(frozen=True, eq=False)
class VerticalParts:
    """Step 2's result: the vertical acceleration of every part, and where it was cut.

    ``signals`` are the parts long enough to process; ``cuts`` the places where a
    part was cut because the phone was moved, or where the recording paused.
    """

    signals: tuple[VerticalSignal, ...]
    fs: float
    cuts: tuple[Cut, ...]

    @property
    def t_start(self) -> float:
        return self.signals[0].t0

    @property
    def t_end(self) -> float:
        last = self.signals[-1]
        return last.t0 + (last.acc.size - 1) / last.fs


@dataclass(frozen=True, eq=False)
class RoadProfile:
    """Step 4's result: the road after SMND on the distance grid (echo still in).

    ``usable`` marks grid points whose samples were all usable: moving, the phone
    at rest in its holder, trusted distance, away from the edges of a part.
    Outside trusted distance both profiles are NaN. ``displacement_m`` is float32:
    it is kept for the trip's figure only.
    """

    smnd_m: np.ndarray
    displacement_m: np.ndarray
    usable: np.ndarray


@dataclass(frozen=True, eq=False)
class Deechoed:
    """Step 5's result: the road under the front wheel, and the echo removed."""

    elevation_m: np.ndarray
    echo: EchoEstimate
    #: How far ahead of the phone the front wheel is (m), by the lever rule.
    front_offset_m: float


def vertical_parts(rec: Recording, odo: Odometry, cfg: EngineConfig) -> VerticalParts:
    """Step 2: the vertical acceleration of each part that is long enough.

    A pause over ``MAX_GAP_S`` splits the recording; within a part, the
    stretches around a real move of the phone in the car are left out.
    """
    acc = rec.accelerometer
    fs = nominal_rate(acc.t)
    car_acc = (odo.t, odo.along_accel_mps2, odo.across_accel_mps2)
    signals: list[VerticalSignal] = []
    cuts: list[Cut] = []
    parts = split_parts(acc.t)
    for k, (i0, i1) in enumerate(parts):
        if k > 0:
            gap = float(acc.t[i0] - acc.t[i0 - 1])
            cuts.append(Cut(float(acc.t[i0 - 1]), "pause",
                            f"The recording pauses for {gap:.1f} s (over {MAX_GAP_S} s)."))
        if acc.t[i1 - 1] - acc.t[i0] < cfg.min_part_s:
            continue
        v = vertical_acceleration(
            acc.t[i0:i1], acc.xyz[i0:i1],
            None if acc.gravity is None else acc.gravity[i0:i1],
            fs=fs, gyroscope=rec.gyroscope, car_acceleration=car_acc, settings=cfg.orientation,
        )
        cuts += [Cut(m.t, "moved", m.reason) for m in v.moves]
        signals += _steady_pieces(v, cfg.min_part_s)
    if not signals:
        raise RecordingError(
            f"The accelerometer has no stretch of {cfg.min_part_s:.0f} s without a pause over "
            f"{MAX_GAP_S} s.",
            "accelerometer.t",
        )
    return VerticalParts(tuple(signals), fs, tuple(cuts))


def _steady_pieces(v: VerticalSignal, min_part_s: float) -> list[VerticalSignal]:
    """The stretches of a part where the phone stayed put in its holder.

    Where the phone was moved, the projection on the vertical is wrong for a
    moment; cutting the part there (as at a pause) keeps that moment out of
    the filters, whose drift high-pass would otherwise ring for many seconds.
    """
    if not v.unreliable.any():
        return [v]
    return [
        replace(v, t0=v.t0 + i0 / v.fs, acc=v.acc[i0:i1], unreliable=np.zeros(i1 - i0, bool),
                moves=())
        for i0, i1 in runs(~v.unreliable)
        if (i1 - i0) / v.fs >= min_part_s
    ]


@dataclass(frozen=True, eq=False)
class _Frame:
    """What every SMND pass shares: the parts, the distance grid and the filters' inputs."""

    parts: VerticalParts
    odo: Odometry
    speeds: tuple[np.ndarray, ...]
    cleaned: tuple[np.ndarray, ...]
    grid: np.ndarray
    t_grid: np.ndarray
    highpass_hz: float
    cfg: EngineConfig


def road_profile(frame: _Frame, frequency_hz: float, damping_ratio: float) -> RoadProfile:
    """Step 4: SMND of every part with the given SDOF car, placed on the distance grid."""
    grid = frame.grid
    road = np.full(grid.size, np.nan)
    disp = np.full(grid.size, np.nan, dtype=np.float32)  # for the trip's figure only
    usable = np.zeros(grid.size, bool)
    for v, speed, clean in zip(frame.parts.signals, frame.speeds, frame.cleaned, strict=True):
        _place(smnd(clean, v.fs, frequency_hz, damping_ratio, highpass_hz=frame.highpass_hz),
               v, speed, frame, road, disp, usable)
    untrusted = ~frame.odo.trusted_at(frame.t_grid)
    road[untrusted] = np.nan
    disp[untrusted] = np.nan
    usable[untrusted] = False
    return RoadProfile(road, disp, usable)


def _place(res: SmndResult, v: VerticalSignal, speed: np.ndarray, frame: _Frame,
           road: np.ndarray, disp: np.ndarray, usable: np.ndarray) -> None:
    """One part's SMND put on the grid points its distance covers (``road``, ``disp`` and
    ``usable`` written there)."""
    cfg, odo, grid = frame.cfg, frame.odo, frame.grid
    t = v.t
    s = np.interp(t, odo.t, odo.distance_m)
    # the grid increases: the points from s[0] to s[-1] are one slice of it
    i0, i1 = int(np.searchsorted(grid, s[0], "left")), int(np.searchsorted(grid, s[-1], "right"))
    del s
    tg = frame.t_grid[i0:i1]
    road[i0:i1] = np.interp(tg, t, res.road)
    disp[i0:i1] = np.interp(tg, t, res.displacement)
    ok = ~v.unreliable & (speed >= STANDING_SPEED_MPS)
    ok_g = np.interp(tg, t, ok.astype(float)) > cfg.usable_share
    ok_g &= (tg >= t[0] + cfg.edge_guard_s) & (tg <= t[-1] - cfg.edge_guard_s)
    usable[i0:i1] = ok_g


def _usable_smnd(road: RoadProfile) -> np.ndarray:
    """The SMND profile where it is usable, NaN elsewhere: what the echo is found in."""
    return np.where(road.usable, road.smnd_m, np.nan)


def deechoed(road: RoadProfile, cfg: EngineConfig, wheelbase_m: float | None) -> Deechoed:
    """Step 5: the rear axle's echo found and removed, in distance."""
    echo = estimate_echo(_usable_smnd(road), cfg.spacing_m, wheelbase_m=wheelbase_m)
    found = echo.ratio > 0 and np.isfinite(echo.lag_m)
    elevation = road.smnd_m
    if cfg.deecho and found:
        elevation = deecho(road.smnd_m, cfg.spacing_m, echo.lag_m, echo.ratio,
                           keep_static_gain=cfg.echo_keeps_static_gain)
    return Deechoed(elevation, echo, echo.front_offset_m if found else 0.0)


def roughness(profile: Profile, usable: np.ndarray, cfg: EngineConfig) -> tuple[
        RoughnessSegment, ...]:
    """Step 7: the IRI of every stretch of ``cfg.roughness_segment_m`` of usable profile.

    The IRI is estimated from the road's level in the band the phone resolves
    (:func:`app.engine.iri.level_iri`); ASTM E1926 over the profile as it is (run
    only over usable profile, the length-weighted mean of a stretch's pieces) is
    kept beside it. ``coverage`` is the share of the stretch the pieces cover. A
    stretch with no usable piece, or too little band-passed profile around it for a
    level, gives nothing: it is never a smooth road.
    """
    segment_m = cfg.roughness_segment_m
    s = profile.distance_m
    masked = np.where(usable, profile.elevation_m, np.nan)
    pieces = iri_segments(s, masked, segment_m)
    by_stretch: dict[int, list[tuple[float, float, float]]] = {}
    for a, b, value in pieces:
        k = int(np.floor((a - s[0]) / segment_m + 1e-9))
        by_stretch.setdefault(k, []).append((a, b, value))
    keys = sorted(by_stretch)
    bounds = [(float(s[0] + k * segment_m), float(min(s[0] + (k + 1) * segment_m, s[-1])))
              for k in keys]
    levels = level_iri(s, masked, bounds, band_m=cfg.roughness_band_m,
                       pad_m=cfg.roughness_pad_m, amplitude_gain=cfg.roughness_band_gain)
    out = []
    for k, (start, end), level in zip(keys, bounds, levels, strict=True):
        if not np.isfinite(level):
            continue
        ps = by_stretch[k]
        lengths = np.array([b - a for a, b, _ in ps])
        values = np.array([v for _, _, v in ps])
        mid = 0.5 * (start + end)
        out.append(RoughnessSegment(
            start, end, float(level),
            float(np.interp(mid, s, profile.lat)), float(np.interp(mid, s, profile.lon)),
            coverage=float(min(1.0, np.sum(lengths) / max(end - start, 1e-9))),
            profile_iri_m_per_km=float(np.sum(lengths * values) / np.sum(lengths)),
        ))
    return tuple(out)


def process_recording(recording: Recording, config: EngineConfig | None = None) -> TripResult:
    """Road profile, anomalies and roughness from one phone recording.

    Parameters
    ----------
    recording : Recording
        Accelerometer (phone frame, gravity included), GPS, optional gyroscope and hints.
    config : EngineConfig, optional

    Returns
    -------
    TripResult

    Raises
    ------
    RecordingError
        When the recording cannot be processed (the message says why).
    """
    cfg = config or EngineConfig()
    validate(recording)
    acc = recording.accelerometer

    # 1. odometry over the accelerometer's span
    odo = odometry(recording.gps, t_start=float(acc.t[0]), t_end=float(acc.t[-1]),
                   settings=cfg.odometry)
    # 2. vertical parts
    parts = vertical_parts(recording, odo, cfg)
    fs = parts.fs
    travelled = _trusted_distance(odo, parts)
    if travelled < cfg.min_distance_m:
        moved = float(odo.distance_m[-1] - odo.distance_m[0])
        why = [w for w in odo.warnings if "could not be trusted" in w]
        if moved >= cfg.min_distance_m and why:
            # it moved far enough, but the GPS could not place it (a recording that
            # ends before the receiver has settled after its first fix): say so
            raise RecordingError(
                f"The car moved {moved:.0f} m, but only {travelled:.0f} m of it can be trusted "
                f"and at least {cfg.min_distance_m:.0f} m are needed: {why[0]}",
                "location",
            )
        raise RecordingError(
            f"The car moved only {travelled:.0f} m of trusted distance during the recording; "
            f"at least {cfg.min_distance_m:.0f} m are needed.",
            "location",
        )
    grid = distance_grid(float(odo.distance_m[-1]), cfg.spacing_m)
    t_grid = odo.time_at_distance(grid)
    highpass = cfg.highpass_hz or drift_cutoff_hz(
        noise_sigma(np.concatenate([s.acc for s in parts.signals])), fs)
    frame = _Frame(
        parts, odo,
        # the car's speed where the odometry can be trusted, else none: a speed held
        # past the GPS's last fix must not count as ordinary driving for SSI-Cov
        speeds=tuple(np.where(odo.trusted_at(s.t), odo.value("speed_mps", s.t), 0.0)
                     for s in parts.signals),
        cleaned=tuple(denoise(s.acc, fs, cfg.denoise) for s in parts.signals),
        grid=grid, t_grid=t_grid, highpass_hz=highpass, cfg=cfg,
    )

    # 3. the vehicle (a probe pass with the prior car finds the wheelbase when not given)
    probe_wheelbase = partial(_probe_wheelbase, frame)
    car = identify_vehicle(parts.signals, frame.speeds, recording.vehicle, probe_wheelbase,
                           cfg.vehicle, standing_speed_mps=STANDING_SPEED_MPS,
                           identify=cfg.identify)
    vehicle = car.parameters

    # 4. the road profile, and 5. deechoing
    road = road_profile(frame, car.smnd_frequency_hz, vehicle.damping_ratio)
    # the filters' inputs are done with: free them before the detectors' peak of memory
    del frame, probe_wheelbase
    de = deechoed(road, cfg, recording.vehicle.wheelbase_m)
    echo, front_offset_m = de.echo, de.front_offset_m
    lag = echo.lag_m if echo.ratio > 0 and np.isfinite(echo.lag_m) else None
    if vehicle.wheelbase_m is None and echo.ratio > 0 and echo.lag_from_data:
        vehicle = replace(vehicle, wheelbase_m=float(echo.lag_m), wheelbase_source="recording")

    # 6. anomalies: the impacts first, found in time over whole parts before the
    # profile's positions are built
    hits = grid_impacts(parts.signals, odo, grid, road.usable, echo_lag_m=lag,
                        settings=cfg.detection)
    # positions: the profile is the road under the front wheel, ahead of the phone
    t_road = odo.time_at_distance(grid + front_offset_m)
    lat, lon = np.interp(t_road, odo.t, odo.lat), np.interp(t_road, odo.t, odo.lon)
    del t_road  # a grid-long array no longer needed
    profile = Profile(
        distance_m=grid, elevation_m=de.elevation_m, lat=lat, lon=lon,
        t=t_grid, speed_mps=np.interp(t_grid, odo.t, odo.speed_mps),
        # for the trip's figure only: stored, never computed with again
        displacement_m=road.displacement_m, smnd_m=road.smnd_m.astype(np.float32),
    )
    usable = road.usable
    del road, de  # the SMND profile in float64 (its float32 copy is the profile's)
    anomalies = find_anomalies(profile, usable, parts.signals, odo, echo_lag_m=lag,
                               front_offset_m=front_offset_m, settings=cfg.detection,
                               hits=hits)
    n_parts, cuts = len(parts.signals), parts.cuts
    del parts, hits  # the vertical acceleration of every part

    # 7. roughness
    rough = roughness(profile, usable, cfg)

    diagnostics = Diagnostics(
        stabilization=car.diagram,
        echo_lag_m=float(echo.lag_m),
        echo_ratio=float(echo.ratio),
        echo_source=("recording" if echo.lag_from_data else "prior"),
        parts=n_parts,
        sample_rate_hz=fs,
        smnd_frequency_hz=car.smnd_frequency_hz,
        drift_highpass_hz=highpass,
        warnings=tuple(odo.warnings) + car.warnings,
        cuts=cuts,
        distance_source=odo.source,
        gps_fixes_used=int(odo.fixes_used),
        gps_fixes_rejected=int(odo.fixes_rejected),
        untrusted_distance_m=float(odo.untrusted_distance_m),
    )
    return TripResult(
        vehicle=vehicle,
        profile=profile,
        anomalies=tuple(anomalies),
        roughness=rough,
        diagnostics=diagnostics,
        distance_m=float(grid[-1]),
        duration_s=float(acc.t[-1] - acc.t[0]),
    )


def _probe_wheelbase(frame: _Frame, frequency_hz: float, damping_ratio: float) -> float | None:
    """The echo's lag (m) in the profile of a probe pass with the given car, if found."""
    # the probe's profile is freed once its usable part is taken
    e = estimate_echo(_usable_smnd(road_profile(frame, frequency_hz, damping_ratio)),
                      frame.cfg.spacing_m)
    return float(e.lag_m) if e.ratio > 0 and np.isfinite(e.lag_m) else None


def _trusted_distance(odo: Odometry, parts: VerticalParts) -> float:
    """Distance travelled (m) over the trusted stretches of the parts' time span."""
    inside = (odo.t >= parts.t_start) & (odo.t <= parts.t_end) & odo.trusted
    step = np.diff(odo.distance_m)
    return float(np.sum(step[inside[1:] & inside[:-1]]))


__all__: Sequence[str] = (
    "Deechoed",
    "EngineConfig",
    "RoadProfile",
    "VerticalParts",
    "deechoed",
    "process_recording",
    "road_profile",
    "roughness",
    "vertical_parts",
)
