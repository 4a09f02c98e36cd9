"""The robot model: Pinocchio's model and data, with the dynamics terms the controllers use.

``load_robot(source, joints=...)`` is the single entry point: it resolves the
description (:mod:`lapgrasp.description`), builds Pinocchio's kinematic,
visual and collision models, reads the actuators' reflected inertia into
``model.armature``, and locks every joint that is not actuated at a given
configuration (``buildReducedModel``). The paper's 2-DOF case is::

    robot = load_robot("lapgrasp", joints=["wrist_pitch", "wrist_yaw"])

The dynamics are those of the paper's eq. (1)/(5)::

    M(q) a + C(q, v) v + g(q) = tau

with ``M`` from CRBA, ``C(q, v) v + g(q)`` from RNEA (``nonLinearEffects``).
Pinocchio parses the URDF's joint ``damping`` and ``friction`` but its
algorithms ignore them; :meth:`Robot.passive_torque` gives them to the
simulator.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import sys
import tempfile
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv

from .description import (
    MAX_INERTIA,
    MAX_MASS,
    MAX_MIMIC_OFFSET,
    MIMIC_MULTIPLIER_RANGE,
    Description,
    check_xml,
    find_description,
)
from .exceptions import DescriptionError, FrameNotFound, JointNotFound, ModelError

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable, Iterator
    from typing import TypeAlias

    from ._typing import FloatArray

    #: Forward dynamics ``f(model, data, q, v, tau) -> a``.
    ForwardDynamics: TypeAlias = Callable[[pin.Model, pin.Data, np.ndarray, np.ndarray, np.ndarray], np.ndarray]

#: Velocity [rad/s or m/s] over which Coulomb friction is smoothed (tanh).
FRICTION_VELOCITY_SCALE = 1e-3


def _forward_dynamics_by_solve(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                               tau: np.ndarray) -> np.ndarray:
    """``M(q)^-1 (tau - C(q, v) v - g(q))`` by CRBA, RNEA and a Cholesky solve.

    LAPACK's ``dposv`` reads the upper triangle only, the one every Pinocchio
    version fills (3.x leaves the lower one empty), and M is positive definite.
    """
    M = pin.crba(model, data, q)
    _, a, info = dposv(M, tau - pin.nonLinearEffects(model, data, q, v), lower=0)
    if info != 0:
        raise ModelError(f"M(q) is not positive definite at q = {np.asarray(q).tolist()} (LAPACK info {info})")
    return cast("FloatArray", a)


def forward_dynamics_function(model: pin.Model) -> ForwardDynamics:
    """The forward dynamics ``f(model, data, q, v, tau) -> a`` to use on ``model``.

    Pinocchio's ABA, except on models with mimic joints, which Pinocchio 4.1's
    ABA refuses: there CRBA, RNEA and a dense solve give the same ``a``.

    Args:
        model: The Pinocchio model.
    """
    if any(model.joints[i].nv == 0 for i in range(1, model.njoints)):
        return _forward_dynamics_by_solve
    aba: ForwardDynamics = pin.aba  # Pinocchio's, untyped
    return aba


@dataclass(frozen=True)
class JointInfo:
    """One joint of the reduced model, in the units of its type.

    Attributes:
        name: Joint name.
        kind: Pinocchio's short name of the joint model (``JointModelRZ``...).
        idx_q: First index in ``q``.
        idx_v: First index in ``v``.
        nq: Size in ``q``.
        nv: Size in ``v``.
        lower, upper: Position limits [rad] or [m] (``-inf``/``inf`` if none).
        effort: Torque or force limit [N m] or [N].
        velocity: Velocity limit [rad/s] or [m/s].
        damping: Viscous damping [N m s/rad].
        friction: Coulomb friction [N m].
        armature: Reflected rotor inertia [kg m^2].
    """

    name: str
    kind: str
    idx_q: int
    idx_v: int
    nq: int
    nv: int
    lower: float
    upper: float
    effort: float
    velocity: float
    damping: float
    friction: float
    armature: float


#: A joint whose position range is below this [rad or m] stands for a constant (the grasper's spring length).
STRUCTURAL_RANGE = 1e-3


def _armature_from_transmissions(urdf_path: Path) -> dict[str, float]:
    """Reflected rotor inertia ``J_rotor N^2`` per joint from ``<transmission>``s.

    lapgrasp reads ``<actuator><mechanicalReduction>`` (the standard element)
    and ``<rotorInertia>`` (lapgrasp's, ignored by other tools). Joints whose
    transmission has no rotor inertia get none.
    """
    armature: dict[str, float] = {}
    for tr in check_xml(urdf_path).iter("transmission"):
        joint = tr.find("joint")
        actuator = tr.find("actuator")
        if joint is None or actuator is None:
            continue
        rotor_text = actuator.findtext("rotorInertia")
        if rotor_text is None:
            continue
        name = joint.get("name", "")
        rotor = _transmission_number(urdf_path, name, "rotorInertia", rotor_text, "[kg m^2] >= 0")
        reduction = _transmission_number(urdf_path, name, "mechanicalReduction",
                                         actuator.findtext("mechanicalReduction") or "1", "other than 0")
        if rotor < 0:
            raise DescriptionError(f"{urdf_path}: joint {name!r} has rotorInertia {rotor:g} kg m^2; "
                                   "a rotor inertia must be >= 0")
        if reduction == 0:
            raise DescriptionError(f"{urdf_path}: joint {name!r} has mechanicalReduction 0; give the gear ratio")
        armature[name] = rotor * reduction**2
    return armature


def _transmission_number(urdf_path: Path, joint: str, tag: str, text: str, must: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not np.isfinite(value):
        raise DescriptionError(f"{urdf_path}: joint {joint!r} has <{tag}>{text.strip()[:40]}</{tag}>, "
                               f"not a finite number; give a number {must}")
    return value


#: The most joint names ``repr(robot)`` lists one by one; past it, the first and last few and how many between.
REPR_JOINTS = 8


def _abbreviated(names: Sequence[str]) -> str:
    """``names`` joined, or past :data:`REPR_JOINTS` the first five, ``... (N more) ...`` and the last two."""
    if len(names) <= REPR_JOINTS:
        return ", ".join(names) or "(none)"
    return f"{', '.join(names[:5])}, ... ({len(names) - 7} more) ..., {', '.join(names[-2:])}"


@dataclass
class Robot:
    """A robot: Pinocchio's models of it, reduced to the actuated joints.

    Build it with :func:`load_robot`. The dynamics methods take and return
    numpy arrays in Pinocchio's conventions (``q`` of size ``nq``, ``v``,
    ``a``, ``tau`` of size ``nv``) and reuse one ``pinocchio.Data``: a
    ``Robot`` is not for use from several threads at once.

    Attributes:
        name: The robot's URDF name.
        description: Where the URDF came from.
        model, data: The reduced Pinocchio model and its data.
        visual_model, collision_model: Geometry models of the reduced model.
        full_model: The model before locking joints.
        q_locked: The full-model configuration the locked joints are held at.
    """

    name: str
    description: Description
    model: pin.Model
    data: pin.Data
    visual_model: pin.GeometryModel
    collision_model: pin.GeometryModel
    full_model: pin.Model
    q_locked: np.ndarray
    joints: tuple[JointInfo, ...] = field(init=False)

    def __post_init__(self) -> None:
        m = self.model
        infos = []
        for jid in range(1, m.njoints):
            jm = m.joints[jid]
            if jm.nv == 0:  # a mimic joint: it follows another one
                continue
            iq, iv = jm.idx_q, jm.idx_v
            infos.append(JointInfo(
                name=m.names[jid], kind=jm.shortname(), idx_q=iq, idx_v=iv, nq=jm.nq, nv=jm.nv,
                lower=float(m.lowerPositionLimit[iq]) if jm.nq == jm.nv else -np.inf,
                upper=float(m.upperPositionLimit[iq]) if jm.nq == jm.nv else np.inf,
                effort=float(m.effortLimit[iv]), velocity=float(m.velocityLimit[iv]),
                damping=float(m.damping[iv]), friction=float(m.friction[iv]),
                armature=float(m.armature[iv]),
            ))
        self.joints = tuple(infos)

    def __repr__(self) -> str:
        """A few lines: name, source, URDF, free joints (abbreviated past :data:`REPR_JOINTS`), locked ones, mass.

        The dataclass's own repr printed every Pinocchio model, data and geometry object whole (8,000
        characters over 300 lines for the grasper); :meth:`summary` is the full account.
        """
        locked = [n for n in list(self.full_model.names)[1:] if n not in set(self.model.names)]
        lines = [f"Robot({self.name!r}, source={self.description.source!r}, dof={self.nv} of {self.full_model.nv}, "
                 f"nq={self.nq})",
                 f"  urdf: {self.description.urdf_path}" if self.description.urdf_path is not None else
                 "  urdf: (in memory)",
                 f"  joints: {_abbreviated(self.joint_names)}"]
        if locked:
            lines.append(f"  locked: {_abbreviated(locked)}")
        bodies = sum(1 for mass in self.link_masses().values() if mass > 0)
        lines.append(f"  mass: {self.total_mass:.4g} kg over {bodies} bodies; {len(self.model.frames)} frames, "
                     f"{self.visual_model.ngeoms} visual and {self.collision_model.ngeoms} collision geometries")
        return "\n".join(lines)

    # -- sizes and names ---------------------------------------------------

    @property
    def nq(self) -> int:
        """Size of the configuration ``q``."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Size of the velocity ``v`` (and of ``a``, ``tau``)."""
        return int(self.model.nv)

    @property
    def joint_names(self) -> list[str]:
        """Names of the actuated joints, in the order of ``v``."""
        return [j.name for j in self.joints]

    @property
    def frame_names(self) -> list[str]:
        """Names of every frame of the reduced model."""
        return [f.name for f in self.model.frames]

    def joint(self, name: str) -> JointInfo:
        """The actuated joint called ``name``.

        Args:
            name: The joint's name.

        Raises:
            JointNotFound: listing the valid names.
        """
        for j in self.joints:
            if j.name == name:
                return j
        raise JointNotFound(name, self.joint_names)

    def joint_id(self, name: str) -> int:
        """Pinocchio's index of joint ``name`` in the reduced model.

        Args:
            name: The joint's name.

        Raises:
            JointNotFound: listing the valid names.
        """
        if not self.model.existJointName(name):
            raise JointNotFound(name, list(self.model.names)[1:])
        return int(self.model.getJointId(name))

    def frame_id(self, name: str) -> int:
        """Pinocchio's index of frame ``name``.

        Args:
            name: The frame's name.

        Raises:
            FrameNotFound: listing the valid names.
        """
        if not self.model.existFrame(name):
            raise FrameNotFound(name, self.frame_names)
        return int(self.model.getFrameId(name))

    # -- limits and joint losses -------------------------------------------

    @property
    def lower(self) -> np.ndarray:
        """Lower position limits of ``q`` [rad or m]."""
        return np.asarray(self.model.lowerPositionLimit).copy()

    @property
    def upper(self) -> np.ndarray:
        """Upper position limits of ``q`` [rad or m]."""
        return np.asarray(self.model.upperPositionLimit).copy()

    @property
    def effort_limit(self) -> np.ndarray:
        """Torque limits [N m] (or force [N]) per velocity index."""
        return np.asarray(self.model.effortLimit).copy()

    @property
    def velocity_limit(self) -> np.ndarray:
        """Velocity limits [rad/s] (or [m/s]) per velocity index."""
        return np.asarray(self.model.velocityLimit).copy()

    @property
    def damping(self) -> np.ndarray:
        """The URDF's viscous joint damping [N m s/rad] per velocity index."""
        return np.asarray(self.model.damping).copy()

    @property
    def friction(self) -> np.ndarray:
        """The URDF's Coulomb joint friction [N m] per velocity index."""
        return np.asarray(self.model.friction).copy()

    def passive_torque(self, v: np.ndarray) -> np.ndarray:
        """Joint torque of the URDF's damping and friction at velocity ``v``.

        ``-damping * v - friction * tanh(v / FRICTION_VELOCITY_SCALE)``: Coulomb
        friction smoothed over 1 mrad/s so a fixed-step integrator does not
        chatter at rest. Pinocchio's ``aba`` and ``rnea`` ignore both terms.

        Args:
            v: Joint velocity [rad/s], ``(nv,)``.
        """
        return cast("FloatArray", -self.model.damping * v - self.model.friction * np.tanh(v / FRICTION_VELOCITY_SCALE))

    # -- configurations ----------------------------------------------------

    def neutral(self) -> np.ndarray:
        """Pinocchio's neutral configuration of the reduced model."""
        return cast("FloatArray", pin.neutral(self.model))

    def check_configuration(self, q: np.ndarray, what: str = "q") -> np.ndarray:
        """``q`` as a float array of size ``nq``, or a :class:`ModelError`.

        Args:
            q: The configuration.
            what: How the caller names it in messages.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ModelError(f"{what} has shape {q.shape}; this model needs ({self.nq},) for joints {self.joint_names}")
        if not np.all(np.isfinite(q)):
            raise ModelError(f"{what} has non-finite entries: {q}")
        return q

    def sample_configurations(self, count: int, seed: int = 0) -> np.ndarray:
        """``count`` configurations drawn uniformly within the joint limits.

        Joints without finite limits (continuous) are drawn over a full turn.

        Args:
            count: How many.
            seed: The random generator's seed.

        Returns:
            An array of shape ``(count, nq)``.
        """
        rng = np.random.default_rng(seed)
        out = np.empty((count, self.nq))
        for k in range(count):
            out[k] = self.neutral()
        for j in self.joints:
            if j.nq == j.nv:
                lo = j.lower if np.isfinite(j.lower) else -np.pi
                hi = j.upper if np.isfinite(j.upper) else np.pi
                out[:, j.idx_q] = rng.uniform(lo, hi, size=count)
            else:  # unbounded revolute stored as (cos, sin)
                theta = rng.uniform(-np.pi, np.pi, size=count)
                out[:, j.idx_q] = np.cos(theta)
                out[:, j.idx_q + 1] = np.sin(theta)
        return out

    # -- dynamics ------------------------------------------------------------

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) [kg m^2] by CRBA, full and symmetric (armature included).

        Args:
            q: The configuration.
        """
        M: FloatArray = pin.crba(self.model, self.data, q).copy()
        lower = np.tril_indices(self.nv, -1)
        M[lower] = M.T[lower]  # crba fills the upper triangle
        return M

    def nonlinear_effects(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, v) v + g(q) [N m] by RNEA.

        Args:
            q: The configuration.
            v: The velocity [rad/s].
        """
        return cast("FloatArray", pin.nonLinearEffects(self.model, self.data, q, v).copy())

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) [N m].

        Args:
            q: The configuration.
        """
        return cast("FloatArray", pin.computeGeneralizedGravity(self.model, self.data, q).copy())

    @property
    def has_mimic_joints(self) -> bool:
        """Whether a free joint drives a mimic twin (the grasper's jaws)."""
        return any(self.model.joints[i].nv == 0 for i in range(1, self.model.njoints))

    def _refuse_mimic(self, what: str) -> None:
        if self.has_mimic_joints:
            raise ModelError(
                f"{what} is wrong or unsupported in Pinocchio {pin.__version__} with mimic joints "
                "(its C(q, v) v + g(q) differs from nonLinearEffects); lock the mimicked joint (jaw) "
                "or use nonlinear_effects()"
            )

    def coriolis_matrix(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, v) [N m s/rad], Pinocchio's choice, for which dM/dt - 2C is skew.

        Args:
            q: The configuration.
            v: The velocity [rad/s].

        Raises:
            ModelError: on a model with mimic joints, where Pinocchio's result is wrong.
        """
        self._refuse_mimic("computeCoriolisMatrix")
        return cast("FloatArray", pin.computeCoriolisMatrix(self.model, self.data, q, v).copy())

    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Inverse dynamics: tau = M(q) a + C(q, v) v + g(q) [N m].

        Args:
            q: The configuration.
            v: The velocity [rad/s].
            a: The acceleration [rad/s^2].
        """
        return cast("FloatArray", pin.rnea(self.model, self.data, q, v, a).copy())

    def aba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Forward dynamics: a = M(q)^-1 (tau - C(q, v) v - g(q)) [rad/s^2].

        By ABA, or by :func:`forward_dynamics_function`'s fallback on models with mimic joints.

        Args:
            q: The configuration.
            v: The velocity [rad/s].
            tau: The joint torque [N m].
        """
        return forward_dynamics_function(self.model)(self.model, self.data, q, v, tau)

    def regressor(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Y(q, v, a) with ``Y @ dynamic_parameters() == rnea(q, v, a)`` (Property 2).

        Armature is not one of the inertial parameters: ``rnea`` adds
        ``armature * a`` on top of ``Y @ theta``.

        Args:
            q: The configuration.
            v: The velocity [rad/s].
            a: The acceleration [rad/s^2].

        Raises:
            ModelError: on a model with mimic joints, which Pinocchio's regressor refuses.
        """
        self._refuse_mimic("computeJointTorqueRegressor")
        return cast("FloatArray", pin.computeJointTorqueRegressor(self.model, self.data, q, v, a).copy())

    def dynamic_parameters(self) -> np.ndarray:
        """Pinocchio's 10 inertial parameters per body, stacked (``theta`` of eq. 3)."""
        return np.concatenate([self.model.inertias[i].toDynamicParameters() for i in range(1, self.model.njoints)])

    def frame_position(self, q: np.ndarray, frame: str = "tip") -> np.ndarray:
        """Position [m] of ``frame`` in the world at configuration ``q``.

        Args:
            q: The configuration.
            frame: The frame's name.
        """
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, q)
        return cast("FloatArray", self.data.oMf[fid].translation.copy())

    def frame_positions(self, qs: np.ndarray, frame: str = "tip") -> np.ndarray:
        """Positions [m] of ``frame`` along a trajectory ``qs``, ``(T, 3)``.

        Args:
            qs: The configurations, ``(T, nq)``.
            frame: The frame's name.
        """
        fid = self.frame_id(frame)
        out = np.empty((len(qs), 3))
        for k, q in enumerate(qs):
            pin.forwardKinematics(self.model, self.data, q)
            out[k] = pin.updateFramePlacement(self.model, self.data, fid).translation
        return out

    # -- inertial summary ----------------------------------------------------

    def link_masses(self) -> dict[str, float]:
        """Mass [kg] of every body of the full model, by the joint that carries it.

        Pinocchio merges links joined by fixed joints into their parent body.
        """
        fm = self.full_model
        return {fm.names[i]: float(fm.inertias[i].mass) for i in range(fm.njoints)}

    @property
    def total_mass(self) -> float:
        """Total mass [kg] of the robot."""
        return float(sum(self.link_masses().values()))

    def mass_matrix_bounds(self, samples: int = 256, seed: int = 0) -> tuple[float, float]:
        """Bounds ``alpha1 <= eig(M(q)) <= alpha2`` over sampled configurations.

        The paper's Property 1 (eq. 2), estimated from ``samples``
        configurations drawn within the joint limits.

        Args:
            samples: The number of configurations (:meth:`sample_configurations`).
            seed: Their random generator's seed.
        """
        lo, hi = np.inf, -np.inf
        for q in self.sample_configurations(samples, seed):
            eig = np.linalg.eigvalsh(self.mass_matrix(q))
            lo, hi = min(lo, float(eig[0])), max(hi, float(eig[-1]))
        return lo, hi

    def scaled(self, factor: float) -> Robot:
        """This robot with every inertial parameter scaled by ``factor``: a model error.

        Masses, first moments, rotational inertias and the armature all scale,
        so ``M``, ``C`` and ``g`` (and ``rnea``) scale by ``factor``. The joint
        losses and limits are kept.

        Args:
            factor: The scale, > 0.
        """
        if not (np.isfinite(factor) and factor > 0):
            raise ModelError(f"a model scale must be > 0, got {factor}")
        model = self.model.copy()
        for i in range(model.njoints):
            inertia = model.inertias[i]
            model.inertias[i] = pin.Inertia(inertia.mass * factor, inertia.lever, inertia.inertia * factor)
        model.armature = np.asarray(model.armature) * factor
        return self.with_model(model)

    def summary(self, samples: int = 256) -> str:
        """What ``lapgrasp check`` prints: source, joints with limits and losses, body masses, bounds of M(q).

        The bounds are those of M(q)'s eigenvalues over sampled configurations (Property 1).

        Args:
            samples: The number of configurations the bounds are taken over.
        """
        lines = [f"robot {self.name!r} from {self.description.source}", f"urdf: {self.description.urdf_path}"]
        lines.append(f"actuated joints ({self.nv} of {self.full_model.nv} dof; nq = {self.nq}):")
        header = f"  {'joint':<22}{'type':<16}{'lower':>10}{'upper':>10}{'effort':>9}{'velocity':>10}" \
                 f"{'damping':>10}{'friction':>10}{'armature':>11}"
        lines.append(header)
        for j in self.joints:
            lines.append(
                f"  {j.name:<22}{j.kind.removeprefix('JointModel'):<16}{j.lower:>10.4g}{j.upper:>10.4g}"
                f"{j.effort:>9.4g}{j.velocity:>10.4g}{j.damping:>10.3g}{j.friction:>10.3g}{j.armature:>11.3g}"
            )
        lines += self._joint_roles()
        lines.append("body masses (links joined by fixed joints merged into the body of their joint):")
        for name, mass in self.link_masses().items():
            if mass > 0:
                lines.append(f"  {name:<22}{mass * 1e3:>12.4f} g")
        lines.append(f"  {'total':<22}{self.total_mass * 1e3:>12.4f} g")
        lo, hi = self.mass_matrix_bounds(samples)
        if not (math.isfinite(lo) and math.isfinite(hi)):  # check_model refuses what makes it so, from a file
            raise ModelError(f"{self.description.source}: M(q) is not finite at configurations within the limits "
                             f"(eigenvalues {lo:g} to {hi:g}); check the masses, inertias, axes and mimic "
                             "multipliers (lapgrasp.model.check_model)")
        verdict = f"(ratio {hi / lo:.4g})" if lo > 0 else \
            "(not positive definite: Property 1 fails, give the links mass)"
        lines.append(
            f"M(q) eigenvalues over {samples} configurations within the limits (Property 1): "
            f"alpha1 = {lo:.6g}, alpha2 = {hi:.6g} kg m^2 {verdict}"
        )
        return "\n".join(lines)

    def _joint_roles(self) -> list[str]:
        """Lines of :meth:`summary` that sort the joints: with a transmission or without, structural, and mimics.

        A structural joint has a range below :data:`STRUCTURAL_RANGE`: it stands for a constant length, to lock.
        """
        urdf = self.description.urdf_path
        transmitted: set[str] = set()
        if urdf is not None:
            transmitted = {joint.get("name", "") for tr in check_xml(urdf).iter("transmission")
                           if (joint := tr.find("joint")) is not None}
        structural = [j.name for j in self.joints if j.upper - j.lower < STRUCTURAL_RANGE]
        moving = [j.name for j in self.joints if j.name not in structural]
        with_tr = [n for n in moving if n in transmitted]
        lines = []
        if with_tr and len(with_tr) < len(moving):
            lines.append(f"  {len(moving)} moving joints = {len(moving) - len(with_tr)} + {len(with_tr)} with a "
                         f"transmission ({', '.join(with_tr)})")
        else:
            lines.append(f"  {len(moving)} moving joints")
        if structural:
            lines.append(f"  structural (range below {STRUCTURAL_RANGE:g}, a constant length or angle; lock it by "
                         f"listing the others as joints): {', '.join(structural)}")
        model = self.model
        for jid, primary in zip(list(model.mimicking_joints), list(model.mimicked_joints), strict=True):
            ex = model.joints[jid].extract()
            lines.append(f"  mimic: {model.names[jid]} = {float(ex.scaling):g} x {model.names[primary]} + "
                         f"{float(ex.offset):g}")
        return lines

    def with_effort_limit(self, limit: float | Sequence[float]) -> Robot:
        """A copy of this robot whose actuators saturate at ``limit`` [N m, or N], one value or one per joint.

        Args:
            limit: The limit, one value or one per joint.

        Raises:
            ModelError: a limit that is not positive and finite, or the wrong count.
        """
        arr = np.broadcast_to(np.asarray(limit, dtype=float), (self.nv,)) if np.ndim(limit) == 0 else \
            np.asarray(limit, dtype=float)
        if arr.shape != (self.nv,) or not np.all(np.isfinite(arr) & (arr > 0)):
            raise ModelError(f"an effort limit is one positive number or {self.nv} (one per joint), got {limit!r}")
        model = self.model.copy()
        model.effortLimit = arr.copy()
        return self.with_model(model)

    def with_model(self, model: pin.Model) -> Robot:
        """A copy of this robot whose dynamics use ``model`` (same joints).

        Used to give a controller a model that differs from the plant's.

        Args:
            model: A Pinocchio model with this robot's ``nq`` and ``nv``.
        """
        if model.nq != self.nq or model.nv != self.nv:
            raise ModelError(f"model has nq={model.nq}, nv={model.nv}; this robot has nq={self.nq}, nv={self.nv}")
        return Robot(self.name, self.description, model, model.createData(),
                     self.visual_model, self.collision_model, self.full_model, self.q_locked)


