"""Rotation of a spheroid: period detection, omega(phi), and the judgement of a measured
rotation against Jeffery's orbit.

phi is the angle of the major axis from the flow direction x in the flow-gradient plane x-z
(core.orientation); in u = shear_rate z it decreases, and a half orbit is a turn of pi.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from core import analytic


def turn_time(t: np.ndarray, phi: np.ndarray, turn: float) -> float | None:
    """First time at which phi has decreased by `turn` from phi[0] (linear interpolation), or None."""
    target = phi[0] - turn
    below = np.nonzero(phi <= target)[0]
    if not len(below) or below[0] == 0:
        return None
    i = below[0]
    return float(t[i - 1] + (target - phi[i - 1]) * (t[i] - t[i - 1]) / (phi[i] - phi[i - 1]))


def period(t: np.ndarray, phi: np.ndarray, half_orbits: int, settle: float = 0.0) -> float | None:
    """Period from the time the axis takes to turn `half_orbits` x pi (by symmetry of the orbit,
    from any start), timed from when it has turned `settle` radians (a start-up left behind)."""
    start = t[0] if settle <= 0 else turn_time(t, phi, settle)
    done = turn_time(t, phi, settle + half_orbits * np.pi)
    return None if done is None or start is None else 2 * (done - start) / half_orbits


def rate_curve(phi: np.ndarray, rate: np.ndarray, bins: int = 36) -> tuple[np.ndarray, np.ndarray]:
    """Mean |dphi/dt| in bins of phi folded into [0, pi)."""
    folded = np.mod(phi, np.pi)
    edges = np.linspace(0, np.pi, bins + 1)
    index = np.clip(np.digitize(folded, edges) - 1, 0, bins - 1)
    centres = (edges[:-1] + edges[1:]) / 2
    means = np.array([np.abs(rate[index == k]).mean() if np.any(index == k) else np.nan for k in range(bins)])
    return centres, means


def _cosine_series(phi: np.ndarray, rate: np.ndarray, terms: int) -> np.ndarray:
    """Least-squares coefficients of |rate| = sum_k a_k cos(2 k phi), k < terms."""
    basis = np.column_stack([np.cos(2 * k * phi) for k in range(terms)])
    return np.linalg.lstsq(basis, np.abs(rate), rcond=None)[0]


def period_from_rates(phi: np.ndarray, rate: np.ndarray, harmonics: int = 3) -> float:
    """Period of a turn from |dphi/dt| at orientations in [0, pi/2] (the orbit's symmetry gives
    the rest): a cosine series in 2 phi through the rates, then T = 4 int_0^pi/2 dphi / |rate|.
    Jeffery's rate is exactly a0 + a1 cos 2 phi; the higher terms take up the confinement."""
    terms = min(harmonics, len(phi))
    coefficients = _cosine_series(phi, rate, terms)
    fine = np.linspace(0, np.pi / 2, 2001)
    fitted = np.column_stack([np.cos(2 * k * fine) for k in range(terms)]) @ coefficients
    return float(4 * np.trapezoid(1 / fitted, fine))


def aspect_ratio_from_rates(phi: np.ndarray, rate: np.ndarray) -> float:
    """The lambda whose Jeffery rate curve has the measured fastest-to-slowest ratio: from a fit
    |rate| = a0 + a1 cos 2 phi, lambda^2 = (a0 - a1) / (a0 + a1). Independent of the period (the
    curve's shape, not its integral); NaN without a fit."""
    good = np.isfinite(rate)
    if good.sum() < 3:
        return float("nan")
    a0, a1 = _cosine_series(phi[good], rate[good], 2)
    ratio = (a0 - a1) / (a0 + a1)
    return float(np.sqrt(ratio)) if ratio > 0 else float("nan")


def _against_jeffery(scene, measured: float | None, phi: np.ndarray, rate: np.ndarray) -> tuple[dict, dict]:
    gamma, lam = scene["flow.shear_rate"], scene.aspect_ratio
    reference = np.abs(analytic.jeffery_rate(phi, lam, gamma))
    good = np.isfinite(rate)
    errors = {"period": measured / scene.jeffery_period - 1 if measured else float("nan"),
              "rate_l2": float(np.sqrt(np.mean((np.abs(rate[good]) - reference[good]) ** 2)
                                       / np.mean(reference[good] ** 2)))}
    diagnostics = {"period_s": measured, "jeffery_period_s": scene.jeffery_period, "aspect_ratio_nominal": lam,
                   "aspect_ratio_from_period": analytic.jeffery_aspect_ratio(measured, gamma) if measured else None,
                   "aspect_ratio_from_rates": aspect_ratio_from_rates(phi, rate),
                   "particle_reynolds": scene.reynolds,
                   "confinement": scene.confinement}
    return errors, diagnostics


