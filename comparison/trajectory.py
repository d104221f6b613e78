"""What a free particle's trajectory says, derived the same way for every engine, and what a run
writes of it (the derived quantities as a report tabulates them, trajectory.csv, a ParaView polyline,
the figure).

Input: time series of the centre (x unwrapped), the major axis, the body's angular velocity and
the undisturbed flow's velocity gradient at the centre. The undisturbed duct flow u(y, z) e_x is
locally a simple shear: flow direction e1 = x, gradient direction e2 = grad u / |grad u|,
vorticity along -e3 with e3 = e1 x e2 and shear rate gamma = |grad u|. In that frame, with the
major axis p = (p1, p2, p3), Jeffery's orbit constant (Jeffery 1922; phi from the flow direction
in the flow-gradient plane, theta from the vorticity axis) is

    C = tan(theta) sqrt(lambda^2 sin^2 phi + cos^2 phi) / lambda = sqrt(p1^2 + lambda^2 p2^2) / (lambda |p3|),

constant along a Jeffery orbit; its normalised form e = C / (1 + C) is 0 for logrolling (axis along
the vorticity) and 1 for tumbling (axis in the flow-gradient plane).

Modes, from the median of e over a window: logrolling below LOGROLLING_MAX, tumbling above
TUMBLING_MIN, kayaking between; "transitional" where the window's two halves differ in median e
by more than TRANSITION_DRIFT (the orbit is still drifting).

Focusing (both stated in the scene's keys and the report):
- the stop: focused at t once the mean cross-section position over [t - W, t] differs from the
  mean over [t - 2W, t - W] by less than `tolerance` x the half-side, along y and along z;
- the focusing position: the mean over the last window, with half its peak-to-peak as the
  oscillation amplitude; the focusing time t_f: the first time from which the position, averaged
  over W/2, stays within `band` x the half-side of the focusing position (both axes); the focusing
  length L_f: the downstream distance x(t_f) - x(0).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from comparison import report

LOGROLLING_MAX = 0.1
TUMBLING_MIN = 0.9
TRANSITION_DRIFT = 0.1
CSV_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "axis_x", "axis_y", "axis_z",
               "omega_x_1_s", "omega_y_1_s", "omega_z_1_s", "u_fluid_m_s", "vorticity_y_1_s", "vorticity_z_1_s",
               "orbit_parameter")
MIN_SHEAR = 1e-6            # of the largest shear rate on the path: below it the frame is undefined


def shear_frames(gradient: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3, 3) rows e1, e2, e3 of the local shear frame and the shear rate (N,), from the
    undisturbed gradient (N, 2) = [du/dy, du/dz]."""
    g = np.asarray(gradient, float)
    gamma = np.hypot(g[:, 0], g[:, 1])
    safe = np.where(gamma > 0, gamma, 1.0)
    e1 = np.tile([1.0, 0.0, 0.0], (len(g), 1))
    e2 = np.column_stack([np.zeros(len(g)), g[:, 0] / safe, g[:, 1] / safe])
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=1), gamma


def in_frame(vectors: np.ndarray, frames: np.ndarray) -> np.ndarray:
    return np.einsum("nij,nj->ni", frames, vectors)


def orbit_parameter(axis: np.ndarray, frames: np.ndarray, aspect_ratio: float) -> np.ndarray:
    """e = C / (1 + C) of each sample (N,): 0 logrolling, 1 tumbling."""
    p = in_frame(axis, frames)
    tumbling = np.sqrt(p[:, 0] ** 2 + aspect_ratio**2 * p[:, 1] ** 2)
    return tumbling / np.maximum(tumbling + aspect_ratio * np.abs(p[:, 2]), 1e-300)


def mode_of(e: np.ndarray) -> str:
    """The mode of a window of orbit parameters."""
    if len(e) == 0:
        return "undefined"
    half = len(e) // 2
    if half and abs(np.median(e[:half]) - np.median(e[half:])) > TRANSITION_DRIFT:
        return "transitional"
    m = float(np.median(e))
    return "logrolling" if m < LOGROLLING_MAX else "tumbling" if m > TUMBLING_MIN else "kayaking"