def _full_configuration(model: pin.Model, q_locked: np.ndarray | Mapping[str, float] | None) -> np.ndarray:
    q: FloatArray = pin.neutral(model)
    if q_locked is None:
        return q
    if isinstance(q_locked, Mapping):
        for name, value in q_locked.items():
            if not model.existJointName(name):
                raise JointNotFound(name, list(model.names)[1:])
            jm = model.joints[model.getJointId(name)]
            if jm.nq != 1:
                raise ModelError(f"joint {name!r} has nq={jm.nq}; give the full configuration array to lock it")
            q[jm.idx_q] = float(value)
        return q
    arr = np.asarray(q_locked, dtype=float)
    if arr.shape != (model.nq,):
        raise ModelError(f"q_locked has shape {arr.shape}; the full model needs ({model.nq},)")
    return arr


def check_model(model: pin.Model, where: str = "model") -> None:
    """Refuse a Pinocchio model whose numbers are non-finite or degenerate, naming the joint or body.

    What the generated dynamics and the simulator would otherwise refuse late (a mismatch against
    Pinocchio, a typing error) or not at all (figures of ``inf`` and ``nan``), checked on the model
    itself, so in-memory models are held to it as URDFs are (:func:`lapgrasp.description.validate_urdf_root`
    checks the URDF's text first, naming links): every body's mass is finite, ``>= 0`` and at most
    :data:`~lapgrasp.description.MAX_MASS`, its centre of mass finite and its rotational inertia finite with
    entries at most :data:`~lapgrasp.description.MAX_INERTIA`; every armature finite, ``>= 0`` and at most
    that; every joint placement and the gravity finite; every unaligned joint's axis a unit vector; every
    mimic joint's multiplier of a size within :data:`~lapgrasp.description.MIMIC_MULTIPLIER_RANGE` and its
    offset at most :data:`~lapgrasp.description.MAX_MIMIC_OFFSET`.

    Args:
        model: The Pinocchio model.
        where: The description it came from, named in messages.

    Raises:
        ModelError: the first problem, naming the joint (or the joint carrying the body), the value and the fix.
    """
    names = list(model.names)
    if not np.all(np.isfinite(np.asarray(model.gravity.vector))):
        raise ModelError(f"{where}: gravity {np.asarray(model.gravity.linear).tolist()} is not finite; "
                         "give finite numbers [m/s^2]")
    for i in range(model.njoints):
        _check_body(model.inertias[i], f"{where}: the body of joint {names[i]!r}")
    for i in range(1, model.njoints):
        _check_joint(model, i, f"{where}: joint {names[i]!r}")
    lo, hi = MIMIC_MULTIPLIER_RANGE
    for jid, primary in zip(list(model.mimicking_joints), list(model.mimicked_joints), strict=True):
        ex = model.joints[jid].extract()
        scaling, offset = float(ex.scaling), float(ex.offset)
        what = f"{where}: joint {names[jid]!r} mimics {names[primary]!r} with"
        if not (math.isfinite(scaling) and lo <= abs(scaling) <= hi):
            raise ModelError(f"{what} multiplier {scaling:g}; give a multiplier of size {lo:g} to {hi:g} (a joint "
                             "that does not move is a fixed joint)")
        if not (math.isfinite(offset) and abs(offset) <= MAX_MIMIC_OFFSET):
            raise ModelError(f"{what} offset {offset:g}, not finite or beyond {MAX_MIMIC_OFFSET:g}; give the offset "
                             "in rad (revolute) or m (prismatic)")


