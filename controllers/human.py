"""A human arm holding a haptic master: a spring-damper towards an intended position.

Index: `intent_sine`, `intent_waypoints`, `multisine_design`, `intent_multisine`, `HumanArm`.

The operator is modelled as an impedance: F_h = K_h (x_i(t) - x_m) - D_h v_m,
pulling the master towards the intended position x_i(t). The papers give no
arm model; K_h = 200 N/m and D_h = 8 N.s/m are the project's defaults (a
relaxed grasp; arm stiffnesses of a few hundred N/m are typical). The intent
is a sine per axis, a piecewise-linear list of waypoints, or a band-limited
random motion (`multisine_design`): per axis a sum of sines with random
frequencies in a band and random phases from a seed, amplitudes falling as
1/f (every component has the same speed amplitude), faded in so that the hand
starts at rest.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from cosim.controller import Controller, Param, Port


def intent_sine(
    t: float, *, center: np.ndarray, amplitude: np.ndarray, frequency: np.ndarray, phase: np.ndarray
) -> np.ndarray:
    """Intended position center + amplitude sin(2 pi f t + phase), per axis.

    Parameters
    ----------
    t : float
        Time, s.
    center, amplitude : numpy.ndarray, shape (n,)
        Centre and amplitude, m.
    frequency : numpy.ndarray, shape (n,)
        Frequency, Hz.
    phase : numpy.ndarray, shape (n,)
        Phase, rad.

    Returns
    -------
    numpy.ndarray, shape (n,)
        x_i(t), m.
    """
    return center + amplitude * np.sin(2.0 * np.pi * frequency * t + phase)


def intent_waypoints(t: float, *, times: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Intended position interpolated linearly between waypoints, per axis.

    Parameters
    ----------
    t : float
        Time, s.
    times : numpy.ndarray, shape (k,)
        Waypoint times, s, strictly increasing.
    points : numpy.ndarray, shape (k, n)
        Waypoint positions, m. Before the first and after the last time the
        first and last waypoints hold.

    Returns
    -------
    numpy.ndarray, shape (n,)
        x_i(t), m.
    """
    return np.array([np.interp(t, times, points[:, j]) for j in range(points.shape[1])])


