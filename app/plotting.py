"""Pictures of one processed trip, as the paper's Figure 13 shows them, and of the road across
one anomaly (matplotlib, no screen).

:func:`plot_trip` draws a :class:`TripPicture`: made from an engine result by
``pavetrace process --plot`` (:meth:`TripPicture.from_result`), and from a trip's stored
result and profile by ``GET /v1/trips/{trip_id}/profile.png``."""

from __future__ import annotations

import io
import math
import textwrap
from dataclasses import dataclass
from typing import BinaryIO

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.transforms import blended_transform_factory  # noqa: E402

from app.engine.results import StabilizationDiagram, TripResult  # noqa: E402
from app.engine.vehicle import VehicleSettings  # noqa: E402

BUMP_COLOUR, POTHOLE_COLOUR = "#d62728", "#1f77b4"
#: IRI classes (m/km): upper bound, colour and label, smooth to rough, after the IRI scale of
#: Sayers, Gillespie and Paterson (1986, World Bank Technical Paper 46): new pavements below
#: 2, older ones 2 to 4, worn 4 to 6, damaged 6 to 8, rough above. The map page colours its
#: roughness layer with the same classes (app/web).
IRI_CLASSES = ((2.0, "#1a9850", "below 2"), (4.0, "#91cf60", "2 to 4"),
               (6.0, "#fee08b", "4 to 6"), (8.0, "#fc8d59", "6 to 8"),
               (math.inf, "#d73027", "above 8"))
#: The close-up shows this much road on either side of the strongest anomaly (m).
ZOOM_HALF_WIDTH_M = 12.0
_CAR = VehicleSettings()
#: The explanation under the stabilization diagram is wrapped to fit its column.
WHY_WRAP_CHARS = 66


def iri_colour(iri: float) -> str:
    return next(colour for upper, colour, _ in IRI_CLASSES if iri < upper)


@dataclass(frozen=True)
class Mark:
    """An anomaly as the figure marks it (distances along the trip, m)."""

    type: str
    start_m: float
    end_m: float
    centre_m: float
    height_m: float
    length_m: float


@dataclass(frozen=True)
class Stretch:
    start_m: float
    end_m: float
    iri_m_per_km: float
    coverage: float


@dataclass(frozen=True)
class Car:
    """The figures of the vehicle step that the stabilization diagram explains."""

    frequency_used_hz: float
    damping_used: float
    #: "recording" (identified here and weighed against the prior), "prior" or "default"
    source: str
    identified_frequency_hz: float = math.nan
    identified_damping: float = math.nan
    smnd_frequency_hz: float = math.nan


@dataclass(frozen=True, eq=False)
class TripPicture:
    """What :func:`plot_trip` draws. ``displacement_m`` and ``smnd_m`` are None for a stored
    trip processed before they were kept."""

    distance_m: np.ndarray
    elevation_m: np.ndarray
    displacement_m: np.ndarray | None
    smnd_m: np.ndarray | None
    marks: tuple[Mark, ...]
    stretches: tuple[Stretch, ...]
    stabilization: StabilizationDiagram | None
    car: Car
    distance_total_m: float

    @classmethod
    def from_result(cls, result: TripResult) -> TripPicture:
        p, v = result.profile, result.vehicle
        return cls(
            distance_m=p.distance_m, elevation_m=p.elevation_m,
            displacement_m=p.displacement_m, smnd_m=p.smnd_m,
            marks=tuple(Mark(a.type, a.start_m, a.end_m, a.centre_m, a.height_m, a.length_m)
                        for a in result.anomalies),
            stretches=tuple(Stretch(r.start_m, r.end_m, r.iri_m_per_km, r.coverage)
                            for r in result.roughness),
            stabilization=result.diagnostics.stabilization,
            car=Car(v.natural_frequency_hz, v.damping_ratio, v.source,
                    v.identified_frequency_hz, v.identified_damping_ratio,
                    result.diagnostics.smnd_frequency_hz),
            distance_total_m=result.distance_m)


def _centred_cm(x: np.ndarray) -> np.ndarray:
    finite = np.isfinite(x)
    return 100 * (x - (np.median(x[finite]) if finite.any() else 0.0))