def _check_body(inertia: pin.Inertia, what: str) -> None:
    """:func:`check_model` of one body's inertia; ``what`` names it."""
    fix = "give its links' <mass> in kg and <inertia> in kg m^2"
    mass = float(inertia.mass)
    if not (math.isfinite(mass) and 0.0 <= mass <= MAX_MASS):
        raise ModelError(f"{what} has mass {mass:g} kg, outside 0 to {MAX_MASS:g} kg; {fix}")
    lever = np.asarray(inertia.lever, dtype=float)
    if not np.all(np.isfinite(lever)):
        raise ModelError(f"{what} has its centre of mass at {lever.tolist()}, not finite; give its "
                         "<inertial><origin> in m")
    rotational = np.abs(np.asarray(inertia.inertia, dtype=float))
    if not (np.all(np.isfinite(rotational)) and np.max(rotational) <= MAX_INERTIA):
        raise ModelError(f"{what} has a rotational inertia entry of {float(np.max(rotational)):g} kg m^2, not "
                         f"finite or beyond {MAX_INERTIA:g} kg m^2; {fix}")


def _check_joint(model: pin.Model, jid: int, what: str) -> None:
    """:func:`check_model` of joint ``jid``'s placement, axis and armature; ``what`` names it."""
    placement = model.jointPlacements[jid]
    if not (np.all(np.isfinite(placement.translation)) and np.all(np.isfinite(placement.rotation))):
        raise ModelError(f"{what} has a placement that is not finite; give its <origin> xyz in m and rpy in rad")
    jm = model.joints[jid]
    axis = getattr(jm.extract(), "axis", None)  # the unaligned joints'
    if axis is not None:
        axis = np.asarray(axis, dtype=float)
        length = float(np.linalg.norm(axis))
        if not (np.all(np.isfinite(axis)) and abs(length - 1.0) <= 1e-9):
            raise ModelError(f"{what} has axis {axis.tolist()} of length {length:.3g}, not a unit vector; give its "
                             "<axis xyz> a unit vector such as '0 0 1'")
    for value in np.asarray(model.armature, dtype=float)[jm.idx_v:jm.idx_v + jm.nv]:
        if not (math.isfinite(value) and 0.0 <= value <= MAX_INERTIA):
            raise ModelError(f"{what} has armature {float(value):g}, outside 0 to {MAX_INERTIA:g} kg m^2 (or kg); "
                             "give the rotor inertia times the gear ratio squared")


