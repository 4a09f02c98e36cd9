"""Inertial parameters: Property 2's regressor, the base parameters, models from parameters, payloads.

The paper's Property 2: the dynamics are linear in the inertial parameters,
``M(q) a + C(q, v) v + g(q) = Y(q, v, a) theta``. lapgrasp's parameter vector
(:func:`physical_parameters`) is that of the generated dynamics
(:func:`lapgrasp.codegen.inertial_parameters`: the 10 dynamic parameters of
each body, m, m c and the rotational inertia about the joint frame's origin,
then the armature of each joint) followed by the URDF's joint losses, the
viscous damping and the Coulomb friction of each joint, which are linear in
their parameters too: the torque a plant needs is
``Y theta = rnea(q, v, a) + D v + F tanh(v / eps)`` (``eps`` the friction's
smoothing, :data:`lapgrasp.model.FRICTION_VELOCITY_SCALE`).

- :func:`modified_regressor` is ``Y(q, v, v_r, a_r)`` with
  ``Y theta = M(q) a_r + C(q, v) v_r + g(q)``, the regressor an adaptive law
  needs (Slotine and Li): Pinocchio's ``computeJointTorqueRegressor(q, v, a)``
  has ``v`` in both places, and ``C(q, v) v_r`` is its symmetric bilinear form,
  so three of its calls give it by polarization.
- :class:`BaseParameters` reduces ``theta`` to the identifiable combinations
  (a QR decomposition of sampled regressors, in ``theta``'s column order):
  ``Y theta = Y[:, index] theta_b`` with ``theta_b = theta[index] + beta theta[rest]``.
- :func:`model_with_parameters` is a Pinocchio model of the same geometry
  with other parameters (an estimate, a payload).
- :class:`Payload` is a rigid load held by a frame from a time on.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, cast

import numpy as np
import pinocchio as pin
import scipy.linalg

from .codegen import PER_BODY, inertial_parameters
from .exceptions import FrameNotFound, ModelError, ScenarioError
from .model import FRICTION_VELOCITY_SCALE
from .schema import Key, read_keys

if TYPE_CHECKING:
    from ._typing import FloatArray

#: Names of the 10 dynamic parameters of a body, in Pinocchio's order.
BODY_PARAMETERS = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


def parameter_names(model: pin.Model) -> list[str]:
    """The names of :func:`physical_parameters`' entries, in its order.

    ``joint.m``, ``joint.mcx``, ... for each body, then ``joint.armature``, ``joint.damping`` and
    ``joint.friction`` per velocity index.

    Args:
        model: The Pinocchio model.
    """
    names = [f"{model.names[j]}.{p}" for j in range(1, model.njoints) for p in BODY_PARAMETERS]
    by_v = {model.joints[j].idx_v: model.names[j] for j in range(1, model.njoints) if model.joints[j].nv == 1}
    return names + [f"{by_v.get(i, f'v{i}')}.{kind}" for kind in ("armature", "damping", "friction")
                    for i in range(model.nv)]


def physical_parameters(model: pin.Model, inertial: np.ndarray | None = None) -> np.ndarray:
    """The regressor's parameter vector: :func:`inertial_parameters` (or ``inertial``), damping, friction.

    Args:
        model: The Pinocchio model, with its joints' damping and friction.
        inertial: The bodies' and armature's parameters, or ``None`` (the model's own).
    """
    theta = inertial_parameters(model) if inertial is None else np.asarray(inertial, float)
    return np.concatenate([theta, np.asarray(model.damping, float), np.asarray(model.friction, float)])


def _refuse_mimic(model: pin.Model, what: str) -> None:
    if any(model.joints[j].nv == 0 for j in range(1, model.njoints)):
        raise ModelError(f"{what} needs a model without mimic joints (Pinocchio's regressor refuses them); "
                         "lock the mimic joint and its primary, or drop them from [robot] joints")


def full_regressor(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``Y(q, v, a)`` over :func:`physical_parameters`.

    Pinocchio's regressor, then ``diag(a)`` for the armature, ``diag(v)`` for the damping and
    ``diag(tanh(v / eps))`` for the friction.

    Args:
        model: The Pinocchio model.
        data: Its data, as workspace.
        q: The configuration [rad].
        v: The velocity [rad/s].
        a: The acceleration [rad/s^2].
    """
    Y = pin.computeJointTorqueRegressor(model, data, q, v, a)
    v = np.asarray(v, float)
    return np.hstack([Y, np.diag(np.asarray(a, float)), np.diag(v), np.diag(np.tanh(v / FRICTION_VELOCITY_SCALE))])


def modified_regressor(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, v_r: np.ndarray,
                       a_r: np.ndarray) -> np.ndarray:
    """``Y(q, v, v_r, a_r)`` with ``Y theta = M(q) a_r + C(q, v) v_r + g(q) + D v_r + F tanh(v / eps)``.

    Shape ``(nv, 10 nb + 3 nv)`` (:func:`physical_parameters`). ``C`` is Pinocchio's
    ``computeCoriolisMatrix`` (the Christoffel one, ``M' = C + C^T``): ``C(q, v) w`` is symmetric in
    ``v`` and ``w``, so with Pinocchio's ``R = computeJointTorqueRegressor``,
    ``R(q, 0, a_r) + (R(q, v + v_r, 0) - R(q, v - v_r, 0)) / 4`` is its rigid-body part. The damping
    multiplies ``v_r`` (it then adds ``D s`` of damping to the sliding dynamics); the friction reads the
    measured ``v``.

    Args:
        model: The Pinocchio model, without mimic joints.
        data: Its data, as workspace.
        q: The configuration [rad].
        v: The measured velocity [rad/s].
        v_r: The reference velocity [rad/s].
        a_r: The reference acceleration [rad/s^2].

    Raises:
        ModelError: the model has mimic joints.
    """
    _refuse_mimic(model, "the modified regressor")
    zero = np.zeros(model.nv)
    v, v_r = np.asarray(v, float), np.asarray(v_r, float)
    R = (pin.computeJointTorqueRegressor(model, data, q, zero, a_r)
         + 0.25 * (pin.computeJointTorqueRegressor(model, data, q, v + v_r, zero)
                   - pin.computeJointTorqueRegressor(model, data, q, v - v_r, zero)))
    return np.hstack([R, np.diag(np.asarray(a_r, float)), np.diag(v_r), np.diag(np.tanh(v / FRICTION_VELOCITY_SCALE))])


def model_with_parameters(model: pin.Model, theta: np.ndarray) -> pin.Model:
    """A copy of ``model`` whose bodies and armature carry ``theta`` (:func:`inertial_parameters`'s layout).

    Args:
        model: The Pinocchio model whose geometry to keep.
        theta: The bodies' and armature's parameters.

    Raises:
        ModelError: ``theta`` has the wrong size or a non-finite entry, or a body has zero mass and a
            non-zero first moment (no rigid body has that).
    """
    theta = np.asarray(theta, dtype=float)
    size = PER_BODY * (model.njoints - 1) + model.nv
    if theta.shape != (size,) or not np.all(np.isfinite(theta)):
        raise ModelError(f"a parameter vector of this model is {size} finite numbers; got shape {theta.shape}")
    out = model.copy()
    for j in range(1, model.njoints):
        pi = theta[PER_BODY * (j - 1):PER_BODY * j]
        if pi[0] == 0.0 and np.any(pi[1:4] != 0.0):
            raise ModelError(f"body of joint {model.names[j]!r} has zero mass and first moment {pi[1:4]}")
        out.inertias[j] = pin.Inertia.FromDynamicParameters(pi) if pi[0] != 0.0 else pin.Inertia(
            0.0, np.zeros(3), np.array([[pi[4], pi[5], pi[7]], [pi[5], pi[6], pi[8]], [pi[7], pi[8], pi[9]]]))
    out.armature = theta[PER_BODY * (model.njoints - 1):].copy()
    return out


@dataclass(frozen=True)
class BaseParameters:
    """The identifiable combinations of a model's parameters (its base parameters).

    ``Y(q, v, a) theta == Y(q, v, a)[:, index] @ base(theta)`` for every state, with
    ``base(theta) = theta[index] + beta @ theta[rest]``, ``theta`` the :func:`physical_parameters`
    (with the joint losses out, when they are not parameters, their columns fold nowhere).

    Attributes:
        index: The independent columns of ``theta`` (sorted), ``p_b`` of them.
        rest: The other columns.
        beta: ``(p_b, len(rest))``: how the rest fold into the base parameters.
        names: A readable name per base parameter (its own column, ``+`` the columns folded in).
        condition: The condition number of the sampled regressor's independent columns.
    """

    index: np.ndarray
    rest: np.ndarray
    beta: np.ndarray
    names: tuple[str, ...]
    condition: float

    @classmethod
    def of(cls, model: pin.Model, samples: int = 64, seed: int = 0, tol: float = 1e-8, *,
           losses: bool | None = None) -> BaseParameters:
        """The base parameters of ``model`` from ``samples`` random states (a QR decomposition).

        Configurations are drawn within the joint limits (where finite, else in [-pi, pi]),
        velocities and accelerations from a standard normal, all from ``seed``. The QR decomposition
        keeps the columns in ``theta``'s order, so a column is independent when it is not a combination
        of the columns before it (``|R_jj| > tol`` times the largest): each body's own parameters come
        before the armature, which folds into the rotational inertia it adds to.

        Args:
            model: The Pinocchio model, without mimic joints.
            samples: The number of random states.
            seed: The seed of the states.
            tol: A column is independent when ``|R_jj|`` exceeds this times the largest.
            losses: Whether the joints' damping and friction are parameters (default: when the model has
                any); without them, their columns are left out.

        Raises:
            ModelError: the model has mimic joints, or its regressor is zero.
        """
        _refuse_mimic(model, "the base parameters")
        rng = np.random.default_rng(seed)
        data = model.createData()
        lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -math.pi)
        hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, math.pi)
        rows = [full_regressor(model, data, rng.uniform(lo, hi), rng.standard_normal(model.nv),
                               rng.standard_normal(model.nv)) for _ in range(samples)]
        W = np.vstack(rows)
        if losses is None:
            losses = bool(np.any(model.damping) or np.any(model.friction))
        if not losses:
            W[:, W.shape[1] - 2 * model.nv:] = 0.0
        R = scipy.linalg.qr(W, mode="r")[0]
        diag = np.abs(np.diag(R))
        if not diag.size or diag.max() == 0:
            raise ModelError("the model's regressor is zero: no parameter acts on any joint")
        index = np.flatnonzero(diag > tol * diag.max())
        rest = np.setdiff1d(np.arange(W.shape[1]), index)
        beta = np.linalg.lstsq(W[:, index], W[:, rest], rcond=None)[0] if rest.size else np.zeros((index.size, 0))
        beta[np.abs(beta) < 1e-10] = 0.0
        names = parameter_names(model)
        readable = []
        for b, col in enumerate(index):
            folded = [f"{beta[b, r]:+.6g} {names[c]}" for r, c in enumerate(rest) if beta[b, r] != 0.0]
            readable.append(" ".join([names[col], *folded]))
        return cls(index, rest, beta, tuple(readable), float(np.linalg.cond(W[:, index])))

    @property
    def size(self) -> int:
        """``p_b``, the number of base parameters."""
        return int(self.index.size)

    def base(self, theta: np.ndarray) -> np.ndarray:
        """``theta[index] + beta @ theta[rest]``: the base parameters of the full ``theta``.

        Args:
            theta: The full parameters (:func:`physical_parameters`' layout).
        """
        theta = np.asarray(theta, float)
        return cast("FloatArray", theta[self.index] + self.beta @ theta[self.rest])

    def complete(self, theta_b: np.ndarray, like: np.ndarray) -> np.ndarray:
        """A full ``theta`` with base parameters ``theta_b``, keeping ``like``'s unidentifiable columns.

        ``base(complete(theta_b, like)) == theta_b``: the dynamics are those of ``theta_b``, and the
        columns no motion can tell apart keep the values of ``like`` (the URDF's, say).

        Args:
            theta_b: The base parameters.
            like: A full ``theta`` whose unidentifiable columns to keep.
        """
        like = np.asarray(like, float)
        out = like.copy()
        out[self.index] = np.asarray(theta_b, float) - self.beta @ like[self.rest]
        return out