def _zoom_window(pic: TripPicture) -> tuple[float, float]:
    if pic.marks:
        a = max(pic.marks, key=lambda m: abs(m.height_m))
        return a.centre_m - ZOOM_HALF_WIDTH_M, a.centre_m + ZOOM_HALF_WIDTH_M
    start = float(pic.distance_m[0]) if pic.distance_m.size else 0.0
    return start, start + 2 * ZOOM_HALF_WIDTH_M


def _mark_anomalies(ax, marks: tuple[Mark, ...]) -> list:
    """Each anomaly as a triangle on the axes' edge (bumps up at the top, potholes down at
    the bottom) over a thin line: visible however long the trip is. Returns legend handles."""
    edge = blended_transform_factory(ax.transData, ax.transAxes)
    handles = []
    for kind, colour, y, symbol in (("speed_bump", BUMP_COLOUR, 0.96, "^"),
                                    ("pothole", POTHOLE_COLOUR, 0.04, "v")):
        at = [m.centre_m for m in marks if m.type == kind]
        for x in at:
            ax.axvline(x, color=colour, lw=0.6, alpha=0.45, zorder=1)
        ax.scatter(at, [y] * len(at), marker=symbol, s=36, color=colour, transform=edge,
                   zorder=4, clip_on=False)
        handles.append(Line2D([], [], ls="", marker=symbol, color=colour,
                              label=f"{kind.replace('_', ' ')}s ({len(at)})"))
    return handles


def _legend_outside(ax, handles=None, **kwargs) -> None:
    """The legend to the right of the axes, never over a curve."""
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8,
              frameon=False, borderaxespad=0.0, **kwargs)


def _why_this_frequency(car: Car, d: StabilizationDiagram | None) -> str:
    """The sentences under the stabilization diagram: why the frequency used can differ from
    the poles shown."""
    lines = []
    if d is not None and np.isfinite(d.chosen_frequency_hz):
        lines.append(f"SSI-Cov's body mode: {d.chosen_frequency_hz:.2f} Hz (the longest column "
                     "of stable poles).")
    elif d is not None:
        lines.append("No column of stable poles passed as the body mode.")
    if car.source == "recording" and np.isfinite(car.identified_frequency_hz):
        lines.append(f"Identified {car.identified_frequency_hz:.2f} Hz: the maximum-likelihood "
                     "fit of the car to the pooled spectrum, started there.")
        lines.append(f"Used {car.frequency_used_hz:.2f} Hz: that, weighed by its spread against "
                     f"the prior (the vehicle's earlier trips, else a typical car's "
                     f"{_CAR.default_frequency_hz} Hz).")
    else:
        why = {"prior": "the vehicle's earlier trips", "default": "a typical car"}.get(
            car.source, car.source)
        lines.append(f"Used {car.frequency_used_hz:.2f} Hz: not identified on this trip, "
                     f"taken from {why}.")
    if np.isfinite(car.smnd_frequency_hz) and \
            abs(car.smnd_frequency_hz - car.frequency_used_hz) > 0.005:
        lines.append(f"SMND ran at {car.smnd_frequency_hz:.2f} Hz "
                     f"({car.smnd_frequency_hz / car.frequency_used_hz:.2f} x: a car with two "
                     "axles).")
    return "\n".join(textwrap.fill(line, WHY_WRAP_CHARS) for line in lines)


def _stabilization(ax, pic: TripPicture) -> None:
    d, car = pic.stabilization, pic.car
    if d is not None and d.order.size:
        ax.scatter(d.frequency_hz[~d.stable], d.order[~d.stable], s=8, marker="x",
                   color="0.6", label="pole, unstable")
        ax.scatter(d.frequency_hz[d.stable], d.order[d.stable], s=14, marker="o",
                   facecolor="none", edgecolor="k", label="pole, stable")
        if np.isfinite(d.chosen_frequency_hz):
            ax.axvline(d.chosen_frequency_hz, color="0.3", lw=1, ls=":",
                       label=f"SSI-Cov's body mode {d.chosen_frequency_hz:.2f} Hz")
        ax.set_ylim(0, float(np.max(d.order)) + 2)
    else:
        ax.text(0.64, 0.6, "no stabilization diagram\n(the car was not identified here,\n"
                "or the trip was stored without it)", ha="center", va="center", fontsize=8,
                transform=ax.transAxes, color="0.4")
    if car.source == "recording" and np.isfinite(car.identified_frequency_hz):
        ax.axvline(car.identified_frequency_hz, color=BUMP_COLOUR, lw=1,
                   label=f"identified {car.identified_frequency_hz:.2f} Hz, "
                         f"zeta {car.identified_damping:.2f}")
    ax.axvline(car.frequency_used_hz, color="k", lw=1.5,
               label=f"used {car.frequency_used_hz:.2f} Hz, zeta {car.damping_used:.2f}")
    ax.set_xlim(0, 6)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("model order")
    ax.set_title("SSI-Cov stabilization diagram", fontsize=10)
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.08), frameon=False,
              ncol=2, borderaxespad=0.0)
    ax.text(0.0, -0.2, _why_this_frequency(car, d), transform=ax.transAxes, fontsize=7.5,
            va="top", ha="left",
            bbox={"boxstyle": "round", "facecolor": "#f4f4f4", "edgecolor": "0.8"})


