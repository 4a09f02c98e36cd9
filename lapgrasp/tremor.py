"""Physiological hand tremor: a seeded, bounded signal in the 8-12 Hz band.

The model follows the project's domain notes (Wells et al., IEEE SMC 2013;
Riviere, Rader, Khosla 1997; Adv Mech Eng 2016): per joint,

    x(t) = A(t) sin(phi(t)) + D sin(2 pi f_slow t + xi)
    A(t) = A0 (1 + m sin(2 pi f_am t + chi))                 amplitude modulation
    phi'(t) = 2 pi f(t),  f(t) = f0 + df sin(2 pi f_drift t + psi)   drifting frequency

with ``f0`` drawn in the band and ``df`` such that ``f(t)`` never leaves it,
so ``|x_j(t)| <= A0_j (1 + m) + D_j`` for all t (the paper's eq. 6). The
paper's constant ``d`` is the zero-frequency limit. Everything is analytic,
with first and second derivatives, so the tremor can act as a joint torque or
be added to a reference (teleoperation) that needs ``q, v, a``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from .exceptions import ScenarioError, TremorError
from .schema import Key, read_keys

if TYPE_CHECKING:
    from ._typing import FloatArray

#: The physiological band [Hz] (Wells et al. 2013).
BAND = (8.0, 12.0)


@dataclass
class TremorSignal:
    """Per-joint tremor ``x(t)`` with its derivatives.

    Args:
        amplitude: ``A0`` per joint (units of the quantity it perturbs: N m or rad).
        n: Number of joints, when ``amplitude`` is a scalar.
        band: ``(f_lo, f_hi)`` [Hz] the frequency stays in.
        drift: Largest excursion [Hz] of the frequency around ``f0`` (clipped to the band).
        drift_rate: ``f_drift`` [Hz], how fast the frequency drifts.
        modulation: ``m`` in [0, 1), the depth of amplitude modulation, at ``modulation_rate``.
        modulation_rate: ``f_am`` [Hz], the frequency of the amplitude modulation, default 0.5.
        slow: ``D`` per joint, a slow bounded drift at ``slow_rate`` (units of ``amplitude``).
        slow_rate: ``f_slow`` [Hz], the frequency of the slow drift, default 0.1.
        seed: Seed of ``f0`` and the phases: the same seed gives the same signal.
    """

    amplitude: float | Sequence[float] | np.ndarray
    n: int = 0
    band: tuple[float, float] = BAND
    drift: float = 1.5
    drift_rate: float = 0.2
    modulation: float = 0.3
    modulation_rate: float = 0.5
    slow: float | Sequence[float] | np.ndarray = 0.0
    slow_rate: float = 0.1
    seed: int = 0
    _p: dict[str, FloatArray] = field(init=False, repr=False)
    #: Its keys in a scenario (a tremor disturbance, a tool tremor, a reference's or a task path's ``tremor``).
    KEYS: ClassVar[dict[str, Key]] = {
        "amplitude": Key("amplitude A0 per joint (or axis), in the unit of what it perturbs", "N m, rad, N or m"),
        "slow": Key("a slow bounded drift D per joint", "as amplitude", 0.0),
        "seed": Key("seed of the frequency and the phases", "", 0, "seed"),
        "band": Key("the band [f_lo, f_hi] the frequency stays in", "Hz", list(BAND), "vector"),
        "drift": Key("largest excursion of the frequency around its centre", "Hz", 1.5, "number"),
        "modulation": Key("depth m of the amplitude modulation, in [0, 1)", "", 0.3, "number"),
    }

    @classmethod
    def from_table(cls, table: Mapping[str, Any], n: int, section: str = "disturbance") -> TremorSignal:
        """The tremor a scenario table describes, for ``n`` joints (or 3 axes of a force or a path).

        Args:
            table: The tremor's keys, as :data:`KEYS` names them.
            n: The number of joints (or axes).
            section: The table's name in the messages.

        Raises:
            ScenarioError: an unknown or missing key, a value of the wrong kind, or a tremor it cannot be.
        """
        return cls.from_keys(section, read_keys(section, cls.KEYS, table, n))

    @classmethod
    def from_keys(cls, section: str, keys: Mapping[str, Any]) -> TremorSignal:
        """The tremor of :data:`KEYS` already read (``keys`` may hold other keys of its table: they are left).

        Args:
            section: The table's name in the messages.
            keys: The values :func:`lapgrasp.schema.read_keys` read.

        Raises:
            ScenarioError: a band that is not two frequencies, or a tremor it cannot be.
        """
        kwargs = {name: keys[name] for name in cls.KEYS}
        band = np.atleast_1d(kwargs["band"])
        if band.size != 2:
            raise ScenarioError(f"{section}.band must be [f_lo, f_hi] in Hz, got {list(band)}")
        kwargs["band"] = (float(band[0]), float(band[1]))
        try:
            return cls(**kwargs)
        except TremorError as e:
            raise ScenarioError(f"[{section}] {e}") from e

    def __post_init__(self) -> None:
        amp = np.atleast_1d(np.asarray(self.amplitude, dtype=float))
        n = max(self.n, amp.size)
        if amp.size not in (1, n) or not np.all(np.isfinite(amp)) or np.any(amp < 0):
            raise TremorError(f"amplitude must be >= 0, one value or one per joint, got {self.amplitude!r}")
        slow = np.atleast_1d(np.asarray(self.slow, dtype=float))
        if slow.size not in (1, n) or not np.all(np.isfinite(slow)) or np.any(slow < 0):
            raise TremorError(f"slow must be >= 0, one value or one per joint, got {self.slow!r}")
        lo, hi = self.band
        if not 0 < lo < hi:
            raise TremorError(f"band must be (f_lo, f_hi) with 0 < f_lo < f_hi, got {self.band}")
        if not 0 <= self.modulation < 1:
            raise TremorError(f"modulation must be in [0, 1), got {self.modulation}")
        for name in ("drift", "drift_rate", "modulation_rate", "slow_rate"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise TremorError(f"{name} must be >= 0, got {value}")
        self.n = n
        rng = np.random.default_rng(self.seed)
        f0 = rng.uniform(lo, hi, n)
        df = np.minimum(self.drift, np.minimum(f0 - lo, hi - f0))  # f(t) stays in the band
        self._p = {
            "A0": np.broadcast_to(amp, (n,)).copy(), "D": np.broadcast_to(slow, (n,)).copy(),
            "f0": f0, "df": df, "phi0": rng.uniform(0, 2 * np.pi, n), "psi": rng.uniform(0, 2 * np.pi, n),
            "chi": rng.uniform(0, 2 * np.pi, n), "xi": rng.uniform(0, 2 * np.pi, n),
        }

    @property
    def base_frequency(self) -> np.ndarray:
        """``f0`` per joint [Hz]."""
        return self._p["f0"].copy()

    def bound(self) -> np.ndarray:
        """``max_t |x_j(t)|`` is at most this, per joint."""
        return self._p["A0"] * (1 + self.modulation) + self._p["D"]

    def frequency(self, t: np.ndarray) -> np.ndarray:
        """The instantaneous frequency ``f(t)`` [Hz], shape ``(len(t), n)``.

        Args:
            t: The times ``(T,)`` [s].
        """
        p = self._p
        f: np.ndarray = p["f0"] + p["df"] * np.sin(2 * np.pi * self.drift_rate * np.asarray(t)[:, None] + p["psi"])
        return f

    def __call__(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, x', x'')`` at time(s) ``t`` [s]: shapes ``(n,)`` or ``(len(t), n)``."""
        t_arr = np.asarray(t, dtype=float)
        T = np.atleast_1d(t_arr)[:, None]
        p, m = self._p, self.modulation
        wd, wa, ws = 2 * np.pi * self.drift_rate, 2 * np.pi * self.modulation_rate, 2 * np.pi * self.slow_rate
        # phase: phi' = 2 pi (f0 + df sin(wd t + psi))
        drift_arg = wd * T + p["psi"]
        if self.drift_rate > 0:
            phi = p["phi0"] + 2 * np.pi * (p["f0"] * T - p["df"] / wd * (np.cos(drift_arg) - np.cos(p["psi"])))
        else:
            phi = p["phi0"] + 2 * np.pi * (p["f0"] + p["df"] * np.sin(p["psi"])) * T
        dphi = 2 * np.pi * (p["f0"] + p["df"] * np.sin(drift_arg))
        ddphi = 2 * np.pi * p["df"] * wd * np.cos(drift_arg)
        am_arg = wa * T + p["chi"]
        A = p["A0"] * (1 + m * np.sin(am_arg))
        dA = p["A0"] * m * wa * np.cos(am_arg)
        ddA = -p["A0"] * m * wa * wa * np.sin(am_arg)
        s, c = np.sin(phi), np.cos(phi)
        slow_arg = ws * T + p["xi"]
        x = A * s + p["D"] * np.sin(slow_arg)
        dx = dA * s + A * dphi * c + p["D"] * ws * np.cos(slow_arg)
        ddx = ddA * s + 2 * dA * dphi * c + A * (ddphi * c - dphi * dphi * s) - p["D"] * ws * ws * np.sin(slow_arg)
        if t_arr.ndim == 0:
            return x[0], dx[0], ddx[0]
        return x, dx, ddx
