"""The quasi-steady motion of a free particle from a lift map: interpolation and integration.

A map holds, at cross-section points, the held, force- and torque-free particle's lateral force
F_L, lateral resistance R, streamwise velocity U_p and spin (foam_cases/liftmap.py solves them).
The particle moves along the flow at U_p and across it at R^-1 F_L, the motion integrated (RK45)
from its release. Two kinds of map:

- LiftMap: a fixed orientation (a sphere, a prolate logrolling on its line), along a symmetry line
  or over a quadrant, mirrored by the duct's symmetry planes (the lift and the spin odd, U_p and
  R's diagonal even) and interpolated by cubic splines (a line: scipy's CubicSpline; the section:
  its RegularGridInterpolator, cubic).
- OrbitLine: a prolate tumbling in its line's flow-gradient plane (the axis at phi from x towards
  the line, turning about the line's vorticity axis). At each point the map holds N orientations
  equally spaced over a half turn; each field is a trigonometric interpolant in phi (its Fourier
  coefficients from the N samples; Jeffery's rate has one harmonic), the coefficients cubic
  splines along the line, mirrored as v(-q, -phi) = +-v(q, phi). The orientation is integrated with
  the position (dphi/dt from the spin), so the trajectory carries the orbit: the time average over
  it weighs each orientation by its dwell time, which orbit_average states per point.

Never extrapolated: a trajectory that reaches the map's edge ends there, said.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline, RegularGridInterpolator

FOCUS_CHECKS = 200                  # the focusing criterion is tried at about this many sample counts
DENSE = 64                          # orbit averages: this many interpolated orientations per held one


def mirrored_spline(x, values, sign):
    """Cubic spline through values (M, ...) at x >= 0 (M,) ascending from 0, and their mirror
    images sign * values at -x."""
    v = np.asarray(values, float)
    return CubicSpline(np.concatenate([-x[:0:-1], x]), np.concatenate([sign * v[:0:-1], v]))


class LiftMap:
    """The mesh's held-particle results at map points, mirrored and interpolated over the section.

    `q` are the points' lateral offsets from the centre (M, n) along the map's axes; `force` the
    lateral forces (M, n), `resistance` (M, n, n), `u_p` (M,), `omega` (M, 3)."""

    def __init__(self, axes: list[int], q, force, resistance, u_p, omega):
        self.axes = axes
        q, force, resistance = np.asarray(q, float), np.asarray(force, float), np.asarray(resistance, float)
        u_p, omega = np.asarray(u_p, float), np.asarray(omega, float)
        self.reach = np.abs(q).max(axis=0)
        if len(axes) == 1:
            order = np.argsort(np.abs(q[:, 0]))
            s = np.sign(q[order[-1], 0]) or 1.0                  # the side the points lie on
            # parities under the mirror across the centre plane: the lift odd, R and U_p even; the spin
            # (a pseudovector) odd but for its component along the line
            parity = -np.ones(3)
            parity[axes[0]] = 1.0
            x = np.abs(q[order, 0])

            def spline(values, sign, to_plus=1.0):
                return mirrored_spline(x, np.asarray(values)[order] * to_plus, sign)
            self._f = spline(force[:, 0], -1.0, s)
            self._r = spline(resistance[:, 0, 0], 1.0)
            self._u = spline(u_p, 1.0)
            self._w = [spline(omega[:, k], parity[k], s if parity[k] < 0 else 1.0) for k in range(3)]
        else:
            self._build_section(q, force, resistance, u_p, omega)

    def _build_section(self, q, force, resistance, u_p, omega):
        """Mirror the quadrant's grid into the section: per field, its parity under y -> -y and z -> -z."""
        ys, zs = np.unique(np.abs(q[:, 0])), np.unique(np.abs(q[:, 1]))
        sy, sz = np.sign(q[np.argmax(np.abs(q[:, 0])), 0]) or 1.0, np.sign(q[np.argmax(np.abs(q[:, 1])), 1]) or 1.0
        index = {(round(abs(a) / ys.max(), 9), round(abs(b) / zs.max(), 9)): i for i, (a, b) in enumerate(q)}
        full_y, full_z = np.concatenate([-ys[:0:-1], ys]), np.concatenate([-zs[:0:-1], zs])

        def grid(values, parity_y, parity_z):
            """values per point, taken to the + quadrant, mirrored with the parities (+-1)."""
            out = np.empty((len(full_y), len(full_z)) + values.shape[1:])
            for i, y in enumerate(full_y):
                for j, z in enumerate(full_z):
                    v = values[index[(round(abs(y) / ys.max(), 9), round(abs(z) / zs.max(), 9))]]
                    out[i, j] = v * (parity_y if y < 0 else 1) * (parity_z if z < 0 else 1)
            # scaled to order one: the cubic fit's iterative solver has an absolute tolerance
            scale = float(np.max(np.abs(out))) or 1.0
            fit = RegularGridInterpolator((full_y / ys.max(), full_z / zs.max()), out / scale, method="cubic")
            return lambda p: scale * fit([p[0] / ys.max(), p[1] / zs.max()])[0]

        # to the + quadrant: a field odd in y changes sign with sy, one odd in z with sz
        plus = {"fy": force[:, 0] * sy, "fz": force[:, 1] * sz, "ryy": resistance[:, 0, 0], "rzz": resistance[:, 1, 1],
                "ryz": 0.5 * (resistance[:, 0, 1] + resistance[:, 1, 0]) * sy * sz, "u": u_p, "wx": omega[:, 0] * sy * sz,
                "wy": omega[:, 1] * sz, "wz": omega[:, 2] * sy}
        parity = {"fy": (-1, 1), "fz": (1, -1), "ryy": (1, 1), "rzz": (1, 1), "ryz": (-1, -1), "u": (1, 1),
                  "wx": (-1, -1), "wy": (1, -1), "wz": (-1, 1)}
        self._grid = {k: grid(v, *parity[k]) for k, v in plus.items()}

    def inside(self, p) -> bool:
        return bool(np.all(np.abs(p) <= self.reach * (1 + 1e-9)))

    def at(self, p) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """Lateral force (n,), resistance (n, n), U_p, omega (3,) at offsets p (n,) from the centre."""
        p = np.asarray(p, float)
        if len(self.axes) == 1:
            return (np.array([float(self._f(p[0]))]), np.array([[float(self._r(p[0]))]]), float(self._u(p[0])),
                    np.array([float(w(p[0])) for w in self._w]))
        g = {k: float(f(p)) for k, f in self._grid.items()}
        return (np.array([g["fy"], g["fz"]]), np.array([[g["ryy"], g["ryz"]], [g["ryz"], g["rzz"]]]), g["u"],
                np.array([g["wx"], g["wy"], g["wz"]]))

    def motion(self, p, phi) -> tuple[float, np.ndarray, float, np.ndarray]:
        """U_p, the lateral velocity (n,), dphi/dt (none: the orientation is fixed) and omega (3,)."""
        force, resistance, u_p, omega = self.at(p)
        return u_p, np.linalg.solve(resistance, force), 0.0, omega