def plot_trip(pic: TripPicture | TripResult, out: str | BinaryIO, *,
              title: str | None = None) -> None:
    """Write a PNG (to a path or a binary file): the double-integrated displacement and,
    beside it, the road profile by SMND and deechoing with the anomalies marked, the IRI of
    each stretch, a close-up of the strongest anomaly, and the stabilization diagram with
    what it means for the frequency used."""
    if isinstance(pic, TripResult):
        pic = TripPicture.from_result(pic)
    s = pic.distance_m
    fig = plt.figure(figsize=(13, 12), layout="constrained")
    grid = fig.add_gridspec(4, 3, height_ratios=[1.0, 1.5, 0.8, 2.0])
    ax_dint = fig.add_subplot(grid[0, :])
    ax_all = fig.add_subplot(grid[1, :], sharex=ax_dint)
    ax_iri = fig.add_subplot(grid[2, :], sharex=ax_dint)
    ax_zoom = fig.add_subplot(grid[3, :2])
    ax_stab = fig.add_subplot(grid[3, 2])
    lo, hi = _zoom_window(pic)
    fig.suptitle(title or f"{pic.distance_total_m:.0f} m, {len(pic.marks)} anomalies")

    # 1. what the phone moved: its own panel, so that the profile does not hide it
    if pic.displacement_m is not None:
        ax_dint.plot(s, _centred_cm(pic.displacement_m), color="0.45", lw=0.7,
                     label="double integration of\nthe phone's acceleration\n"
                           "(the car's body, echo included)")
        _legend_outside(ax_dint)
    else:
        ax_dint.text(0.5, 0.5, "the double integration was not stored with this trip",
                     ha="center", va="center", transform=ax_dint.transAxes, color="0.4")
    ax_dint.set_ylabel("body (cm)")
    ax_dint.set_title("what the phone moved", fontsize=10, loc="left")

    # 2. the road: SMND and deechoing, the anomalies marked on the edges
    ax_all.plot(s, _centred_cm(pic.elevation_m), color="k", lw=0.8)
    ax_all.axvspan(lo, hi, color="#ffd54f", alpha=0.35, lw=0, zorder=0)
    handles = [Line2D([], [], color="k", lw=1, label="road profile\n(SMND + deechoing)"),
               *_mark_anomalies(ax_all, pic.marks),
               Patch(color="#ffd54f", alpha=0.5, label="close-up below")]
    _legend_outside(ax_all, handles)
    ax_all.set_ylabel("road (cm)")
    ax_all.set_title("the road under the car", fontsize=10, loc="left")

    # 3. the roughness of each stretch
    for r in pic.stretches:
        if np.isfinite(r.iri_m_per_km):
            ax_iri.fill_between([r.start_m, r.end_m], 0, r.iri_m_per_km, step="pre",
                                color=iri_colour(r.iri_m_per_km),
                                alpha=0.35 + 0.65 * float(np.clip(r.coverage, 0, 1)), lw=0)
    ax_iri.set_ylabel("IRI (m/km)")
    ax_iri.set_xlabel("distance along the trip (m)")
    ax_iri.set_title("roughness of each stretch (paler: less of it could be trusted)",
                     fontsize=10, loc="left")
    _legend_outside(ax_iri, [Patch(color=c, label=f"IRI {label}") for _, c, label in
                             IRI_CLASSES])
    if not pic.stretches:
        ax_iri.text(0.5, 0.5, "no stretch long enough for an IRI", ha="center", va="center",
                    transform=ax_iri.transAxes, color="0.4")
    for ax in (ax_dint, ax_all, ax_iri):
        ax.grid(alpha=0.3)
    ax_dint.tick_params(labelbottom=False)
    ax_all.tick_params(labelbottom=False)

    # 4. the close-up: every curve, the anomaly's label above the plot, not on the curve
    sel = (s >= lo) & (s <= hi)
    ax_zoom.set_xlim(lo, hi)
    curves = [(pic.elevation_m, {"color": "k", "lw": 1.2, "label": "SMND + deechoing"})]
    if pic.smnd_m is not None:
        curves.append((pic.smnd_m, {"color": "tab:orange", "lw": 0.9, "ls": "--",
                                        "label": "SMND before deechoing"}))
    if pic.displacement_m is not None:
        curves.append((pic.displacement_m, {"color": "0.55", "lw": 0.9,
                                                "label": "double integration"}))
    for values, style in curves:
        ax_zoom.plot(s[sel], _centred_cm(values[sel]) if sel.any() else [], **style)
    edge = blended_transform_factory(ax_zoom.transData, ax_zoom.transAxes)
    for m in pic.marks:
        if lo <= m.centre_m <= hi:
            colour = BUMP_COLOUR if m.type == "speed_bump" else POTHOLE_COLOUR
            ax_zoom.axvspan(m.start_m, m.end_m, color=colour, alpha=0.18, lw=0)
            ax_zoom.annotate(f"{m.type.replace('_', ' ')}: {100 * m.height_m:+.1f} cm, "
                             f"{100 * m.length_m:.0f} cm long", (m.centre_m, 1.0),
                             xycoords=edge, xytext=(0, 4), textcoords="offset points",
                             ha="center", va="bottom", fontsize=8, color=colour)
    ax_zoom.set_xlabel("distance along the trip (m)")
    ax_zoom.set_ylabel("elevation (cm)")
    ax_zoom.set_title("close-up of the strongest anomaly", fontsize=10, loc="left", pad=16)
    ax_zoom.grid(alpha=0.3)
    ax_zoom.legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.0, -0.14), ncol=3,
                   frameon=False, borderaxespad=0.0)

    _stabilization(ax_stab, pic)
    fig.savefig(out, dpi=110, format="png")
    plt.close(fig)


