"""The linear error dynamics behind the paper's eq. (9)-(12).

With exact model cancellation, each joint's error ``e = q_d - q`` obeys

    e'' + k_d e' + k_p e + k_i int(e) = -delta,     delta = (M^-1 d)_j,

so, from ``delta`` to ``e``,

    E(s) / Delta(s) = -s / (s^3 + k_d s^2 + k_p s + k_i).

The paper's eq. (11) writes ``+s / (...)`` for ``q - q_d``: the same function
with the other sign of the error (the paper flips between eq. 8 and eq. 9,
and eq. 9 prints a third derivative beside an integral; the consistent form
is the one above). With ``k_i = 0`` (PD, eq. 13) the ``s`` cancels and a
constant ``delta`` leaves ``e(inf) = -delta / k_p``; with ``k_i > 0`` the final
value is zero (eq. 12), provided the loop is stable: by Routh-Hurwitz iff
``k_d, k_p, k_i > 0`` and ``k_d k_p > k_i`` (the paper's "Horowitz").

A momentum observer of gain ``k_o`` whose estimate the controller cancels
(:class:`lapgrasp.controllers.ComputedTorqueObserver`) leaves ``delta - rho``
with ``rho' = k_o (delta - rho)``, so

    E(s) / Delta(s) = -s / ((s^2 + k_d s + k_p) (s + k_o)):

the same zero at ``s = 0`` as integral action (zero final value), with the
poles of the PD loop and the observer's own at ``-k_o``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
from scipy import signal
from scipy.linalg import expm

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from ._typing import FloatArray
    from .model import Robot


@dataclass(frozen=True)
class ErrorDynamics:
    """The error dynamics of one joint under computed torque.

    Args:
        kp: Proportional gain [1/s^2].
        kd: Derivative gain [1/s].
        ki: Integral gain [1/s^3], default 0 (PD).
        ko: Momentum-observer gain [1/s], default 0 (no observer). Not with ``ki``.
    """

    kp: float
    kd: float
    ki: float = 0.0
    ko: float = 0.0

    def __post_init__(self) -> None:
        if self.ki != 0 and self.ko != 0:
            raise ValueError("give ki (integral action) or ko (momentum observer), not both")

    @property
    def denominator(self) -> np.ndarray:
        """Coefficients of the characteristic polynomial, highest power first."""
        if self.ko != 0:
            return np.polymul([1.0, self.kd, self.kp], [1.0, self.ko])
        if self.ki == 0:
            return np.array([1.0, self.kd, self.kp])
        return np.array([1.0, self.kd, self.kp, self.ki])

    @property
    def rejects_constants(self) -> bool:
        """Whether a constant ``delta`` leaves no error (integral action or an observer)."""
        return self.ki != 0 or self.ko != 0

    @property
    def numerator(self) -> np.ndarray:
        """Numerator of ``E/Delta`` (``-s`` with integral action or an observer, ``-1`` without)."""
        return np.array([-1.0, 0.0]) if self.rejects_constants else np.array([-1.0])

    def transfer_function(self) -> signal.TransferFunction:
        """``E(s)/Delta(s)`` as a scipy transfer function."""
        return signal.TransferFunction(self.numerator, self.denominator)

    def poles(self) -> np.ndarray:
        """Poles [1/s], sorted by real part, slowest first."""
        p = np.roots(self.denominator)
        return p[np.argsort(-p.real, kind="stable")]

    def routh_hurwitz(self) -> bool:
        """Whether every pole is in the open left half-plane (Routh-Hurwitz)."""
        if self.ki == 0:
            return self.kd > 0 and self.kp > 0 and self.ko >= 0
        return self.kd > 0 and self.kp > 0 and self.ki > 0 and self.kd * self.kp > self.ki

    def routh_array(self) -> np.ndarray:
        """First column of the Routh array (without an observer); all positive iff stable."""
        if self.ko != 0:
            raise ValueError("the observer's loop factors as (s^2 + kd s + kp)(s + ko): read its poles")
        a = self.denominator
        if a.size == 3:
            return np.array([a[0], a[1], a[2]])
        return np.array([a[0], a[1], (a[1] * a[2] - a[0] * a[3]) / a[1] if a[1] else -np.inf, a[3]])

    def decay_rate(self) -> float:
        """``-max Re(pole)`` [1/s]: the slowest mode decays as ``e^(-rate t)``."""
        return float(-np.max(self.poles().real))

    def final_value(self, delta: float) -> float:
        """``e(inf)`` [rad] under a constant ``delta`` [rad/s^2] (final-value theorem, eq. 12).

        ``nan`` if the loop is unstable (the theorem does not apply).

        Args:
            delta: The constant disturbance acceleration [rad/s^2].
        """
        if not self.routh_hurwitz():
            return float("nan")
        return 0.0 if self.rejects_constants else -delta / self.kp

    def frequency_response(self, frequency_hz: np.ndarray | float) -> NDArray[np.complex128]:
        """``E(j w)/Delta(j w)`` at ``frequency_hz`` [Hz] (complex).

        Args:
            frequency_hz: The frequencies [Hz].
        """
        w = 2 * np.pi * np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        _, h = signal.freqs(self.numerator, self.denominator, worN=w)
        return cast("NDArray[np.complex128]", h)

    def state_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """``x' = A x + B delta`` with ``x = [int(e), e, e']``.

        For PD ``x = [e, e']``; with an observer ``x = [rho, e, e']``, ``rho`` its estimate of ``delta``.
        """
        if self.ko != 0:
            A = np.array([[-self.ko, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, -self.kp, -self.kd]])
            return A, np.array([self.ko, 0.0, -1.0])
        if self.ki == 0:
            return np.array([[0.0, 1.0], [-self.kp, -self.kd]]), np.array([0.0, -1.0])
        A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-self.ki, -self.kp, -self.kd]])
        return A, np.array([0.0, 0.0, -1.0])

    def response(self, t: np.ndarray, delta: float, e0: float = 0.0, de0: float = 0.0) -> np.ndarray:
        """Exact ``e(t)`` [rad] under a constant ``delta``, by the matrix exponential.

        From ``e(0) = e0``, ``e'(0) = de0``, ``int(e)(0) = 0`` (or ``rho(0) = 0``).

        Args:
            t: The times [s], evenly spaced.
            delta: The constant disturbance acceleration [rad/s^2].
            e0: The initial error [rad].
            de0: The initial error rate [rad/s].
        """
        A, B = self.state_matrices()
        m = A.shape[0]
        # augmented system [x; delta]' = [[A, B], [0, 0]] [x; delta]: exact for constant input
        F = np.zeros((m + 1, m + 1))
        F[:m, :m], F[:m, m] = A, B
        x0 = np.zeros(m + 1)
        x0[m] = delta
        x0[m - 2], x0[m - 1] = e0, de0
        t = np.asarray(t, dtype=float)
        step = expm(F * (t[1] - t[0])) if t.size > 1 else None
        out = np.empty(t.size)
        x = expm(F * t[0]) @ x0
        for k in range(t.size):
            out[k] = x[m - 2]
            if step is not None:
                x = step @ x
        return out

    def forced_response(self, t: np.ndarray, delta: np.ndarray, e0: float = 0.0, de0: float = 0.0) -> np.ndarray:
        """``e(t)`` [rad] under a time-varying ``delta(t)`` [rad/s^2] sampled at ``t``.

        With exact cancellation this is exact for any ``delta``, including
        ``(M(q(t))^-1 d)_j`` along a run (scipy's ``lsim``, linear
        interpolation of ``delta`` between samples).

        Args:
            t: The times [s].
            delta: The disturbance acceleration at ``t`` [rad/s^2].
            e0: The initial error [rad].
            de0: The initial error rate [rad/s].
        """
        A, B = self.state_matrices()
        m = A.shape[0]
        x0 = np.zeros(m)
        x0[m - 2], x0[m - 1] = e0, de0
        sys = signal.StateSpace(A, B[:, None], np.eye(m)[m - 2][None, :], np.zeros((1, 1)))
        _, y, _ = signal.lsim(sys, np.asarray(delta, dtype=float), np.asarray(t, dtype=float), X0=x0)
        return np.asarray(y).reshape(-1)

    def attenuation_db(self, frequency_hz: np.ndarray | float) -> np.ndarray:
        """How much of a disturbance at ``frequency_hz`` the loop lets through, in dB.

        Relative to the plant without feedback (``e'' = -delta``, ``1/s^2``):
        ``20 log10 |(j w)^2 E(j w)/Delta(j w)|``. 0 dB: the error is what the
        free plant would do; below: the loop attenuates.

        Args:
            frequency_hz: The frequencies [Hz].
        """
        w = 2 * np.pi * np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        db: np.ndarray = 20 * np.log10(np.abs(w**2 * self.frequency_response(frequency_hz)))
        return db

    def predicted_band_attenuation_db(self, delta: np.ndarray, dt: float, band: tuple[float, float]) -> float:
        """The band attenuation :func:`band_attenuation_db` predicts for ``delta`` [rad/s^2] sampled at ``dt``.

        ``|G|^2`` weighted by ``delta``'s own spectrum over the band.

        Args:
            delta: The disturbance acceleration [rad/s^2], one sample every ``dt``.
            dt: The sampling period [s].
            band: ``(f_lo, f_hi)`` [Hz].
        """
        f, s_dd = psd(delta, dt)
        inside = (f >= band[0]) & (f <= band[1])
        g2 = np.abs(self.frequency_response(f[inside])) ** 2
        open_loop = s_dd[inside] / (2 * np.pi * f[inside]) ** 4
        return float(10 * np.log10(np.sum(g2 * s_dd[inside]) / np.sum(open_loop)))


def psd(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(f, S)``: Welch's one-sided power spectral density of ``x`` sampled every ``dt`` [s].

    At 0.25 Hz resolution where the record allows (f in Hz, S in x's unit squared per Hz).

    Args:
        x: The samples.
        dt: The sampling period [s].
    """
    nperseg = min(len(x), int(round(4.0 / dt)))  # 0.25 Hz resolution where the run allows
    return cast("tuple[FloatArray, FloatArray]",
                signal.welch(np.asarray(x, dtype=float), fs=1.0 / dt, nperseg=nperseg, detrend="constant"))


