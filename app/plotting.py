"""Pictures of one processed trip, as the paper's Figure 13 shows them (matplotlib, no screen)."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from app.engine.results import TripResult  # noqa: E402

BUMP_COLOUR, POTHOLE_COLOUR = "#d62728", "#1f77b4"


def _zoom_window(result: TripResult) -> tuple[float, float]:
    if result.anomalies:
        a = max(result.anomalies, key=lambda x: abs(x.height_m))
        return a.centre_m - 12.0, a.centre_m + 12.0
    return 0.0, min(60.0, result.distance_m)


def plot_trip(result: TripResult, path: str, *, title: str | None = None) -> None:
    """Write a PNG: the whole profile, a close-up of the strongest anomaly (double
    integration beside SMND with deechoing), and the stabilization diagram."""
    p = result.profile
    s = p.distance_m
    fig = plt.figure(figsize=(13, 8.5), constrained_layout=True)
    grid = fig.add_gridspec(2, 3)
    ax_all = fig.add_subplot(grid[0, :])
    ax_zoom = fig.add_subplot(grid[1, :2])
    ax_stab = fig.add_subplot(grid[1, 2])

    def centred(x):
        return 100 * (x - np.nanmedian(x))

    for ax in (ax_all, ax_zoom):
        ax.plot(s, centred(p.displacement_m), color="0.6", lw=0.8,
                label="double integration (car and echo included)")
        ax.plot(s, centred(p.elevation_m), color="k", lw=1.0, label="SMND + deechoing")
        for a in result.anomalies:
            colour = BUMP_COLOUR if a.type == "speed_bump" else POTHOLE_COLOUR
            ax.axvspan(a.start_m, a.end_m, color=colour, alpha=0.25, lw=0)
        ax.set_ylabel("elevation (cm)")
        ax.grid(alpha=0.3)
    ax_all.set_title(title or (
        f"{result.distance_m:.0f} m, {len(result.anomalies)} anomalies "
        f"(red: speed bumps, blue: potholes)"))
    ax_all.legend(loc="upper right", fontsize=8)
    lo, hi = _zoom_window(result)
    sel = (s >= lo) & (s <= hi)
    ax_zoom.set_xlim(lo, hi)
    if sel.any():
        both = np.concatenate([centred(p.displacement_m)[sel], centred(p.elevation_m)[sel]])
        both = both[np.isfinite(both)]
        if both.size:
            ax_zoom.set_ylim(both.min() - 1, both.max() + 1)
    ax_zoom.plot(s[sel], centred(p.smnd_m)[sel], color="tab:orange", lw=0.8, ls="--",
                 label="SMND before deechoing")
    ax_zoom.set_xlabel("distance along the trip (m)")
    ax_zoom.set_title("close-up of the strongest anomaly")
    ax_zoom.legend(loc="upper right", fontsize=8)
    for a in result.anomalies:
        if lo <= a.centre_m <= hi:
            ax_zoom.annotate(f"{a.type.replace('_', ' ')}\n{100 * a.height_m:+.1f} cm, "
                             f"{100 * a.length_m:.0f} cm", (a.centre_m, 100 * a.height_m),
                             fontsize=8, ha="center")

    d = result.diagnostics.stabilization
    v = result.vehicle
    if d is not None and d.order.size:
        ax_stab.scatter(d.frequency_hz[~d.stable], d.order[~d.stable], s=8, marker="x",
                        color="0.6", label="unstable")
        ax_stab.scatter(d.frequency_hz[d.stable], d.order[d.stable], s=14, marker="o",
                        facecolor="none", edgecolor="k", label="stable")
        if np.isfinite(d.chosen_frequency_hz):
            ax_stab.axvline(d.chosen_frequency_hz, color="0.3", lw=1, ls=":",
                            label=f"SSI-Cov's pick {d.chosen_frequency_hz:.2f} Hz, "
                                  f"zeta {d.chosen_damping_ratio:.2f}")
        if np.isfinite(v.identified_frequency_hz):
            ax_stab.axvline(v.identified_frequency_hz, color=BUMP_COLOUR, lw=1,
                            label=f"refined {v.identified_frequency_hz:.2f} Hz, "
                                  f"zeta {v.identified_damping_ratio:.2f}")
        ax_stab.axvline(v.natural_frequency_hz, color="k", lw=1.5,
                        label=f"used ({v.source}) {v.natural_frequency_hz:.2f} Hz, "
                              f"zeta {v.damping_ratio:.2f}")
        ax_stab.set_xlim(0, 6)
        ax_stab.legend(fontsize=7, loc="lower right")
    else:
        ax_stab.text(0.5, 0.5, f"not identified here:\n{v.natural_frequency_hz:.2f} Hz, "
                     f"zeta {v.damping_ratio:.2f} ({v.source})", ha="center", va="center",
                     transform=ax_stab.transAxes)
    ax_stab.set_xlabel("frequency (Hz)")
    ax_stab.set_ylabel("model order")
    ax_stab.set_title("SSI-Cov stabilization diagram")
    fig.savefig(path, dpi=110)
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