#: Size of the map's picture of one anomaly (inches at PROFILE_PICTURE_DPI): 420 x 230 pixels,
#: what fits a map popup on a phone.
PROFILE_PICTURE_SIZE_IN = (4.2, 2.3)
PROFILE_PICTURE_DPI = 100


def plot_profile_across(offset_m: np.ndarray, elevation_m: np.ndarray, *, kind: str,
                        height_m: float, length_m: float, caption: str) -> bytes:
    """A small PNG of the road profile across one anomaly: ``offset_m`` is the distance from
    its centre along the trip, ``elevation_m`` the profile there; the anomaly's extent
    (``length_m`` about 0) is shaded in its type's colour and labelled with its height."""
    colour = BUMP_COLOUR if kind == "speed_bump" else POTHOLE_COLOUR
    fig, ax = plt.subplots(figsize=PROFILE_PICTURE_SIZE_IN, constrained_layout=True)
    finite = np.isfinite(elevation_m)
    base = np.nanmedian(elevation_m) if finite.any() else 0.0
    ax.plot(offset_m, 100 * (elevation_m - base), color="k", lw=1.0)
    ax.axvspan(-length_m / 2, length_m / 2, color=colour, alpha=0.3, lw=0,
               label=f"{kind.replace('_', ' ')}: {100 * height_m:+.1f} cm, "
                     f"{100 * length_m:.0f} cm long")
    ax.axhline(0, color="0.7", lw=0.6)
    ax.set_xlabel("distance from its centre (m)", fontsize=8)
    ax.set_ylabel("elevation (cm)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=7, frameon=False)
    ax.margins(y=0.35)
    ax.set_title(caption, fontsize=8)
    out = io.BytesIO()
    fig.savefig(out, format="png", dpi=PROFILE_PICTURE_DPI)
    plt.close(fig)
    return out.getvalue()
