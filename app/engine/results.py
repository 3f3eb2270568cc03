"""The engine's output: frozen dataclasses with named fields."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

AnomalyType = Literal["speed_bump", "pothole"]
#: Which detector found an anomaly: the road profile, the impact the car felt, or both.
DetectorName = Literal["profile", "impact", "both"]
#: Where the vehicle parameters came from: identified on this recording, the
#: prior given with it (for example the vehicle's estimate from earlier trips), or a default.
ParameterSource = Literal["recording", "prior", "default"]


@dataclass(frozen=True)
class VehicleParameters:
    """The car's body mode, and where it came from.

    With ``source="recording"`` it is this recording's SSI-Cov estimate weighed
    by its spread against the prior (the vehicle's own or the population's);
    SMND uses it (times ``EngineConfig.two_axle_frequency_factor`` for a car
    with two axles, see ``Diagnostics.smnd_frequency_hz``).
    """

    natural_frequency_hz: float
    damping_ratio: float
    source: ParameterSource
    wheelbase_m: float | None
    wheelbase_source: ParameterSource | None
    #: Interquartile spread of the window estimates (NaN when not identified here).
    frequency_spread_hz: float = float("nan")
    damping_spread: float = float("nan")
    #: Number of ordinary-driving windows the identification rests on.
    windows: int = 0
    #: Seconds of ordinary driving the identification rests on.
    identified_seconds: float = 0.0
    #: SSI-Cov's estimate from this recording alone, before it is weighed
    #: against the prior (NaN when not identified here).
    identified_frequency_hz: float = float("nan")
    identified_damping_ratio: float = float("nan")


@dataclass(frozen=True, eq=False)
class Profile:
    """The road under the car on a uniform distance grid.

    ``displacement_m`` is the double-integrated body displacement (what the phone
    moved), ``smnd_m`` the road after SMND with the echo still in it, and
    ``elevation_m`` the deechoed road profile. NaN marks grid points in a gap
    between parts of the recording. ``displacement_m`` and ``smnd_m`` are kept for
    the trip's figure only, in float32 (the engine computes in float64; the figure
    and the stored profile, at 10 micrometres, need no more).
    """

    distance_m: np.ndarray
    elevation_m: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    t: np.ndarray
    speed_mps: np.ndarray
    displacement_m: np.ndarray
    smnd_m: np.ndarray

    @property
    def spacing_m(self) -> float:
        return float(self.distance_m[1] - self.distance_m[0]) if self.distance_m.size > 1 else 0.0


@dataclass(frozen=True)
class Anomaly:
    """A segment where the profile leaves its local baseline."""

    type: AnomalyType
    height_m: float  # signed: positive up (bump), negative down (pothole)
    length_m: float
    start_m: float
    end_m: float
    centre_m: float
    lat: float
    lon: float
    start_lat: float
    start_lon: float
    end_lat: float
    end_lon: float
    speed_mps: float
    confidence: float  # 0..1
    t: float  # time (s, the recording's clock) at the centre
    #: GPS horizontal accuracy (m) at the centre; NaN when the phone gave none.
    position_accuracy_m: float = float("nan")
    #: Peak vertical acceleration felt at the phone around the anomaly (m/s^2),
    #: the jolt a driver feels; NaN when not measured.
    severity_mps2: float = float("nan")
    #: False when the feature is too short for its height to be resolved from
    #: the profile (shorter than the tyre's contact or the grid can show): the
    #: height is then an estimate of what the car felt, not of the road.
    height_resolved: bool = True
    #: Which detector found it.
    detected_by: DetectorName = "profile"


@dataclass(frozen=True)
class RoughnessSegment:
    """The roughness of one stretch of road.

    ``iri_m_per_km`` is the IRI estimated from the road's ISO 8608 level in the band
    of wavelengths the phone resolves (:func:`app.engine.iri.level_iri`);
    ``profile_iri_m_per_km`` is ASTM E1926 run over the estimated profile as it is,
    kept for comparison (it holds the wheelbase's nulls and the wheels' hop of the
    car that drove). ``coverage`` is the share (0..1) of the stretch whose profile
    could be trusted.
    """

    start_m: float
    end_m: float
    iri_m_per_km: float
    lat: float
    lon: float
    coverage: float = 1.0
    profile_iri_m_per_km: float = float("nan")


@dataclass(frozen=True)
class Cut:
    """A place where the recording was cut: the phone was moved, or the recording paused.

    ``t`` is the time (s, the recording's clock), ``kind`` "moved" or "pause",
    and ``reason`` a sentence for a person.
    """

    t: float
    kind: Literal["moved", "pause"]
    reason: str


@dataclass(frozen=True, eq=False)
class StabilizationDiagram:
    """All poles of an SSI-Cov run over a range of model orders.

    One entry per pole: its model order, frequency (Hz), damping ratio and whether
    it is stable (frequency and damping agree with the next-lower order within
    the tolerances).
    """

    order: np.ndarray
    frequency_hz: np.ndarray
    damping_ratio: np.ndarray
    stable: np.ndarray
    #: The chosen body mode (NaN when none was found).
    chosen_frequency_hz: float = float("nan")
    chosen_damping_ratio: float = float("nan")
    #: Each pole's share of the output covariance: its modal amplitude 2 |c_i g_i|
    #: over R_0 (None when not computed).
    amplitude: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Diagnostics:
    """What the engine found on the way, for people and plots."""

    stabilization: StabilizationDiagram | None
    echo_lag_m: float
    echo_ratio: float
    echo_source: ParameterSource
    parts: int
    sample_rate_hz: float
    #: the equivalent SDOF frequency SMND used (Hz) and the drift high-pass (Hz)
    smnd_frequency_hz: float = float("nan")
    drift_highpass_hz: float = float("nan")
    warnings: tuple[str, ...] = ()
    #: where the recording was cut, and why
    cuts: tuple[Cut, ...] = ()
    #: what carried the distance (for example "gps-doppler"), the GPS fixes
    #: used and left out, and the distance (m) that could not be trusted
    distance_source: str = ""
    gps_fixes_used: int = 0
    gps_fixes_rejected: int = 0
    untrusted_distance_m: float = 0.0


@dataclass(frozen=True, eq=False)
class TripResult:
    """Everything the engine computes from one recording."""

    vehicle: VehicleParameters
    profile: Profile
    anomalies: tuple[Anomaly, ...]
    roughness: tuple[RoughnessSegment, ...]
    diagnostics: Diagnostics
    distance_m: float
    duration_s: float