def judge(scene, rotation: dict, run_dir: Path, label: str) -> tuple[dict, dict, dict]:
    """A measured rotation against Jeffery; writes rotation.csv and rotation.png. Returns the
    errors, the diagnostics and the curve {"phi", "rate"} (|dphi/dt| at phi in [0, pi)).

    `rotation` is a time series (SPH, overset: t, phi, rate, and optionally the turn `settle` to
    leave behind before timing) or a table of torque-free rates at
    fixed orientations (quasi-static OpenFOAM: phi, rate); `label` names the method in the plot."""
    phi, rate = rotation["phi"], rotation["rate"]
    if "t" in rotation:
        t = rotation["t"]
        measured = period(t, phi, scene["run.half_orbits"], rotation.get("settle", 0.0))
        centres, curve = rate_curve(phi, rate)
        errors, diagnostics = _against_jeffery(scene, measured, centres, curve)
        diagnostics["turned_rad"] = float(phi[0] - phi[-1])
        columns, table = ["time_s", "phi_rad", "dphi_dt_1_s"], zip(t, phi, rate)
    else:
        measured = period_from_rates(phi, rate)
        # the orbit's symmetry, omega(phi) = omega(pi - phi), completes the curve over [0, pi)
        keep = phi < np.pi / 2 - 1e-9
        t, centres = None, np.r_[phi, np.pi - phi[keep][::-1]]
        curve = np.abs(np.r_[rate, rate[keep][::-1]])
        errors, diagnostics = _against_jeffery(scene, measured, phi, rate)
        columns, table = ["phi_rad", "dphi_dt_1_s"], zip(phi, rate)
    with open(run_dir / "rotation.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        writer.writerows(table)
    _plot(run_dir / "rotation.png", scene, t, phi, centres, curve, measured, label)
    return errors, diagnostics, {"phi": centres, "rate": curve, "period_s": measured, "free": t is not None}


def _plot(path: Path, scene, t, phi, centres, curve, measured, label: str) -> None:
    """phi(t) against Jeffery (time series only) and |dphi/dt|(phi) against Jeffery."""
    from comparison.report import pyplot

    plt = pyplot()
    gamma, lam = scene["flow.shear_rate"], scene.aspect_ratio
    fig, axes = plt.subplots(1, 2 if t is not None else 1, figsize=(10 if t is not None else 5.5, 3.8),
                             squeeze=False)
    axes = axes[0]
    title = f"period {measured * 1e6:.1f} us" if measured else "period not reached"
    if t is not None:
        # Jeffery's phi(t) from phi = 0: tan(phi) = -tan(gamma t / (lambda + 1/lambda)) / lambda
        tj = np.linspace(0, t[-1] - t[0], 400)
        phase = gamma * tj / (lam + 1 / lam)
        axes[0].plot(tj * 1e6, -np.unwrap(2 * np.arctan2(np.sin(phase), lam * np.cos(phase))) / 2, "k-",
                     label="Jeffery")
        axes[0].plot((t - t[0]) * 1e6, phi - phi[0], "o", ms=2.5, mfc="none", label=label)
        axes[0].set_xlabel("t [us]")
        axes[0].set_ylabel("phi - phi0 [rad]")
    fine = np.linspace(0, np.pi, 200)
    axes[-1].plot(np.degrees(fine), np.abs(analytic.jeffery_rate(fine, lam, gamma)) / gamma, "k-", label="Jeffery")
    axes[-1].plot(np.degrees(centres), curve / gamma, "o", ms=3.5, mfc="none", label=label)
    axes[-1].set_xlabel("phi mod 180 [deg]")
    axes[-1].set_ylabel("|dphi/dt| / shear rate")
    axes[0].set_title(f"{title}; Jeffery {scene.jeffery_period * 1e6:.1f} us", fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"{scene.name}: lambda = {lam:g}, 2a/H = {scene.confinement:.3g}, "
                 f"Re_p = {scene.reynolds:.3g}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