#: Serialises the capture of file descriptor 2 (one process-wide resource) between threads.
_STDERR_LOCK = threading.Lock()
#: A console_bridge error line, as urdfdom prints it: ``Error:   <message>`` (then ``at line N in FILE``).
_URDFDOM_ERROR = re.compile(r"^Error:\s*(.*\S)\s*$")


@contextlib.contextmanager
def _native_stderr() -> Iterator[list[str]]:
    """The lines C and C++ code writes to file descriptor 2 while the block runs, in the list yielded.

    urdfdom (through console_bridge) prints what it cannot parse there, and builds the model anyway: a
    missing ``ixy`` costs the link its inertial. The lines are read when the block ends; what is not an error
    is printed again by :func:`_refuse_urdfdom_errors`. Without a file descriptor 2, or a temporary file,
    nothing is captured. Another thread's output to it in the meantime is captured too (and printed again).
    """
    lines: list[str] = []
    with _STDERR_LOCK, contextlib.ExitStack() as stack:
        try:
            tmp = stack.enter_context(tempfile.TemporaryFile())
            saved = os.dup(2)
        except OSError:  # no file descriptor 2 (a daemon), or no temporary folder: nothing to capture
            yield lines
            return
        with contextlib.suppress(AttributeError, OSError, ValueError):
            sys.stderr.flush()  # Python's own pending output goes out before, not into, the capture
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(tmp.read().decode("utf-8", "replace").splitlines())