def band_attenuation_db(error: np.ndarray, delta: np.ndarray, dt: float, band: tuple[float, float]) -> float:
    """The attenuation in ``band`` [Hz] measured from a run, in dB (Welch spectra).

    ``10 log10( int_band S_ee / int_band S_delta_delta / (2 pi f)^4 )``: the
    error's power against the power the free plant's response to ``delta``
    would have, as :meth:`ErrorDynamics.attenuation_db`.

    Args:
        error: One joint's tracking error [rad], one sample every ``dt``.
        delta: Its disturbance acceleration [rad/s^2], at the same samples.
        dt: The sampling period [s].
        band: ``(f_lo, f_hi)`` [Hz].
    """
    f, s_ee = psd(error, dt)
    _, s_dd = psd(delta, dt)
    inside = (f >= band[0]) & (f <= band[1])
    return float(10 * np.log10(np.sum(s_ee[inside]) / np.sum(s_dd[inside] / (2 * np.pi * f[inside]) ** 4)))


def delta_along(robot: Robot, q: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``delta = M(q)^-1 d`` [rad/s^2] at every sample of a run: ``q`` and ``d`` of shape ``(T, n)``.

    The input of the error dynamics per joint; ``M`` is ``robot``'s (the plant's).

    Args:
        robot: The plant's model.
        q: The configurations ``(T, n)`` [rad].
        d: The disturbance torques ``(T, n)`` [N m].
    """
    masses = np.array([robot.mass_matrix(qk) for qk in np.asarray(q, dtype=float)])
    return np.linalg.solve(masses, np.asarray(d, dtype=float)[..., None])[..., 0]


def triple_pole_gains(pole: float) -> tuple[float, float, float]:
    """``(kp, kd, ki)`` placing all three error poles at ``-pole`` [1/s].

    Args:
        pole: The poles' magnitude [1/s].
    """
    return 3 * pole**2, 3 * pole, pole**3


def summarize(kp: float, kd: float, ki: float = 0.0) -> dict[str, object]:
    """Poles, Routh-Hurwitz verdict, decay rate and final value of one joint's loop.

    Args:
        kp: [1/s^2].
        kd: [1/s].
        ki: [1/s^3] (0 for PD).
    """
    ed = ErrorDynamics(kp, kd, ki)
    return {
        "kp": kp, "kd": kd, "ki": ki,
        "poles": ed.poles(),
        "stable": ed.routh_hurwitz(),
        "decay_rate": ed.decay_rate(),
        "final_value_per_unit_delta": ed.final_value(1.0),
    }


#: The integrators of the loop whose step maps :func:`step_amplification` knows.
_STEP_INTEGRATORS = ("euler", "rk4")


@dataclass(frozen=True)
class ErrorLoop:
    """A linear error loop a law closes on the nominal model: ``x' = A x``, as the loop steps it.

    ``x`` starts with the plant's error and its rate ``(e, e')`` when ``plant`` is 2 (the loop's
    semi-implicit Euler steps them as it steps ``q`` and ``v``), then the law's own states (stepped as
    ``z`` is, with their old rate); ``plant = 0``: the law's states alone (an observer's estimate).

    Attributes:
        label: What it is, for a message (``"joint 'j1'"``, ``"the observer of joint 'j1'"``).
        A: The loop's matrix, square.
        plant: 2 if ``x`` starts with ``(e, e')``, else 0.
    """

    label: str
    A: FloatArray
    plant: int = 2

    @classmethod
    def pid(cls, label: str, kp: float, kd: float, ki: float = 0.0) -> ErrorLoop:
        """``e'' + k_d e' + k_p e + k_i w = 0``, ``w' = e``: ``x = (e, e', w)`` (``(e, e')`` when ``ki = 0``).

        Args:
            label: What it is.
            kp: [1/s^2].
            kd: [1/s].
            ki: [1/s^3] (0: PD, no integral state).
        """
        if ki == 0:
            return cls(label, np.array([[0.0, 1.0], [-kp, -kd]]))
        return cls(label, np.array([[0.0, 1.0, 0.0], [-kp, -kd, -ki], [1.0, 0.0, 0.0]]))

    @classmethod
    def first_order(cls, label: str, rate: float) -> ErrorLoop:
        """``x' = -rate x`` of a law's own state (an observer's estimate error).

        Args:
            label: What it is.
            rate: [1/s].
        """
        return cls(label, np.array([[-float(rate)]]), plant=0)

    def poles(self) -> NDArray[np.complex128]:
        """The loop's poles [1/s]: the eigenvalues of ``A``."""
        return np.linalg.eigvals(self.A).astype(complex)


def step_matrix(loop: ErrorLoop, h: float, integrator: str, *, held: bool = False) -> FloatArray:
    """One step of the error loop ``loop`` as the closed loop takes it.

    ``"euler"`` is the loop's semi-implicit Euler (``e'`` first with the
    acceleration of the old state, then ``e`` with the new ``e'``, the law's
    states with their old rates); ``"rk4"`` the classical Runge-Kutta step,
    ``R(hA) = I + hA + (hA)^2/2 + (hA)^3/6 + (hA)^4/24``. ``held``: a sampled
    controller, its acceleration held over ``h`` (the control period), the plant
    integrating it exactly: ``e += h e' + h^2 a / 2``, ``e' += h a``, the law's
    states by forward Euler.

    Args:
        loop: The error loop.
        h: The step [s].
        integrator: ``"euler"`` or ``"rk4"`` (ignored when ``held``).
        held: The acceleration is a zero-order hold over ``h``.

    Raises:
        ValueError: an integrator not in ``("euler", "rk4")``.
    """
    A = loop.A
    eye = np.eye(A.shape[0])
    if integrator not in _STEP_INTEGRATORS and not held:
        raise ValueError(f"integrator must be one of {_STEP_INTEGRATORS}, got {integrator!r}")
    if integrator == "rk4" and not held:
        hA = h * A
        S = eye.copy()
        term = eye.copy()
        for k in range(1, 5):
            term = term @ hA / k
            S = S + term
        return S
    S = eye + h * A  # the law's states: forward Euler with the old rates; e' += h a(x)
    if loop.plant == 2:
        S[0] = eye[0] + h * eye[1] + h * h / 2 * A[1] if held else eye[0] + h * S[1]  # e with the new e'
    return S


def step_amplification(loop: ErrorLoop, h: float, integrator: str, *, held: bool = False) -> float:
    """The spectral radius of :func:`step_matrix`: above 1, the step makes a stable loop unstable.

    Args:
        loop: The error loop.
        h: The step [s].
        integrator: ``"euler"`` or ``"rk4"``.
        held: The acceleration is a zero-order hold over ``h``.
    """
    return float(np.max(np.abs(np.linalg.eigvals(step_matrix(loop, h, integrator, held=held)))))


def continuous_stable(loop: ErrorLoop) -> bool:
    """Whether the error loop decays: every pole in the open left half-plane.

    Args:
        loop: The error loop.
    """
    return bool(np.all(loop.poles().real < 0))


def largest_stable_step(loop: ErrorLoop, integrator: str, *, held: bool = False) -> float:
    """The largest step [s] at which :func:`step_amplification` stays at or below 1 (bisection, to 0.1 %).

    Args:
        loop: The error loop.
        integrator: ``"euler"`` or ``"rk4"``.
        held: The acceleration is a zero-order hold over the step.
    """
    fastest = float(np.max(np.abs(loop.poles())))
    lo, hi = 0.0, 10.0 / max(fastest, 1e-12)
    while step_amplification(loop, hi, integrator, held=held) <= 1 + 1e-12:
        lo, hi = hi, 2 * hi
    while hi - lo > 1e-3 * hi:
        mid = 0.5 * (lo + hi)
        if step_amplification(loop, mid, integrator, held=held) <= 1 + 1e-12:
            lo = mid
        else:
            hi = mid
    return lo