def multisine_design(
    *, n: int, rms: np.ndarray, band: tuple[float, float], components: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frequencies, phases and amplitudes of a band-limited random motion, per axis.

    Parameters
    ----------
    n : int
        Number of axes.
    rms : numpy.ndarray, shape (n,)
        RMS position of each axis (without the fade-in), m.
    band : (float, float)
        Lowest and highest frequency, Hz (0 < f_lo <= f_hi).
    components : int
        Sines per axis (1 to 1000).
    seed : int
        Seed of the frequencies and phases (numpy's default generator).

    Returns
    -------
    omega, phase, amplitude : numpy.ndarray, shape (n, components)
        rad/s, rad and m: frequencies drawn log-uniformly in the band, phases
        uniformly in [0, 2 pi), amplitudes proportional to 1/omega (a flat
        speed spectrum) scaled so that sqrt(sum(a^2) / 2) = rms per axis.

    Notes
    -----
    The papers give no hand motion but a plot (seed 001 Fig. 6); this is the
    project's stand-in for a surgeon's voluntary motion: band-limited, all
    axes, not periodic over a run.
    """
    f_lo, f_hi = (float(b) for b in band)
    if not 0.0 < f_lo <= f_hi or not math.isfinite(f_hi):
        raise ValueError(f"HumanArm: band {list(band)} Hz; expected 0 < f_lo <= f_hi, finite")
    if not 1 <= components <= 1000:
        raise ValueError(f"HumanArm: components = {components}; expected an integer from 1 to 1000")
    rng = np.random.default_rng(int(seed))
    freq = np.sort(np.exp(rng.uniform(math.log(f_lo), math.log(f_hi), size=(n, components))), axis=1)
    phase = rng.uniform(0.0, 2.0 * math.pi, size=(n, components))
    omega = 2.0 * math.pi * freq
    # 1/omega relative to the lowest frequency's: in (0, 1], so the sum of squares neither
    # overflows nor underflows whatever the band (1/omega squared overflowed for a band of 1e-300 Hz)
    shape = omega[:, :1] / omega
    amplitude = shape * (np.asarray(rms, dtype=float) / np.sqrt(0.5 * np.sum(shape**2, axis=1)))[:, None]
    return omega, phase, amplitude


def intent_multisine(
    t: float, *, center: np.ndarray, omega: np.ndarray, phase: np.ndarray, amplitude: np.ndarray, fade_in: float
) -> tuple[np.ndarray, np.ndarray]:
    """Intended position and velocity of the band-limited motion at time t.

    Parameters
    ----------
    t : float
        Time, s.
    center : numpy.ndarray, shape (n,)
        Start and mean position, m.
    omega, phase, amplitude : numpy.ndarray, shape (n, k)
        From `multisine_design`.
    fade_in : float
        Duration of the raised-cosine fade-in w(t) = (1 - cos(pi t / T)) / 2, s (0: none).

    Returns
    -------
    x_i, v_i : numpy.ndarray, shape (n,)
        center + w(t) s(t) and its derivative, with
        s(t) = sum_j a_j (sin(omega_j t + phase_j) - sin(phase_j)), so x_i(0) = center.
    """
    arg = omega * t + phase
    s = np.sum(amplitude * (np.sin(arg) - np.sin(phase)), axis=1)
    ds = np.sum(amplitude * omega * np.cos(arg), axis=1)
    if fade_in > 0.0 and t < fade_in:
        w = 0.5 * (1.0 - math.cos(math.pi * t / fade_in))
        dw = 0.5 * math.pi / fade_in * math.sin(math.pi * t / fade_in)
        return center + w * s, dw * s + w * ds
    return center + s, ds


def _axes(name: str, value: Any, n: int) -> np.ndarray:
    """A scalar or n values as an array of shape (n,)."""
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        return np.full(n, float(arr[0]))
    if arr.size != n:
        raise ValueError(f"HumanArm: {name} has {arr.size} values; expected 1 or n = {n}")
    return arr


def _waypoints(value: Sequence[Sequence[float]], n: int) -> tuple[np.ndarray, np.ndarray]:
    rows = np.asarray(value, dtype=float)
    if rows.ndim != 2 or rows.shape[1] != n + 1 or rows.shape[0] < 1:
        raise ValueError(
            f"HumanArm: waypoints has shape {rows.shape}; expected rows [t, x_1 .. x_n] with n = {n}"
        )
    times = rows[:, 0]
    if np.any(np.diff(times) <= 0.0):
        raise ValueError(f"HumanArm: waypoint times {times.tolist()} s must be strictly increasing")
    return times, rows[:, 1:]


class HumanArm(Controller):
    """Human arm impedance F_h = K_h (x_i(t) - x_m) - D_h v_m.

    Ports
    -----
    inputs: x_m (n, m), v_m (n, m/s): master position and velocity.
    outputs: F (n, N): force the hand applies to the master; x_i (n, m): intent.

    Notes
    -----
    With ``waypoints`` set (rows [t, x_1 .. x_n], s and m) the intent is
    interpolated linearly between them and the sine parameters are ignored.
    With ``multisine_rms`` > 0 on some axis the intent is `intent_multisine`
    about ``center`` (the sine and waypoint parameters are ignored) and the
    arm damps the velocity relative to the intent's: F_h = K_h (x_i - x_m) +
    D_h (v_i - v_m), as a hand moving with its intent does.
    The arm model is the project's, not a paper's (the papers only say a
    human holds the master, seed 000 Sec. 1 and seed 001 Fig. 3).
    """

    parameters = (
        Param("K_h", 200.0, "N/m", "arm stiffness", at_least=0),
        Param("D_h", 8.0, "N.s/m", "arm damping", at_least=0),
        Param("n", 1, "", "number of axes", integer=True, at_least=1, at_most=100),
        Param("center", 0.0, "m", "centre of the sine intent (scalar or n values)"),
        Param("amplitude", 0.0, "m", "amplitude of the sine intent (scalar or n values)"),
        Param("frequency", 0.0, "Hz", "frequency of the sine intent (scalar or n values)", at_least=0),
        Param("phase", 0.0, "rad", "phase of the sine intent (scalar or n values)"),
        Param("waypoints", (), "s, m", "rows [t, x_1 .. x_n]; if given, replaces the sine"),
        Param("multisine_rms", 0.0, "m", "RMS position of the band-limited intent (scalar or n values); "
                                        "> 0 replaces the sine and the waypoints", at_least=0),
        Param("band", (0.2, 1.0), "Hz", "frequency band of the band-limited intent [f_lo, f_hi]", above=0),
        Param("components", 6, "", "sines per axis of the band-limited intent", integer=True, at_least=1,
              at_most=1000),
        Param("seed", 1, "", "seed of the band-limited intent's frequencies and phases", integer=True, at_least=0),
        Param("fade_in", 1.0, "s", "raised-cosine fade-in of the band-limited intent", at_least=0),
    )

    def reset(self, params: Mapping[str, Any], *, dt: float) -> None:
        p = self.merged_params(params)
        n = int(p["n"])
        self.n, self.K_h, self.D_h = n, float(p["K_h"]), float(p["D_h"])
        rms = _axes("multisine_rms", p["multisine_rms"], n)
        self._multisine = None
        if np.any(rms > 0.0):
            fade_in = float(p["fade_in"])
            omega, phase, amplitude = multisine_design(n=n, rms=rms, band=tuple(p["band"]),
                                                       components=int(p["components"]), seed=int(p["seed"]))
            ms = dict(center=_axes("center", p["center"], n), omega=omega, phase=phase, amplitude=amplitude,
                      fade_in=fade_in)
            self._multisine = lambda t: intent_multisine(t, **ms)
            self._intent = lambda t: intent_multisine(t, **ms)[0]
            self._sine = None
            # the step's form of intent_multisine, per axis in plain floats: (omega, phase, sin(phase),
            # amplitude, amplitude omega) of each sine, the sums in np.sum's order (first to last)
            self._ms_axes = [list(zip(omega[i].tolist(), phase[i].tolist(), np.sin(phase[i]).tolist(),
                                      amplitude[i].tolist(), (amplitude[i] * omega[i]).tolist()))
                             for i in range(n)]
            self._ms_center, self._fade_in = ms["center"].tolist(), fade_in
        elif len(p["waypoints"]) > 0:
            times, points = _waypoints(p["waypoints"], n)
            self._intent = lambda t: intent_waypoints(t, times=times, points=points)
            self._sine = None
        else:
            sine = {k: _axes(k, p[k], n) for k in ("center", "amplitude", "frequency", "phase")}
            self._intent = lambda t: intent_sine(t, **sine)
            # the step's form of intent_sine: 2 pi f once, then the same operations in place
            self._sine = (2.0 * np.pi * sine["frequency"], sine["phase"], sine["amplitude"], sine["center"])
            self._sine_1 = tuple(float(v[0]) for v in self._sine)
        self._F, self._x_i = np.zeros(n), np.zeros(n)
        self._out = {"F": self._F, "x_i": self._x_i}
        self.inputs = (Port("x_m", n, "m"), Port("v_m", n, "m/s"))
        self.outputs = (Port("F", n, "N"), Port("x_i", n, "m"))

    def step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """F_h = K_h (x_i(t) - x_m) - D_h v_m, in place (the output arrays are reused)."""
        if self.n == 1 and self._sine is not None:  # plain floats
            w, phase, amplitude, center = self._sine_1
            x_i = center + amplitude * math.sin(w * t + phase)
            return {"F": self.K_h * (x_i - inputs["x_m"]) - self.D_h * inputs["v_m"], "x_i": x_i}
        if self._multisine is not None:
            return self._multisine_step(t, inputs)
        x_i, F = self._x_i, self._F
        if self._sine is None:
            x_i[:] = self._intent(t)
        else:  # center + amplitude sin(2 pi f t + phase), as intent_sine
            w, phase, amplitude, center = self._sine
            np.multiply(w, t, out=x_i)
            x_i += phase
            np.sin(x_i, out=x_i)
            x_i *= amplitude
            x_i += center
        np.subtract(x_i, inputs["x_m"], out=F)
        F *= self.K_h
        F -= self.D_h * np.asarray(inputs["v_m"], dtype=float)
        if self.n == 1:
            return {"F": float(F[0]), "x_i": float(x_i[0])}
        return self._out

    def _multisine_step(self, t: float, inputs: Mapping[str, Any]) -> dict[str, Any]:
        """F_h = K_h (x_i - x_m) + D_h (v_i - v_m) with `intent_multisine`'s x_i, v_i, in plain floats.

        The operations of `intent_multisine` and the straightforward step in their order
        (tests/reference_controllers.py `RefHumanArm`), math.sin/cos for numpy's.
        """
        n, sin, cos = self.n, math.sin, math.cos
        x_m, v_m = inputs["x_m"], inputs["v_m"]
        x_m = [x_m] * n if isinstance(x_m, float) else np.asarray(x_m, dtype=float).reshape(-1).tolist()
        v_m = [v_m] * n if isinstance(v_m, float) else np.asarray(v_m, dtype=float).reshape(-1).tolist()
        T = self._fade_in
        fading = T > 0.0 and t < T
        if fading:
            w = 0.5 * (1.0 - math.cos(math.pi * t / T))
            dw = 0.5 * math.pi / T * math.sin(math.pi * t / T)
        F, X = [], []
        K_h, D_h = self.K_h, self.D_h
        for sines, center, xm, vm in zip(self._ms_axes, self._ms_center, x_m, v_m):
            s = ds = 0.0
            for omega, phase, sin_phase, amplitude, a_omega in sines:
                arg = omega * t + phase
                s += amplitude * (sin(arg) - sin_phase)
                ds += a_omega * cos(arg)
            if fading:
                x, v = center + w * s, dw * s + w * ds
            else:
                x, v = center + s, ds
            F.append(K_h * (x - xm) + D_h * (v - vm))
            X.append(x)
        if n == 1:
            return {"F": F[0], "x_i": X[0]}
        self._F[:], self._x_i[:] = F, X
        return self._out
