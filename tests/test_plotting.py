"""The trip's figure: drawn from an engine result and from what a trip stored, also when
parts are missing (a trip stored before the figure's curves were kept, a car not
identified), with the reasons for the frequency used written in it."""

from __future__ import annotations

import io
import math
from dataclasses import replace

import matplotlib.image
import numpy as np
import pytest

from app.engine.results import StabilizationDiagram
from app.plotting import Car, Mark, Stretch, TripPicture, _why_this_frequency, plot_trip


def _picture(**changes) -> TripPicture:
    d = np.arange(0.0, 500.0, 0.05)
    road = 0.01 * np.sin(d / 7.0)
    full = TripPicture(
        distance_m=d, elevation_m=road, displacement_m=2 * road, smnd_m=1.1 * road,
        marks=(Mark("speed_bump", 199.5, 200.5, 200.0, 0.06, 1.0),
               Mark("pothole", 299.7, 300.3, 300.0, -0.04, 0.6)),
        stretches=(Stretch(0.0, 100.0, 1.5, 1.0), Stretch(100.0, 200.0, 9.0, 0.5)),
        stabilization=StabilizationDiagram(
            order=np.array([2, 4, 4]), frequency_hz=np.array([1.3, 1.31, 3.0]),
            damping_ratio=np.array([0.2, 0.21, 0.1]), stable=np.array([False, True, False]),
            chosen_frequency_hz=1.31, chosen_damping_ratio=0.21),
        car=Car(1.35, 0.25, "recording", 1.31, 0.21, 1.35 * 1.15), distance_total_m=500.0)
    return replace(full, **changes)


@pytest.mark.parametrize("changes", [
    {},
    # stored before the curves were kept, the car not identified, nothing found
    {"displacement_m": None, "smnd_m": None, "marks": (), "stretches": (),
     "stabilization": None, "car": Car(1.35, 0.225, "default")},
])
def test_the_figure_is_a_png_with_or_without_its_parts(changes):
    out = io.BytesIO()
    plot_trip(_picture(**changes), out, title="test")
    image = matplotlib.image.imread(io.BytesIO(out.getvalue()), format="png")
    assert image.shape[:2] == (1320, 1430)
    assert image[..., :3].std() > 0.05  # something is drawn


def test_the_figure_says_why_the_frequency_used_differs_from_the_poles():
    p = _picture()
    why = " ".join(_why_this_frequency(p.car, p.stabilization).split())
    assert "SSI-Cov's body mode: 1.31 Hz" in why
    assert "Used 1.35 Hz: that, weighed by its spread against the prior" in why
    assert "SMND ran at 1.55 Hz (1.15 x: a car with two axles)" in why
    prior = " ".join(_why_this_frequency(Car(1.2, 0.3, "prior", smnd_frequency_hz=1.2),
                                         None).split())
    assert prior == "Used 1.20 Hz: not identified on this trip, taken from the vehicle's " \
        "earlier trips."
    assert math.isnan(Car(1.2, 0.3, "prior").identified_frequency_hz)