def mode_strip(t: np.ndarray, e: np.ndarray, window: float) -> list[dict]:
    """Consecutive windows of length `window` with their mode: [{"start", "end", "mode", "e"}]."""
    strip, start = [], t[0]
    while start < t[-1]:
        inside = (t >= start) & (t < start + window)
        if inside.any():
            strip.append({"start": float(start), "end": float(min(start + window, t[-1])),
                          "mode": mode_of(e[inside]), "e": float(np.median(e[inside]))})
        start += window
    return strip


def flow_gradient_angle(axis: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """phi = atan2(p2, p1) of headless axes, unwrapped modulo pi."""
    p = in_frame(axis, frames)
    return np.unwrap(2 * np.arctan2(p[:, 1], p[:, 0])) / 2


def half_orbits(t: np.ndarray, phi: np.ndarray, spin: np.ndarray, gamma: np.ndarray) -> list[dict]:
    """Each completed half orbit (phi advanced by pi from the first sample's phi): its start, its
    period estimate 2 x duration (Jeffery's period, by the orbit's symmetry), the extremes of the
    angular speed about the vorticity axis and the mean shear rate over it."""
    turned = np.abs(phi - phi[0])
    marks = [0]
    for k in range(1, int(turned[-1] // np.pi) + 1):
        marks.append(int(np.argmax(turned >= k * np.pi)))
    out = []
    for i, j in zip(marks[:-1], marks[1:]):
        s = np.abs(spin[i:j + 1])
        out.append({"start_s": float(t[i]), "period_s": float(2 * (t[j] - t[i])), "omega_min": float(s.min()),
                    "omega_max": float(s.max()), "shear_rate": float(np.mean(gamma[i:j + 1]))})
    return out


def jeffery_extremes(aspect_ratio: float, shear_rate: float) -> dict:
    """Jeffery's tumbling period and angular-speed extremes at a shear rate."""
    lam2 = aspect_ratio**2
    return {"period_s": 2 * math.pi / shear_rate * (aspect_ratio + 1 / aspect_ratio),
            "omega_min": shear_rate / (lam2 + 1), "omega_max": shear_rate * lam2 / (lam2 + 1)}


def running_mean(t: np.ndarray, values: np.ndarray, width: float) -> np.ndarray:
    """Centred running mean over `width` of time (rows of values (N, k)); edges use what exists."""
    c = np.vstack([np.zeros(values.shape[1]), np.cumsum(values, axis=0)])
    lo = np.searchsorted(t, t - width / 2)
    hi = np.searchsorted(t, t + width / 2, side="right")
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def focused(t: np.ndarray, section: np.ndarray, window: float, tolerance: float, half_sides) -> bool:
    """The stop: the mean of the last window within `tolerance` x half-side of the window before's
    (cross-section positions (N, 2), y and z)."""
    if len(t) < 4 or t[-1] - t[0] < 2 * window:
        return False
    last = t > t[-1] - window
    before = (t > t[-1] - 2 * window) & ~last
    if not before.any():
        return False
    drift = np.abs(section[last].mean(axis=0) - section[before].mean(axis=0))
    return bool(np.all(drift < tolerance * np.asarray(half_sides)))


def focusing(t: np.ndarray, centre: np.ndarray, window: float, band: float, half_sides) -> dict:
    """Focusing position, amplitude, time and length, and the lateral migration velocity."""
    section = centre[:, 1:3]
    last = t >= t[-1] - window
    position = section[last].mean(axis=0)
    amplitude = 0.5 * (section[last].max(axis=0) - section[last].min(axis=0))
    smooth = running_mean(t, section, window / 2)
    outside = np.any(np.abs(smooth - position) > band * np.asarray(half_sides), axis=1)
    inside_from = int(np.flatnonzero(outside)[-1]) + 1 if outside.any() else 0
    reached = inside_from < len(t) and t[-1] - t[min(inside_from, len(t) - 1)] >= window / 2
    lateral = np.gradient(smooth, t, axis=0)
    speed = np.hypot(lateral[:, 0], lateral[:, 1])
    out = {"position_m": position.tolist(), "amplitude_m": amplitude.tolist(), "reached": bool(reached),
           "lateral_velocity_m_s": lateral, "max_lateral_speed_m_s": float(speed.max()),
           "time_s": None, "length_m": None}
    if reached:
        out["time_s"] = float(t[inside_from] - t[0])
        out["length_m"] = float(centre[inside_from, 0] - centre[0, 0])
    return out


def analyse(series: dict, gradient: np.ndarray, aspect_ratio: float, window: float, band: float,
            half_sides) -> dict:
    """Every derived quantity of one trajectory. `series`: t, centre (N, 3), axis (N, 3), omega (N, 3)."""
    t, centre = np.asarray(series["t"], float), np.asarray(series["centre"], float)
    frames, gamma = shear_frames(gradient)
    omega = in_frame(np.asarray(series["omega"], float), frames)
    spin = -omega[:, 2]                 # about the vorticity axis -e3, positive in the fluid's sense
    out = {"focusing": focusing(t, centre, window, band, half_sides), "spin_about_vorticity_1_s": spin,
           "shear_rate_1_s": gamma}
    if aspect_ratio <= 1:
        out.update(final_mode="sphere", modes=[], half_orbits=[], orbit_parameter=None)
        out["spin_over_half_vorticity_final"] = float(np.median((spin / (0.5 * np.maximum(gamma, 1e-300)))
                                                                [t >= t[-1] - window]))
        return out
    defined = gamma > MIN_SHEAR * gamma.max()
    e = np.where(defined, orbit_parameter(np.asarray(series["axis"], float), frames, aspect_ratio), np.nan)
    phi = flow_gradient_angle(np.asarray(series["axis"], float), frames)
    good = ~np.isnan(e)
    last = good & (t >= t[-1] - window)
    orbits = half_orbits(t, phi, spin, gamma)
    out.update(orbit_parameter=e, phi=phi, modes=mode_strip(t[good], e[good], window), final_mode=mode_of(e[last]),
               final_orbit_parameter=float(np.median(e[last])) if last.any() else None, half_orbits=orbits)
    final = [o for o in orbits if o["start_s"] >= t[-1] - window] or orbits[-1:]
    if final:
        mean = {k: float(np.mean([o[k] for o in final])) for k in ("period_s", "omega_min", "omega_max", "shear_rate")}
        jeffery = jeffery_extremes(aspect_ratio, mean["shear_rate"])
        out["final_orbit"] = {**mean, "jeffery": jeffery,
                              "ratio": {k: mean[k] / jeffery[k] for k in ("period_s", "omega_min", "omega_max")}}
    return out


# --- the derived quantities as a report reads them -------------------------------------------
def _um(v) -> float | None:
    return None if v is None else v * 1e6


QUANTITIES = (
    ("focusing y [um]", lambda r: _um(r["focusing_position_m"][0])),
    ("focusing z [um]", lambda r: _um(r["focusing_position_m"][1])),
    ("oscillation y, z [um]", lambda r: f"{r['amplitude_m'][0] * 1e6:.3f}, {r['amplitude_m'][1] * 1e6:.3f}"),
    ("focusing time [us]", lambda r: _um(r["focusing_time_s"])),
    ("focusing length [um]", lambda r: _um(r["focusing_length_m"])),
    ("focused by the criterion", lambda r: "yes" if r["focused_by_criterion"] else "no"),
    ("max lateral speed [mm/s]", lambda r: r["max_lateral_speed_m_s"] * 1e3),
    ("final mode", lambda r: r["final_mode"]),
    ("final orbit parameter e", lambda r: r["final_orbit_parameter"]),
    ("period [us]", lambda r: _um(r["final_orbit"]["period_s"]) if r["final_orbit"] else None),
    ("period / Jeffery", lambda r: r["final_orbit"]["ratio"]["period_s"] if r["final_orbit"] else None),
    ("omega min / Jeffery", lambda r: r["final_orbit"]["ratio"]["omega_min"] if r["final_orbit"] else None),
    ("omega max / Jeffery", lambda r: r["final_orbit"]["ratio"]["omega_max"] if r["final_orbit"] else None),
    ("spin / half the vorticity (last window)", lambda r: r["spin_over_half_vorticity_final"]),
    ("simulated time [us]", lambda r: _um(r["simulated_time_s"])),
    ("smallest wall gap [um]", lambda r: _um(r["min_wall_gap_m"])),
)


def fmt(value) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def lift_line_rows(checks: dict) -> list[str]:
    """The report's rows of the lift-line check: per method label, its rows of Migration.lift_line_check."""
    rows = [report.row(["lift line check", "measured [mm/s]", "held lift / drag [mm/s]", "ratio"], "th")]
    for label, found in checks.items():
        rows += [report.row([f"{label} at {c['position']:+.2f}", f"{c['measured_m_s'] * 1e3:.3f}",
                             f"{c['predicted_m_s'] * 1e3:.3f} +- {c['predicted_error_m_s'] * 1e3:.3f}", fmt(c["ratio"])])
                 for c in found]
    return rows if any(checks.values()) else []


def summary_line(r: dict) -> str:
    y, z = (v * 1e6 for v in r["focusing_position_m"])
    tf = f"t_f = {r['focusing_time_s'] * 1e6:.1f} us, L_f = {r['focusing_length_m'] * 1e6:.1f} um" \
        if r["focusing_time_s"] is not None else "no focusing time (not focused)"
    orbit = ""
    if r["final_orbit"]:
        orbit = f", period {r['final_orbit']['period_s'] * 1e6:.1f} us ({r['final_orbit']['ratio']['period_s']:.3f} x Jeffery)"
    return (f"{'focused' if r['focused_by_criterion'] else 'not focused'} at (y, z) = ({y:.3f}, {z:.3f}) um, {tf}; "
            f"final mode {r['final_mode']}{orbit}")


# --- what a run writes: the table, the ParaView path, the figure -------------------------------
def read_csv(path: Path) -> dict | None:
    if not path.exists():
        return None
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {"t": data[:, 0], "centre": data[:, 1:4], "velocity": data[:, 4:7], "axis": data[:, 7:10],
            "omega": data[:, 10:13], "orbit_parameter": data[:, 16]}


def write_vtk(path: Path, table: np.ndarray) -> str:
    """The centre's path as a polyline with every column as point data (ParaView)."""
    import pyvista

    line = pyvista.lines_from_points(table[:, 1:4])
    for i, name in enumerate(CSV_COLUMNS):
        if name not in ("x_m", "y_m", "z_m"):
            line.point_data[name] = table[:, i]
    line.point_data["velocity"] = table[:, 4:7]
    line.point_data["axis"] = table[:, 7:10]
    line.save(str(path))
    return path.name


MODE_COLOURS = {"tumbling": "#fdd0a2", "kayaking": "#c6dbef", "logrolling": "#c7e9c0", "transitional": "#eeeeee"}


def plot(path: Path, scene, series: dict) -> None:
    """Section (y-z in the channel outline, release o and end x), y and z against time and against
    downstream distance, the orbit parameter with a mode strip, the spin about the local vorticity
    axis: one line per method (`series`: label -> (raw trajectory, derived or None))."""
    plt = report.pyplot()
    fig, ax = plt.subplots(2, 3, figsize=(14, 7.5))
    w, hgt = scene["channel.width"] * 1e6, scene["channel.height"] * 1e6
    ax[0, 0].plot([0, w, w, 0, 0], [0, 0, hgt, hgt, 0], "k-", lw=1.5)
    for k, (label, (raw, found)) in enumerate(series.items()):
        c = f"C{k}"
        t, centre = (np.asarray(raw["t"]) - raw["t"][0]) * 1e6, np.asarray(raw["centre"]) * 1e6
        ax[0, 0].plot(centre[:, 1], centre[:, 2], "-", color=c, label=label)
        ax[0, 0].plot(*centre[0, 1:3], "o", color=c, mfc="none")
        ax[0, 0].plot(*centre[-1, 1:3], "x", color=c, ms=8)
        for j, style in ((1, "-"), (2, "--")):          # from the centre, in half-sides (1 = wall)
            across = (centre[:, j] - (w, hgt)[j - 1] / 2) / ((w, hgt)[j - 1] / 2)
            ax[0, 1].plot(t, across, style, color=c, label=f"{label}: {'yz'[j - 1]}")
            ax[0, 2].plot(centre[:, 0] - centre[0, 0], across, style, color=c, label=f"{label}: {'yz'[j - 1]}")
        u, gradient = scene.flow_at(raw["centre"])
        frames, gamma = shear_frames(gradient)
        spin = -in_frame(np.asarray(raw["omega"]), frames)[:, 2]
        ax[1, 2].plot(t, spin / np.maximum(0.5 * gamma, 1e-300), "-", color=c, lw=1, label=label)
        speed = np.abs(np.asarray(raw["velocity"])[:, 0] / np.maximum(u, 1e-300))
        ax[1, 0].plot(t, speed, "-", color=c, lw=1, label=f"{label}: u_p / u_fluid")
        if scene.aspect_ratio <= 1:                     # a sphere has no orbit: its lateral velocity instead
            window = scene.focus_window / 8
            lateral = np.gradient(running_mean(np.asarray(raw["t"]), np.asarray(raw["centre"])[:, 1:3],
                                                          window), np.asarray(raw["t"]), axis=0)
            for j, style in ((0, "-"), (1, "--")):
                ax[1, 1].plot(t, lateral[:, j] * 1e3, style, color=c, lw=1, label=f"{label}: v{'yz'[j]}")
        else:
            e = orbit_parameter(np.asarray(raw["axis"]), frames, scene.aspect_ratio)
            ax[1, 1].plot(t, e, "-", color=c, lw=1, label=label)
            if found is not None and k == 0:
                for seg in found["modes"]:
                    ax[1, 1].axvspan((seg["start"] - raw["t"][0]) * 1e6, (seg["end"] - raw["t"][0]) * 1e6,
                                     color=MODE_COLOURS.get(seg["mode"], "white"), alpha=0.6, lw=0)
    ax[0, 0].set(xlim=(-0.05 * w, 1.05 * w), ylim=(-0.05 * hgt, 1.05 * hgt), aspect="equal",
                 xlabel="y [um]", ylabel="z [um]", title="cross-section (o release, x end)")
    ax[0, 1].set(xlabel="t [us]", ylabel="(y - W/2) / (W/2), (z - H/2) / (H/2)", title="position against time")
    ax[0, 2].set(xlabel="downstream distance [um]", ylabel="from the centre / half-side",
                 title="position against distance")
    ax[1, 0].set(xlabel="t [us]", ylabel="u_particle / u_fluid at the centre", title="streamwise slip")
    if scene.aspect_ratio <= 1:
        ax[1, 1].set(xlabel="t [us]", ylabel="lateral velocity [mm/s]",
                     title=f"lateral velocity (mean over {scene.focus_window / 8 * 1e6:.3g} us)")
    else:
        ax[1, 1].set(xlabel="t [us]", ylabel="e = C/(1+C)", ylim=(-0.05, 1.05),
                     title="orbit parameter (0 logrolling, 1 tumbling; band: mode)")
        for level in (LOGROLLING_MAX, TUMBLING_MIN):
            ax[1, 1].axhline(level, color="grey", lw=0.6, ls=":")
    ax[1, 2].set(xlabel="t [us]", ylabel="spin / (vorticity / 2)", title="spin about the local vorticity axis")
    for a in ax.flat:
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7)
    fig.suptitle(f"{scene.name}: Re = {scene.reynolds:.3g}, lambda = {scene.aspect_ratio:.3g}, "
                 f"2a/H = {2 * scene['particle.semi_axes'][0] / scene.short_side:.3g}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
