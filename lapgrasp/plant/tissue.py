"""Tissue between the jaws: a nonlinear viscoelastic contact on the jaw joint, a plant component.

The jaws open symmetrically by the joint angle ``q`` (the second jaw mimics the first), so at a distance
``l`` from the pivot their faces are ``g(q) = 2 l sin q`` apart. A tissue sample of thickness ``h0`` between
them is compressed by ``delta = h0 - g(q)`` while that is positive, and pushes the jaws open with

    F = g_inf F_e(delta) + sum_i g_i h_i + lambda delta^n delta',    F_e = k delta^n,    lambda = 1.5 alpha k,

never pulling (``F >= 0``): Hunt and Crossley's contact law, whose elastic part relaxes as Fung's
quasi-linear viscoelasticity with the Prony series ``G(t) = g_inf + sum_i g_i exp(-t / tau_i)``
(``g_inf + sum g_i = 1``), each term's state following ``h_i' = dF_e/dt - h_i / tau_i``. On the joint it is
the torque ``F dg/dq = 2 l cos q F`` (virtual work). With ``n = 1``, ``alpha = 0`` and no Prony terms it is a
linear spring in ``delta``.

The defaults are estimates: human liver's modulus, about 0.27 MPa (Carter et al.,
Med Image Anal 5(4):231, 2001), over a 5 x 10 mm contact and 3 mm of tissue gives ``k = E A / h0 =``
4.5 kN/m; one relaxation term of half the force over 1 s and ``alpha = 0.2 s/m`` stand for the
viscoelasticity Rosen et al. (J Biomech Eng 2008) measured, whose coefficients are not used here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import SimulationError
from ..schema import Key, read_key, read_keys
from .base import Component

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from .._typing import FloatArray

#: The tissue does not drive anything: the command acts on the joints.
TAKES_COMMAND = False
#: ``pp``'s slots: the jaw joint's index, ``2 l`` [m], ``h0`` [m], ``k`` [N/m^n], ``n``, ``lambda`` [N s/m^(n+1)],
#: ``g_inf``, then ``(g_i, 1 / tau_i)`` per Prony term.
P_JOINT, P_TWO_L, P_H0, P_K, P_N, P_LAMBDA, P_G_INF, P_PRONY = 0, 1, 2, 3, 4, 5, 6, 7
#: A scenario's ``[tissue]`` keys, each with the default of :class:`Tissue`'s field of the same name.
KEYS = {
    "joint": Key("the jaw joint the tissue is between", "", "jaw", "text"),
    "lever": Key("the distance from the jaw pivot to the contact's centre", "m", 0.007, "positive"),
    "thickness": Key("the tissue's uncompressed thickness h0", "m", 0.003, "positive"),
    "stiffness": Key("Hunt-Crossley k (an estimate: E A / h0 of human liver)", "N/m^n", 4.5e3, "positive"),
    "exponent": Key("Hunt-Crossley n, from 1 (linear) to 3", "", 1.0, "number"),
    "alpha": Key("Hunt-Crossley damping alpha (lambda = 1.5 alpha k), an estimate", "s/m", 0.2, "number"),
    "relaxation": Key("the Prony terms [g_i, tau_i] (g_inf = 1 - sum g_i), an estimate; [] for none", "-, s",
                      [[0.5, 1.0]], "rows"),
    "area": Key("the contact area, for the pressure F / A", "m^2", 5e-5, "positive"),
}


def force(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, u: FloatArray, tau: FloatArray) -> None:
    """Add the tissue's torque on the jaw joint to ``tau`` [N m].

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        x: The Prony terms' states ``h_i`` [N].
        pp: The parameters (``P_*``).
        u: The command [N m] (unused: the tissue is passive).
        tau: The joint torque, added to.
    """
    j = int(pp[P_JOINT])
    two_l = pp[P_TWO_L]
    c = math.cos(q[j])
    delta = pp[P_H0] - two_l * math.sin(q[j])
    if delta <= 0.0:
        return  # the jaws do not touch the tissue
    power = delta ** pp[P_N]
    f = pp[P_G_INF] * pp[P_K] * power + pp[P_LAMBDA] * power * (-two_l * c * v[j])
    for i in range(x.shape[0]):
        f += pp[P_PRONY + 2 * i] * x[i]
    if f > 0.0:  # the tissue pushes, never pulls
        tau[j] += two_l * c * f


def rate(q: FloatArray, v: FloatArray, x: FloatArray, pp: FloatArray, u: FloatArray, xdot: FloatArray) -> None:
    """The Prony terms' rates, ``h_i' = dF_e/dt - h_i / tau_i``.

    Args:
        q: Position [rad].
        v: Velocity [rad/s].
        x: The Prony terms' states ``h_i`` [N].
        pp: The parameters (``P_*``).
        u: The command [N m].
        xdot: Written: the states' rates [N/s].
    """
    j = int(pp[P_JOINT])
    two_l = pp[P_TWO_L]
    delta = pp[P_H0] - two_l * math.sin(q[j])
    dfe = 0.0
    if delta > 0.0:  # dF_e/dt = k n delta^(n - 1) delta'
        dfe = pp[P_K] * pp[P_N] * delta ** (pp[P_N] - 1.0) * (-two_l * math.cos(q[j]) * v[j])
    for i in range(x.shape[0]):
        xdot[i] = dfe - x[i] * pp[P_PRONY + 2 * i + 1]


@dataclass(frozen=True)
class Tissue(Component):
    """Tissue between the jaws: Hunt-Crossley contact whose elastic part relaxes as Fung's QLV (Prony terms).

    The model is this file's docstring.

    Attributes:
        joint: The jaw joint's name.
        lever: The distance ``l`` [m] from the jaw pivot to the contact's centre.
        thickness: The tissue's uncompressed thickness ``h0`` [m]; the jaws touch it at
            ``q = asin(h0 / 2 l)``.
        stiffness: ``k`` [N/m^n].
        exponent: Hunt and Crossley's ``n`` (>= 1; 1: linear).
        alpha: Hunt and Crossley's damping ``alpha`` [s/m] (``lambda = 1.5 alpha k``).
        relaxation: The Prony terms ``(g_i, tau_i [s])``; ``g_inf = 1 - sum g_i``.
        area: The contact area [m^2], for the pressure ``F / A``.
        index: The jaw joint's index, resolved for a plant (:meth:`resolve`); -1 until then.
    """

    FILE = "tissue"
    SECTION = "tissue"
    KEYS = KEYS
    POINT_KEYS = ("lever", "thickness", "stiffness", "exponent", "alpha", "area")

    joint: str = KEYS["joint"].default
    lever: float = KEYS["lever"].default
    thickness: float = KEYS["thickness"].default
    stiffness: float = KEYS["stiffness"].default
    exponent: float = KEYS["exponent"].default
    alpha: float = KEYS["alpha"].default
    relaxation: tuple[tuple[float, float], ...] = tuple((g, t) for g, t in KEYS["relaxation"].default)
    area: float = KEYS["area"].default
    index: int = -1

    def __post_init__(self) -> None:
        for name in ("lever", "thickness", "stiffness", "area"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise SimulationError(f"the tissue's {name} must be a number > 0, got {value!r}")
        if not (isinstance(self.exponent, (int, float)) and 1.0 <= self.exponent <= 3.0):
            raise SimulationError(f"the tissue's exponent n must be in [1, 3] (1: linear), got {self.exponent!r}")
        if not (isinstance(self.alpha, (int, float)) and math.isfinite(self.alpha) and self.alpha >= 0):
            raise SimulationError(f"the tissue's alpha must be a number >= 0 [s/m], got {self.alpha!r}")
        if self.thickness >= 2 * self.lever:
            raise SimulationError(f"the tissue ({self.thickness:g} m) is thicker than the jaws open at lever "
                                  f"{self.lever:g} m (at most {2 * self.lever:g} m); thin it or move it out")
        try:
            terms = tuple((float(g), float(t)) for g, t in self.relaxation)
        except (TypeError, ValueError):
            raise SimulationError(f"the relaxation terms are pairs [g_i, tau_i]; got {self.relaxation!r}") from None
        if any(not (0 < g < 1 and math.isfinite(t) and t > 0) for g, t in terms) or sum(g for g, _ in terms) >= 1:
            raise SimulationError(f"the relaxation terms (g_i, tau_i) need 0 < g_i, sum g_i < 1 and tau_i > 0 s; "
                                  f"got {self.relaxation!r}")
        object.__setattr__(self, "relaxation", terms)

    @classmethod
    def from_table(cls, table: Mapping[str, Any], joint_names: Sequence[str]) -> Tissue:
        """The tissue of a scenario's ``[tissue]`` table (``relaxation = []``: no Prony terms).

        Args:
            table: The table read.
            joint_names: The plant's joints.
        """
        values = read_keys(cls.SECTION, cls.KEYS, {k: v for k, v in table.items() if k != "relaxation"},
                           len(joint_names))
        if table.get("relaxation") == []:
            values["relaxation"] = ()
        elif "relaxation" in table:
            values["relaxation"] = read_key("tissue.relaxation", KEYS["relaxation"], table["relaxation"], 0)
        return cls(**values)

    @classmethod
    def from_modulus(cls, modulus: float, area: float, thickness: float, **keys: object) -> Tissue:
        """A linear tissue whose stiffness is ``k = E A / h0``: an estimate, where a source gives only E.

        Args:
            modulus: Young's modulus E [Pa].
            area: The contact area A [m^2].
            thickness: The uncompressed thickness h0 [m].
            keys: The other fields.
        """
        return cls(stiffness=modulus * area / thickness, area=area, thickness=thickness, **keys)  # type: ignore[arg-type]

    @property
    def state_names(self) -> tuple[str, ...]:
        """One state per Prony term, ``h1``, ``h2``, ... [N]."""
        return tuple(f"h{i + 1}" for i in range(len(self.relaxation)))

    @property
    def contact_angle(self) -> float:
        """The jaw angle [rad] at which the jaws touch the uncompressed tissue."""
        return math.asin(self.thickness / (2 * self.lever))

    def check(self, n: int, joint_names: Sequence[str]) -> None:
        """Refuse a jaw joint the plant does not have.

        Args:
            n: The plant's joints.
            joint_names: Their names.
        """
        if self.joint not in joint_names:
            raise SimulationError(f"the tissue is between the jaws of joint {self.joint!r}, which the plant does not "
                                  f"have; name one of {', '.join(joint_names)}")

    def resolve(self, joint_names: Sequence[str]) -> Tissue:
        """This tissue, checked, with its jaw joint's index among ``joint_names``.

        Args:
            joint_names: The plant's joints.
        """
        self.check(len(joint_names), joint_names)
        return dataclasses.replace(self, index=list(joint_names).index(self.joint))

    def parameters(self) -> FloatArray:
        """``[joint, 2 l, h0, k, n, lambda, g_inf, (g_i, 1 / tau_i)...]``."""
        if self.index < 0:
            raise SimulationError("the tissue's jaw joint is not resolved; a run resolves it (resolve)")
        g_inf = 1.0 - sum(g for g, _ in self.relaxation)
        head = [self.index, 2 * self.lever, self.thickness, self.stiffness, self.exponent,
                1.5 * self.alpha * self.stiffness, g_inf]
        return np.array(head + [x for g, t in self.relaxation for x in (g, 1.0 / t)], dtype=float)

    def pressure(self, q: FloatArray, v: FloatArray, x: FloatArray) -> FloatArray:
        """The mean contact pressure ``F / A`` [Pa] per sample (:meth:`grip_force` over :attr:`area`).

        Args:
            q: Positions [rad], ``(T, n)``.
            v: Velocities [rad/s], ``(T, n)``.
            x: This component's states, ``(T, terms)``.
        """
        return self.grip_force(q, v, x) / self.area

    def grip_force(self, q: FloatArray, v: FloatArray, x: FloatArray) -> FloatArray:
        """The force [N] the tissue pushes the jaws with, per sample: :func:`force`'s own arithmetic.

        Args:
            q: Positions [rad], ``(T, n)``.
            v: Velocities [rad/s], ``(T, n)``.
            x: This component's states, ``(T, terms)``.
        """
        pp = self.parameters()
        out = np.zeros(len(q))
        tau = np.zeros(np.shape(q)[1])
        for k in range(len(q)):
            tau[:] = 0.0
            force(q[k], v[k], x[k], pp, tau, tau)
            lever = 2 * self.lever * math.cos(q[k][self.index])
            out[k] = tau[self.index] / lever
        return out
