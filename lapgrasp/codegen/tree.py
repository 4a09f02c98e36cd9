"""The kinematic tree of a Pinocchio model, read into constants for code generation.

Each joint of the model becomes a :class:`Joint`: its parent, its placement in
the parent's frame, its axis, and how its coordinate is read from ``q`` and
``v``. The tree is the model's geometry only: the inertial parameters (each
body's inertia, the armature) are not part of it but a runtime vector,
:func:`inertial_parameters`, so models that differ only in them share one
generated module. A mimic joint (Pinocchio 4's ``JointModelMimic``,
with ``nq = nv = 0`` in a reduced model) reads the coordinate of the joint it
mimics: ``theta = scaling * q[idx_q] + offset``, ``theta' = scaling * v[dof]``,
and adds ``scaling`` times its generalized force to that joint's.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
import pinocchio as pin

from ..exceptions import FrameNotFound, ModelError, UnsupportedJoint

if TYPE_CHECKING:
    from .._typing import ArrayLike, FloatArray

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

#: Joint types with one coordinate, and whether they turn (else slide). Their axes come from Pinocchio.
_ONE_DOF = {
    "JointModelRX": True, "JointModelRY": True, "JointModelRZ": True, "JointModelRevoluteUnaligned": True,
    "JointModelPX": False, "JointModelPY": False, "JointModelPZ": False, "JointModelPrismaticUnaligned": False,
}
#: Continuous joints: ``q`` holds (cos, sin) of the angle, ``v`` its rate.
_UNBOUNDED = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ", "JointModelRevoluteUnboundedUnaligned")
_MIMICKED_TYPE = re.compile(r"Mimicking joint type:\s*(\w+)")

#: Entries of a placement's rotation this close to -1, 0 or 1 are taken as exact: URDF's rpy = pi/2 gives
#: cos(pi/2) = 6e-17, which would otherwise cost a multiplication per use and change nothing above 1e-16.
SNAP = 4 * np.finfo(float).eps

#: Inertial parameters per body, in Pinocchio's ``Inertia.toDynamicParameters`` order:
#: m, m c_x, m c_y, m c_z, Ixx, Ixy, Iyy, Ixz, Iyz, Izz (rotational inertia about the joint frame's origin).
PER_BODY = 10


def inertial_parameters(model: pin.Model) -> FloatArray:
    """The runtime inputs ``theta`` of the generated dynamics of ``model``.

    For joints 1 .. njoints - 1 in order, the 10 dynamic parameters of the body
    the joint carries (``model.inertias[i].toDynamicParameters()``: m, m c,
    and the rotational inertia about the joint frame's origin, Ixx, Ixy,
    Iyy, Ixz, Iyz, Izz, in the joint frame), then the armature per velocity
    index (nv). A float64 array of ``10 (njoints - 1) + nv``.

    Args:
        model: The Pinocchio model.

    Raises:
        ModelError: a non-finite inertial parameter or armature.
    """
    parts = [np.asarray(model.inertias[i].toDynamicParameters(), dtype=float).ravel() for i in range(1, model.njoints)]
    parts.append(np.asarray(model.armature, dtype=float).ravel())
    out = np.ascontiguousarray(np.concatenate(parts), dtype=float)
    if not np.all(np.isfinite(out)):
        raise ModelError("the model has a non-finite inertial parameter or armature")
    return out


@dataclass(frozen=True)
class Joint:
    """One joint of the tree, with the body it carries.

    Attributes:
        id: Pinocchio's joint index.
        name: Pinocchio's joint name.
        kind: Pinocchio's short name of the type (``JointModelMimic<JointModelRY>`` for a mimic).
        parent: Its parent's joint index (0 for the world).
        rotation, translation: The joint's placement in its parent's frame (translation [m]).
        revolute: Whether it turns about ``axis`` (else it slides along it).
        axis: The unit axis of its motion, in its own frame.
        unbounded: A continuous joint, ``q[idx_q:idx_q + 2]`` = (cos, sin).
        idx_q, dof: Where its coordinate is read in ``q`` and ``v``.
        scaling, offset: 1 and 0, or a mimic joint's affine map of the coordinate.

    Its body's inertial parameters are ``theta[10 (id - 1):10 id]`` (:func:`inertial_parameters`).
    """

    id: int
    name: str
    kind: str
    parent: int
    rotation: Mat3
    translation: Vec3
    revolute: bool
    axis: Vec3
    unbounded: bool
    idx_q: int
    dof: int
    scaling: float
    offset: float

    @property
    def mimic(self) -> bool:
        """Whether it is a mimic joint."""
        return self.kind.startswith("JointModelMimic")

    @property
    def s_linear(self) -> Vec3:
        """The linear part of its motion subspace S: ``axis`` for a prismatic joint, else zero."""
        return (0.0, 0.0, 0.0) if self.revolute else self.axis

    @property
    def s_angular(self) -> Vec3:
        """The angular part of its motion subspace S: ``axis`` for a revolute joint, else zero."""
        return self.axis if self.revolute else (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Frame:
    """A frame to generate kinematics of: its name and id, its joint, its placement there.

    Attributes:
        id: Pinocchio's frame id.
        name: Pinocchio's frame name.
        joint: The index of the joint it is attached to (its ``parentJoint``).
        rotation: Its orientation in that joint's frame, a 3 x 3 matrix by rows.
        translation: Its position in that joint's frame [m].
    """

    id: int
    name: str
    joint: int
    rotation: Mat3
    translation: Vec3


@dataclass(frozen=True)
class Tree:
    """The model's geometry: joints in Pinocchio's order (parents first), sizes, gravity, frames.

    Attributes:
        name: The model's name.
        nq, nv: The model's configuration and velocity sizes.
        joints: Its joints, in Pinocchio's order (the world, index 0, is not one).
        gravity: The model's gravity, ``(linear, angular)`` [m/s^2, rad/s^2].
        frames: The frames to generate kinematics of, in the order asked.
        task: The frames of the task kinematics (one generated ``kinematics`` function over all of them),
            default none.
    """

    name: str
    nq: int
    nv: int
    joints: tuple[Joint, ...]
    gravity: tuple[Vec3, Vec3]  # linear, angular
    frames: tuple[Frame, ...]
    #: The frames of the task kinematics (one generated ``kinematics`` function over all of them).
    task: tuple[Frame, ...] = ()

    @property
    def n_parameters(self) -> int:
        """The length of ``theta``: 10 per body, then the armature (nv)."""
        return PER_BODY * len(self.joints) + self.nv

    def body_parameters(self, j: Joint) -> slice:
        """Where joint ``j``'s body is in ``theta``.

        Args:
            j: A joint of the tree.
        """
        return slice(PER_BODY * (j.id - 1), PER_BODY * j.id)

    @property
    def armature_offset(self) -> int:
        """Where the armature starts in ``theta``."""
        return PER_BODY * len(self.joints)

    def joint(self, jid: int) -> Joint:
        """The joint of Pinocchio index ``jid``.

        Args:
            jid: The joint's Pinocchio index (1 .. njoints - 1).
        """
        return self.joints[jid - 1]

    @property
    def has_mimic(self) -> bool:
        """Whether any joint is a mimic joint."""
        return any(j.mimic for j in self.joints)

    def chain(self, jid: int) -> list[Joint]:
        """The joints from ``jid`` up to the root, ``jid`` first.

        Args:
            jid: The Pinocchio index of the joint to start from (0, the world, gives none).
        """
        out = []
        while jid > 0:
            j = self.joint(jid)
            out.append(j)
            jid = j.parent
        return out


def _snap(x: float) -> float:
    for exact in (-1.0, 0.0, 1.0):
        if abs(x - exact) <= SNAP:
            return exact
    return float(x)


def _mat(a: ArrayLike, *, snap: bool = False) -> Mat3:
    rows = np.asarray(a, dtype=float).tolist()  # Python floats, the same values (read on every bind: kept cheap)
    return cast(Mat3, tuple(tuple(_snap(x) if snap else x for x in row) for row in rows))  # a 3 x 3 matrix


def _vec(a: ArrayLike) -> Vec3:
    return tuple(np.asarray(a, dtype=float).ravel().tolist())


def _motion_axis(model: pin.Model, jid: int, scaling: float = 1.0, q: FloatArray | None = None) -> tuple[Vec3, Vec3]:
    """The joint's motion subspace S (linear, angular) in its frame, as Pinocchio computes it.

    It is computed at ``q``, by default the neutral configuration.
    """
    jm = model.joints[jid]
    jd = jm.createData()
    jm.calc(jd, pin.neutral(model) if q is None else q)
    s = np.asarray(jd.S, dtype=float).ravel() / scaling
    return _vec(s[:3]), _vec(s[3:])


def _exactly_unit(axis: Vec3) -> Vec3:
    if not abs(math.sqrt(sum(x * x for x in axis)) - 1.0) <= 1e-12:
        raise ModelError(f"a joint axis {axis} is not of unit length")
    return axis


def read_tree(model: pin.Model, frames: Iterable[str | int] = (), task: Iterable[str | int] = ()) -> Tree:
    """The :class:`Tree` of ``model``, with the frames of ``frames`` and those of the task kinematics.

    Args:
        model: The (reduced) Pinocchio model.
        frames: Frame names or ids to generate kinematics of.
        task: Frame names or ids of the task kinematics (one generated function for them all).

    Raises:
        UnsupportedJoint: a joint type other than revolute, prismatic, continuous or a mimic of those.
        FrameNotFound: an unknown frame name.
    """
    mimicked = dict(zip(list(model.mimicking_joints), list(model.mimicked_joints), strict=True))
    neutral = pin.neutral(model)
    joints = []
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        name = model.names[jid]
        kind = jm.shortname()
        scaling, offset, idx_q, dof, unbounded = 1.0, 0.0, jm.idx_q, jm.idx_v, False
        if kind == "JointModelMimic":
            inner = _MIMICKED_TYPE.search(str(jm.extract()))
            inner_kind = inner.group(1) if inner else "unknown"
            kind = f"JointModelMimic<{inner_kind}>"
            if inner_kind not in _ONE_DOF:
                raise UnsupportedJoint(name, kind, f"it mimics a {inner_kind}")
            ex = jm.extract()
            scaling, offset = float(ex.scaling), float(ex.offset)
            if scaling == 0.0:
                raise UnsupportedJoint(name, kind, "its scaling is 0 (lock it as a fixed joint instead)")
            primary = model.joints[mimicked[jid]]
            idx_q, dof = primary.idx_q, primary.idx_v
            revolute = _ONE_DOF[inner_kind]
        elif kind in _ONE_DOF:
            revolute = _ONE_DOF[kind]
        elif kind in _UNBOUNDED:
            revolute, unbounded = True, True
        else:
            raise UnsupportedJoint(name, kind)
        lin, ang = _motion_axis(model, jid, scaling, neutral)
        axis = _exactly_unit(ang if revolute else lin)
        if any(x != 0.0 for x in (lin if revolute else ang)):
            raise UnsupportedJoint(name, kind, "its motion mixes rotation and translation")
        placement = model.jointPlacements[jid]
        joints.append(Joint(
            id=jid, name=name, kind=kind, parent=int(model.parents[jid]),
            rotation=_mat(placement.rotation, snap=True), translation=_vec(placement.translation),
            revolute=revolute, axis=axis, unbounded=unbounded, idx_q=int(idx_q), dof=int(dof),
            scaling=scaling, offset=offset,
        ))
    return Tree(
        name=model.name, nq=model.nq, nv=model.nv, joints=tuple(joints),
        gravity=(_vec(model.gravity.linear), _vec(model.gravity.angular)),
        frames=_frames(model, frames), task=_frames(model, task),
    )


def _frames(model: pin.Model, frames: Iterable[str | int]) -> tuple[Frame, ...]:
    """The :class:`Frame` of each name or id in ``frames``."""
    wanted = []
    for f in frames:
        if isinstance(f, (int, np.integer)):
            if not 0 <= int(f) < model.nframes:
                raise FrameNotFound(str(f), [fr.name for fr in model.frames])
            fid = int(f)
        else:
            if not model.existFrame(f):
                raise FrameNotFound(f, [fr.name for fr in model.frames])
            fid = model.getFrameId(f)
        fr = model.frames[fid]
        wanted.append(Frame(id=fid, name=fr.name, joint=int(fr.parentJoint), rotation=_mat(fr.placement.rotation),
                            translation=_vec(fr.placement.translation)))
    return tuple(wanted)