class OrbitLine:
    """A prolate tumbling on a symmetry line: held results at points q (M,) along the line's axis
    `line` (1 = y, 2 = z) and orientations phi_j = j pi / N (N,) of the major axis, at angle phi
    from x towards the line's axis, turning about `spin` (the line's vorticity axis). force,
    resistance, u_p and the spin component `rate` are (M, N): the lateral force along the line,
    its resistance, the streamwise velocity and omega along `spin`."""

    def __init__(self, line: int, spin: int, q, phi, force, resistance, u_p, rate):
        self.axes, self.spin = [line], spin
        # dphi/dt = sign omega_spin: the axis (cos phi, sin phi) in the (x, line) plane turned by omega
        self.turn_sign = float(np.cross(np.eye(3)[spin], np.eye(3)[0])[line])
        q = np.asarray(q, float).reshape(-1)
        self.reach = np.array([np.abs(q).max()])
        self.n_phi = len(phi)
        if not np.allclose(phi, np.arange(self.n_phi) * np.pi / self.n_phi):
            raise ValueError("OrbitLine needs orientations j pi / N from 0")
        order = np.argsort(np.abs(q))
        side = np.sign(q[order[-1]]) or 1.0
        x = np.abs(q[order])
        mirror = (-np.arange(self.n_phi)) % self.n_phi            # phi_j -> -phi_j on the samples

        def fit(values, parity):
            """Splines of the Fourier coefficients along |q|: v(-q, -phi) = parity v(q, phi) makes
            c_k(-q) = parity conj(c_k(q)); points on the - side are taken to + first."""
            v = np.asarray(values, float)[order]
            if side < 0:
                v = parity * v[:, mirror]
            c = np.fft.rfft(v, axis=1) / self.n_phi
            return mirrored_spline(x, c.real, parity), mirrored_spline(x, c.imag, -parity)
        self._fits = [fit(force, -1.0), fit(resistance, 1.0), fit(u_p, 1.0), fit(rate, -1.0)]
        k = np.arange(self.n_phi // 2 + 1)
        self._k = 2 * k
        self._weight = np.where((k == 0) | (2 * k == self.n_phi), 1.0, 2.0)

    def _values(self, q: float, phi: float) -> np.ndarray:
        out = []
        for real, imag in self._fits:
            c = real(q) + 1j * imag(q)
            out.append(float(np.sum(self._weight * (c * np.exp(1j * self._k * phi)).real)))
        return np.array(out)

    def inside(self, p) -> bool:
        return bool(np.all(np.abs(p) <= self.reach * (1 + 1e-9)))

    def at(self, p, phi) -> tuple[float, float, float, float]:
        """Lateral force, resistance, U_p and the spin at offset p (1,) and orientation phi."""
        force, resistance, u_p, rate = self._values(float(np.asarray(p).reshape(-1)[0]), phi)
        return force, resistance, u_p, rate

    def motion(self, p, phi) -> tuple[float, np.ndarray, float, np.ndarray]:
        force, resistance, u_p, rate = self.at(p, phi)
        omega = np.zeros(3)
        omega[self.spin] = rate
        return u_p, np.array([force / resistance]), self.turn_sign * rate, omega


def orbit_average(values, rate) -> tuple[float, float] | None:
    """The time average over a half turn of a quantity sampled at phi_j = j pi / N (values (N,)),
    each orientation weighted by its dwell time 1 / |dphi/dt| (rate (N,), trigonometric
    interpolants of both); and the half-turn time. None when the rate vanishes on the way (the
    particle would stop turning)."""
    n = len(values)
    dense = DENSE * n

    def interpolate(v):
        c = np.fft.rfft(np.asarray(v, float))
        if n % 2 == 0:
            c[-1] /= 2                   # the Nyquist term split between +-k, as the interpolant has it
        return np.fft.irfft(c, dense) * dense / n
    omega, v = interpolate(rate), interpolate(values)
    if np.min(omega) * np.max(omega) <= 0:
        return None
    dwell = 1 / np.abs(omega)
    return float(np.sum(v * dwell) / np.sum(dwell)), float(np.sum(dwell) * np.pi / dense)


def trajectory(field, start, t_end: float, dt: float, focused, axis) -> tuple[dict, str]:
    """The particle carried from `start` (3,) [m, offsets from the section's centre in y, z] with
    its major axis `axis`, sampled every dt until focused(t, centre) holds, t_end, or it leaves the
    map; (raw trajectory, why it ended). A LiftMap keeps the axis; an OrbitLine turns it in its
    plane."""
    start, axis = np.asarray(start, float), np.asarray(axis, float)
    axes = field.axes
    tumbling = isinstance(field, OrbitLine)
    phi0 = float(np.arctan2(axis[axes[0]], axis[0])) if tumbling else 0.0

    def rate(_, state):
        u_p, lateral, turn, _ = field.motion(state[1:-1], state[-1])
        return [u_p, *lateral, turn]

    def leaves(_, state):
        return float(np.min(field.reach * (1 + 1e-9) - np.abs(state[1:-1])))
    leaves.terminal = True

    times = np.arange(0.0, t_end + 0.5 * dt, dt)
    times = times[times <= t_end]
    solution = solve_ivp(rate, (0.0, t_end), [start[0], *start[axes], phi0], t_eval=times, events=leaves,
                         rtol=1e-8, atol=[1e-6 * float(np.max(field.reach))] * (1 + len(axes)) + [1e-8],
                         max_step=100 * dt)
    t, states = solution.t, solution.y.T
    centre = np.tile(start, (len(t), 1))
    centre[:, 0] = states[:, 0]
    centre[:, axes] = states[:, 1:-1]
    why = "left the map" if solution.status == 1 else "run.end_time"
    stride = max(1, len(t) // FOCUS_CHECKS)
    for n in range(stride, len(t) + 1, stride):
        if focused(t[:n], centre[:n]):
            t, centre, why = t[:n], centre[:n], "focused"
            break
    phi = states[:len(t), -1]
    velocity, omega = np.zeros((len(t), 3)), np.zeros((len(t), 3))
    for i, (c, angle) in enumerate(zip(centre, phi)):
        velocity[i, 0], velocity[i, axes], _, omega[i] = field.motion(c[axes], angle)
    if tumbling:
        orientation = np.zeros((len(t), 3))
        orientation[:, 0], orientation[:, axes[0]] = np.cos(phi), np.sin(phi)
    else:
        orientation = np.tile(axis, (len(t), 1))
    return {"t": t, "centre": centre, "velocity": velocity, "axis": orientation, "omega": omega}, why