def _printable(text: str) -> str:
    """``text`` with anything unprintable (control characters from a file's names) escaped."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _refuse_urdfdom_errors(source: str, printed: list[str], failure: BaseException | None = None) -> None:
    """A :class:`DescriptionError` with urdfdom's first error if it printed any, else its lines printed again.

    Args:
        source: The description, named in the message.
        printed: What was captured on file descriptor 2 (:func:`_native_stderr`).
        failure: Pinocchio's own exception, if it raised one (the refusal's cause).
    """
    errors = list(dict.fromkeys(m.group(1) for line in printed if (m := _URDFDOM_ERROR.match(line))))
    if errors:
        first = errors[0].rstrip(".")
        if len(errors) > 1 and not re.search(r"\b(link|joint)\b", first, re.IGNORECASE):
            # "inertia element missing ixy attribute": the next line names the link
            first += f" ({errors[1].rstrip('.')})"
        raise DescriptionError(f"{source}: the URDF parser (urdfdom) refuses it: {_printable(first)[:400]}; fix "
                               "that element of the URDF") from failure
    if printed and failure is None:
        print("\n".join(printed), file=sys.stderr)


#: The ``source`` of a robot built from an in-memory Pinocchio model (no description on disk).
IN_MEMORY_PREFIX = "pinocchio-model:"


def load_robot(
    source: str | Path | pin.Model | Any,
    joints: Sequence[str] | None = None,
    q_locked: np.ndarray | Mapping[str, float] | None = None,
    args: Mapping[str, object] | None = None,
    armature: Mapping[str, float] | None = None,
    package_dirs: Sequence[str | Path] = (),
) -> Robot:
    """Load a robot and reduce it to its actuated joints.

    Args:
        source: ``.xacro`` or ``.urdf`` path, ``example-robot-data:NAME``, a
            description shipped with lapgrasp (``lapgrasp``, ``section5_two_link``),
            a ``pinocchio.Model``, or a ``pinocchio.RobotWrapper`` (its visual and
            collision models come along). An in-memory model has no file: its
            runs' sidecars name it ``pinocchio-model:NAME`` and
            :meth:`SimulationResult.from_csv` needs it back as ``robot=``.
        joints: The joints to keep free, by name. ``None`` keeps every joint.
            Mimic joints follow the joint they mimic.
        q_locked: Where the other joints are locked: a mapping joint name ->
            position [rad or m], or a full-model configuration. Default:
            Pinocchio's neutral configuration.
        args: xacro arguments, for xacro sources.
        armature: Reflected rotor inertia [kg m^2] by joint name, overriding
            what the URDF's transmissions give.
        package_dirs: Folders holding the packages that ``package://PKG/...``
            mesh URIs name (``ROS_PACKAGE_PATH`` is searched too).

    Raises:
        DescriptionNotFound, DescriptionError: the source cannot be used.
        JointNotFound: a name in ``joints``, ``q_locked`` or ``armature`` is unknown.
    """
    given = source if isinstance(source, pin.Model) else getattr(source, "model", None)  # a RobotWrapper's
    if isinstance(given, pin.Model):
        if args:
            raise ModelError("xacro args apply to xacro sources, not to an in-memory Pinocchio model")
        full = given.copy()  # the caller's model is never changed
        visual = getattr(source, "visual_model", None) or pin.GeometryModel()
        collision = getattr(source, "collision_model", None) or pin.GeometryModel()
        visual, collision = visual.copy(), collision.copy()
        desc = Description(f"{IN_MEMORY_PREFIX}{full.name or 'model'}", None)
        reflected: dict[str, float] = {}
    else:
        desc = find_description(source, args, package_dirs)
        assert desc.urdf_path is not None  # a description found is a file
        path = str(desc.urdf_path)
        dirs = [str(d) for d in desc.package_dirs]
        try:
            with _native_stderr() as printed:  # urdfdom reports what it cannot parse there, and goes on
                full = pin.buildModelFromUrdf(path, mimic=True)
                visual = pin.buildGeomFromUrdf(full, path, pin.GeometryType.VISUAL, package_dirs=dirs)
                collision = pin.buildGeomFromUrdf(full, path, pin.GeometryType.COLLISION, package_dirs=dirs)
        except (RuntimeError, ValueError) as e:
            _refuse_urdfdom_errors(desc.source, printed, e)
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            hint = ("; give load_robot(..., package_dirs=[FOLDER]) with the folder that holds the package, or set "
                    "ROS_PACKAGE_PATH") if "package://" in first or "could not be found" in first else ""
            raise DescriptionError(f"{desc.source}: Pinocchio cannot build the model: {first.rstrip('.')}{hint}") \
                from e
        _refuse_urdfdom_errors(desc.source, printed)
        reflected = _armature_from_transmissions(desc.urdf_path)
    reflected.update(armature or {})
    for name, value in reflected.items():
        if not full.existJointName(name):
            raise JointNotFound(name, list(full.names)[1:])
        jm = full.joints[full.getJointId(name)]
        full.armature[jm.idx_v:jm.idx_v + jm.nv] = value
    check_model(full, desc.source)  # what the compiled back-end would refuse, refused before it is asked

    names = list(full.names)[1:]
    # A mimic joint shares its primary's idx_v and follows it: locked with it, kept with it.
    primary_of_v = {full.joints[j].idx_v: full.names[j] for j in range(1, full.njoints) if full.joints[j].nv > 0}
    for name in joints or ():
        if name not in names:
            raise JointNotFound(name, names)
    if joints is not None and len(set(joints)) != len(joints):
        raise ModelError(f"joints {list(joints)} name a joint twice")
    q_full = _full_configuration(full, q_locked)
    for name in joints or ():
        jm = full.joints[full.getJointId(name)]
        if jm.nv == 0:
            primary = primary_of_v[jm.idx_v]
            raise ModelError(f"joint {name!r} mimics {primary!r}; name {primary!r} instead")

    keep = set(names if joints is None else joints)
    to_lock = []
    for jid in range(1, full.njoints):
        jm = full.joints[jid]
        owner = primary_of_v.get(jm.idx_v) if jm.nv == 0 else full.names[jid]
        if owner not in keep:
            to_lock.append(jid)
    if to_lock:
        model, (visual, collision) = pin.buildReducedModel(full, [visual, collision], to_lock, q_full)
    else:
        model = full.copy()
    if joints is not None and model.nv == 0:
        raise ModelError(f"{desc.source}: no joint left free")
    return Robot(model.name, desc, model, model.createData(), visual, collision, full, q_full)