def inertia_matrix(value: Sequence[float] | Sequence[Sequence[float]], where: str) -> np.ndarray:
    """A 3 x 3 rotational inertia [kg m^2] from 6 numbers (Ixx, Ixy, Iyy, Ixz, Iyz, Izz) or a 3 x 3 list.

    Args:
        value: The 6 numbers, or 3 rows of 3 [kg m^2].
        where: What it is, for the messages.

    Raises:
        ModelError: the wrong shape, a non-finite entry, an asymmetric matrix, a negative eigenvalue, or
            principal moments that break the triangle inequality (no rigid body has them).
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape == (6,):
        xx, xy, yy, xz, yz, zz = arr
        arr = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)):
        raise ModelError(f"{where} must be 6 numbers (Ixx, Ixy, Iyy, Ixz, Iyz, Izz) or a 3 x 3 matrix [kg m^2]")
    if not np.allclose(arr, arr.T, rtol=0, atol=1e-12 * max(1.0, np.abs(arr).max())):
        raise ModelError(f"{where} is not symmetric: {arr.tolist()}")
    eig = np.linalg.eigvalsh(arr)
    scale = max(float(np.abs(eig).max()), 1e-300)
    if eig[0] < -1e-12 * scale:
        raise ModelError(f"{where} is not positive semi-definite: eigenvalues {eig.tolist()} [kg m^2]")
    if eig[0] + eig[1] < eig[2] * (1 - 1e-9):
        raise ModelError(f"{where}'s principal moments {eig.tolist()} break the triangle inequality "
                         "(I1 + I2 >= I3): no rigid body has them")
    return arr


@dataclass(frozen=True)
class Payload:
    """A rigid load that a frame holds from ``t0`` on (the jaws grasping a needle or tissue).

    Attributes:
        mass: [kg] > 0.
        com: Its centre of mass in the frame [m].
        inertia: Its rotational inertia about the centre of mass, in the frame's axes [kg m^2]
            (zero: a point mass).
        frame: The frame that holds it (``tip``; a Panda's flange).
        t0: When it is grasped [s]: the plant's model changes then; the controller's does not.
    """

    mass: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[tuple[float, ...], ...] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    frame: str = "tip"
    t0: float = 0.0
    #: Its keys in a scenario's ``[payload]`` (``inertia`` or ``box``, not both).
    KEYS: ClassVar[dict[str, Key]] = {
        "mass": Key("its mass, > 0", "kg", kind="number"),
        "com": Key("its centre of mass in the frame", "m", [0.0, 0.0, 0.0], "xyz"),
        "inertia": Key("its inertia about the com in the frame's axes: 3 rows of 3, or [ixx, ixy, iyy, ixz, iyz, "
                       "izz] (absent: a point mass)", "kg m^2", None, "inertia"),
        "box": Key("instead of inertia: a solid box of these sides (x, y, z) about the com", "m", None, "xyz"),
        "frame": Key("the frame that holds it", "", "tip", "text"),
        "t0": Key("when it is grasped", "s", 0.0, "number"),
    }

    @classmethod
    def from_table(cls, table: Mapping[str, Any], section: str = "payload") -> Payload:
        """The payload a scenario's ``[payload]`` describes: a point mass, a box, or a mass with its inertia.

        Args:
            table: The ``[payload]`` table read.
            section: The table's name, for the messages.

        Raises:
            ScenarioError: an unknown, missing or ill-formed key; ModelError: a payload it cannot be.
        """
        if "inertia" in table and "box" in table:
            raise ScenarioError(f"[{section}] give inertia or box, not both")
        kwargs = read_keys(section, cls.KEYS, table, 3)
        kwargs["com"] = tuple(kwargs["com"])
        box = kwargs.pop("box")
        if box is not None:
            kwargs.pop("inertia")
            return cls.box(kwargs.pop("mass"), box, **kwargs)
        if kwargs["inertia"] is None:  # a point mass
            kwargs.pop("inertia")
        return cls(kwargs.pop("mass"), **kwargs)

    def __post_init__(self) -> None:
        for name in ("mass", "t0"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise ModelError(f"payload {name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not self.mass > 0:
            raise ModelError(f"payload mass must be > 0 kg, got {self.mass:g}")
        if not isinstance(self.frame, str) or not self.frame:
            raise ModelError(f"payload frame must be a frame name, got {self.frame!r}")
        try:
            com = np.asarray(self.com, float)
        except (TypeError, ValueError):
            com = np.zeros(0)
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise ModelError(f"payload com must be 3 finite numbers [m] in the frame, got {self.com!r}")
        inertia_matrix(self.inertia, "payload inertia")
        if not self.t0 >= 0:
            raise ModelError(f"payload t0 must be >= 0 s, got {self.t0:g}")
        object.__setattr__(self, "com", tuple(float(c) for c in com))
        object.__setattr__(self, "inertia", tuple(tuple(float(x) for x in row)
                                                  for row in inertia_matrix(self.inertia, "payload inertia")))

    @classmethod
    def box(cls, mass: float, size: Sequence[float], **kw: Any) -> Payload:
        """A solid box of ``size`` (x, y, z) [m] about its centre.

        Args:
            mass: [kg] > 0.
            size: The sides (x, y, z) [m], >= 0.
            **kw: The other fields of :class:`Payload` (``com``, ``frame``, ``t0``).

        Raises:
            ModelError: the sides are not 3 numbers >= 0, or a payload it cannot be.
        """
        try:
            sides = np.asarray(size, dtype=float)
        except (TypeError, ValueError):
            sides = np.zeros(0)
        if sides.shape != (3,) or not np.all(np.isfinite(sides) & (sides >= 0)):
            raise ModelError(f"a payload box is 3 sides >= 0 m (x, y, z), got {size!r}")
        lx, ly, lz = sides
        k = mass / 12.0
        inertia = np.diag([k * (ly**2 + lz**2), k * (lx**2 + lz**2), k * (lx**2 + ly**2)])
        return cls(mass, inertia=tuple(map(tuple, inertia)), **kw)

    def parameters_in(self, model: pin.Model) -> np.ndarray:
        """The change of ``model``'s ``theta`` the payload makes: on the body of the frame's parent joint.

        Args:
            model: The Pinocchio model that has the frame.

        Raises:
            FrameNotFound: no such frame. ModelError: the frame is fixed to the world (nothing would feel it).
        """
        if not model.existFrame(self.frame):
            raise FrameNotFound(self.frame, [f.name for f in model.frames])
        frame = model.frames[model.getFrameId(self.frame)]
        joint = frame.parentJoint if hasattr(frame, "parentJoint") else frame.parent
        if joint == 0:
            raise ModelError(f"payload frame {self.frame!r} is fixed to the world in this model: no joint would "
                             "feel the payload; hold it by a frame on a moving link")
        held = frame.placement.act(pin.Inertia(self.mass, np.array(self.com), np.array(self.inertia)))
        delta = np.zeros(PER_BODY * (model.njoints - 1) + model.nv)
        delta[PER_BODY * (joint - 1):PER_BODY * joint] = held.toDynamicParameters()
        return delta

    def theta_with(self, model: pin.Model) -> np.ndarray:
        """``model``'s parameters with the payload held.

        Args:
            model: The Pinocchio model that has the frame.
        """
        theta: FloatArray = inertial_parameters(model) + self.parameters_in(model)
        return theta


def stacked_regressor(model: pin.Model, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                      columns: np.ndarray | slice | None = None) -> np.ndarray:
    """:func:`full_regressor` of every sample ``(T, n)``, stacked into ``(T n, columns)`` (identification's W).

    Args:
        model: The Pinocchio model.
        q: The configurations ``(T, n)`` [rad].
        v: The velocities ``(T, n)`` [rad/s].
        a: The accelerations ``(T, n)`` [rad/s^2].
        columns: The regressor's columns to keep, or ``None`` (all).
    """
    data = model.createData()
    cols = slice(None) if columns is None else columns
    return np.vstack([full_regressor(model, data, qk, vk, ak)[:, cols] for qk, vk, ak in zip(q, v, a, strict=True)])
