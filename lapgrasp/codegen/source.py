"""The Python source of a model's dynamics: :func:`generate`."""

from __future__ import annotations

import re
from collections.abc import Sequence

import pinocchio as pin

from . import dynamics as D
from . import expr as E
from .tree import Tree, read_tree

#: Bumped whenever generated code changes for the same model: part of the cache key.
CODEGEN_VERSION = "2"

#: Columns of one frame's block of the task kinematics ``K`` beyond its Jacobian's ``nv``: the drift,
#: the position, the three columns of the rotation (:func:`kinematics_layout`).
KINEMATICS_EXTRA = 5


def kinematics_layout(nv: int) -> dict[str, int]:
    """Where the generated ``kinematics(theta, q, v, K)`` writes, in each frame's block ``K[k]`` (6 x (nv + 5)).

    - ``K[k, :, :nv]``: the LOCAL_WORLD_ALIGNED Jacobian, linear rows 0-2, angular rows 3-5;
    - ``K[k, :, drift]``: ``dJ/dt v``, the classical acceleration of the origin and the angular one at ``a = 0``;
    - ``K[k, :3, position]``: the origin in the world;
    - ``K[k, :3, rotation + c]``: column ``c`` of the frame's rotation in the world.

    Args:
        nv: The model's number of velocities.
    """
    return {"drift": nv, "position": nv + 1, "rotation": nv + 2}

#: Forward dynamics: Featherstone's ABA, or CRBA + RNEA + an unrolled L^T D L solve.
FORWARD_METHODS = ("aba", "ldlt")


def _vars(g: E.Graph, array: str, n: int) -> list[E.Expr]:
    return [g.var(array, k) for k in range(n)]


def _vector(array: str, xs: Sequence[E.Expr]) -> tuple[E.Output, ...]:
    return tuple(E.Output(f"{array}[{k}]", x) for k, x in enumerate(xs))


def _matrix(array: str, rows: Sequence[Sequence[E.Expr]]) -> tuple[E.Output, ...]:
    return tuple(E.Output(f"{array}[{r}, {c}]", x) for r, row in enumerate(rows) for c, x in enumerate(row))


def choose_forward_method(tree: Tree) -> str:
    """The forward dynamics with fewer operations: ABA or CRBA + RNEA + an L^T D L solve.

    Mimic models always take L^T D L: ABA cannot treat them. Operation counts
    (L^T D L / ABA): Section 5 plant 54 / 56, grasper wrist 94 / 90, UR5
    873 / 1279; the unrolled CRBA is cheap and shares the kinematics with RNEA,
    while ABA moves a full 6 x 6 articulated inertia through every joint.
    Measured (benchmarks/codegen.py), the 2-DOF plants run both in 26-31 ns,
    UR5 in 227 ns by L^T D L against 294 ns by ABA.

    Args:
        tree: The model's geometry.

    Returns:
        ``"aba"`` or ``"ldlt"``.
    """
    if tree.has_mimic:
        return "ldlt"
    g = E.Graph()
    theta = _vars(g, "theta", tree.n_parameters)
    q, v, tau = _vars(g, "q", tree.nq), _vars(g, "v", tree.nv), _vars(g, "tau", tree.nv)
    ops = {m: E.count_operations(_forward(tree, m, theta, q, v, tau)) for m in FORWARD_METHODS}
    return min(FORWARD_METHODS, key=lambda m: (ops[m], m != "aba"))


def _forward(tree: Tree, method: str, theta: Sequence[E.Expr], q: Sequence[E.Expr], v: Sequence[E.Expr],
             tau: Sequence[E.Expr]) -> list[E.Expr]:
    return D.aba(tree, theta, q, v, tau) if method == "aba" else D.forward_dynamics_ldlt(tree, theta, q, v, tau)


def functions(tree: Tree, forward: str | None = None) -> list[E.Function]:
    """The generated functions of ``tree``, as expression graphs.

    Args:
        tree: The model's geometry.
        forward: ``"aba"`` or ``"ldlt"`` for ``aba``; by default the one with fewer operations.

    Raises:
        ValueError: an unknown ``forward``, or ``"aba"`` on a model with mimic joints.
    """
    forward = forward or choose_forward_method(tree)
    if forward not in FORWARD_METHODS:
        raise ValueError(f"forward must be one of {FORWARD_METHODS}, got {forward!r}")
    if forward == "aba" and tree.has_mimic:
        raise ValueError("ABA cannot treat mimic joints; use forward='ldlt'")
    g = E.Graph()
    nq, nv = tree.nq, tree.nv
    theta = _vars(g, "theta", tree.n_parameters)
    q, v, a, tau = _vars(g, "q", nq), _vars(g, "v", nv), _vars(g, "a", nv), _vars(g, "tau", nv)
    zero = [0.0] * nv
    fd = _forward(tree, forward, theta, q, v, tau)
    mv = D.rnea(tree, theta, q, zero, v, gravity=False)
    ctv = D.coriolis_transpose_times(tree, theta, q, v)
    grav = D.rnea(tree, theta, q, zero, zero)
    out = [
        E.Function("rnea", ("theta", "q", "v", "a", "tau"),
                   "tau = M(q) a + C(q, v) v + g(q), armature included, as pinocchio.rnea.",
                   _vector("tau", D.rnea(tree, theta, q, v, a))),
        E.Function("crba", ("theta", "q", "M"),
                   "M(q), both triangles, armature on the diagonal, as pinocchio.crba.",
                   _matrix("M", D.crba(tree, theta, q))),
        E.Function("gravity", ("theta", "q", "g"), "g(q), as pinocchio.computeGeneralizedGravity.",
                   _vector("g", grav)),
        E.Function("nle", ("theta", "q", "v", "h"), "h = C(q, v) v + g(q), as pinocchio.nonLinearEffects.",
                   _vector("h", D.rnea(tree, theta, q, v, zero))),
        E.Function("aba", ("theta", "q", "v", "tau", "a"), f"a = M(q)^-1 (tau - h(q, v)), by {forward}.",
                   _vector("a", fd)),
        E.Function("mass_times", ("theta", "q", "v", "out"), "out = M(q) v (armature included).",
                   _vector("out", mv)),
        E.Function("coriolis_transpose_times", ("theta", "q", "v", "out"),
                   "out = C(q, v)^T v, for Pinocchio's C (dM/dt = C + C^T): the kinetic energy's gradient.",
                   _vector("out", ctv)),
        E.Function("momentum_terms", ("theta", "q", "v", "p", "ctv", "g"),
                   "p = M(q) v, ctv = C(q, v)^T v and g(q) at once, for a momentum observer.",
                   _vector("p", mv) + _vector("ctv", ctv) + _vector("g", grav)),
    ]
    for k, frame in enumerate(tree.frames):
        label = f"frame id {frame.id}"  # ids, never names: names are data
        out += [
            E.Function(f"frame_position_{k}", ("theta", "q", "p"), f"p = position of {label} in the world.",
                       _vector("p", D.frame_position(tree, frame, q))),
            E.Function(f"frame_jacobian_{k}", ("theta", "q", "J"),
                       f"J (3 x nv) = translational rows of the LOCAL_WORLD_ALIGNED Jacobian of {label}.",
                       _matrix("J", D.frame_jacobian(tree, frame, q))),
            E.Function(f"frame_classical_acceleration_{k}", ("theta", "q", "v", "a", "out"),
                       f"out = J a + dJ/dt v: the world acceleration of the origin of {label} "
                       "(pinocchio.getFrameClassicalAcceleration, LOCAL_WORLD_ALIGNED); a = 0 gives the drift.",
                       _vector("out", D.frame_classical_acceleration(tree, frame, q, v, a))),
        ]
    if tree.task:
        names = "ids " + ", ".join(str(f.id) for f in tree.task)
        lay = kinematics_layout(nv)
        outputs = []
        for k, frame in enumerate(tree.task):
            pos, R, J, drift = D.frame_kinematics(tree, frame, q, v)
            for r in range(6):
                outputs += [E.Output(f"K[{k}, {r}, {c}]", J[r][c]) for c in range(nv)]
                outputs.append(E.Output(f"K[{k}, {r}, {lay['drift']}]", drift[r]))
            for r in range(3):
                outputs.append(E.Output(f"K[{k}, {r}, {lay['position']}]", pos[r]))
                outputs += [E.Output(f"K[{k}, {r}, {lay['rotation'] + c}]", R[r][c]) for c in range(3)]
        out.append(E.Function(
            "kinematics", ("theta", "q", "v", "K"),
            f"K[k] (6 x (nv + {KINEMATICS_EXTRA})) = the kinematics of task frame k of {names}: its "
            "LOCAL_WORLD_ALIGNED Jacobian, its drift dJ/dt v, its position and rotation "
            "(lapgrasp.codegen.source.kinematics_layout).", tuple(outputs)))
    return out


def generate_from_tree(tree: Tree, forward: str | None = None) -> tuple[str, dict[str, int]]:
    """The module source and the operation count of each function.

    Args:
        tree: The model's geometry.
        forward: ``"aba"`` or ``"ldlt"`` for ``aba``; by default the one with fewer operations.
    """
    forward = forward or choose_forward_method(tree)
    fns = functions(tree, forward)
    bodies, ops = [], {}
    for fn in fns:
        body, n = E.emit(fn)
        bodies.append(body)
        ops[fn.name] = n
    frames = ", ".join(f"id {f.id}" for f in tree.frames) or "none"
    if tree.task:
        frames += "; task frames " + ", ".join(f"id {f.id}" for f in tree.task)
    joints = ", ".join(f"{j.id} {j.kind.removeprefix('JointModel')}" for j in tree.joints)
    header = E.docstring_text(
        f'Dynamics of a model of nq = {tree.nq}, nv = {tree.nv}, generated by lapgrasp.codegen '
        f"{CODEGEN_VERSION}: do not edit.\n\n"
        f"Joints (id, type): {joints}.\nFrames: {frames}.\nForward dynamics: {forward}.\n"
        f"Every function takes theta first, the {tree.n_parameters} inertial parameters (10 per body in\n"
        "Pinocchio's toDynamicParameters order, then the armature: lapgrasp.codegen.inertial_parameters),\n"
        "and writes its result into its last argument(s), float64 arrays.\n"
        "Operations per function: " + ", ".join(f"{k} {v}" for k, v in ops.items()) + ".\n"
    )
    return f'"""{header}"""\n\nimport math\n\n' + "\n\n".join(bodies), ops


def generate(model: pin.Model, frames: Sequence[str | int] = (), forward: str | None = None,
             task: Sequence[str | int] = ()) -> str:
    """Python source of straight-line, numba-compatible dynamics of ``model``.

    The module defines ``rnea(theta, q, v, a, tau)``, ``crba(theta, q, M)``,
    ``gravity(theta, q, g)``, ``nle(theta, q, v, h)``, ``aba(theta, q, v, tau, a)``,
    ``mass_times(theta, q, v, out)``, ``coriolis_transpose_times(theta, q, v, out)``,
    ``momentum_terms(theta, q, v, p, ctv, g)`` and, for the ``k``-th of ``frames``,
    ``frame_position_k(theta, q, p)``, ``frame_jacobian_k(theta, q, J)`` and
    ``frame_classical_acceleration_k(theta, q, v, a, out)`` (whose results do
    not depend on ``theta``) and, with ``task`` frames, ``kinematics(theta, q, v, K)``
    (:func:`kinematics_layout`). Each writes into its output array(s); inputs are
    float64 arrays of size ``nq`` (``q``) or ``nv``; ``M`` is ``nv x nv``, ``J``
    is ``3 x nv``; ``theta`` is :func:`inertial_parameters` of the model (or of
    any model of the same geometry: the source depends only on the joints, their
    placements and axes, the mimic maps, gravity and the frames).

    Conventions are Pinocchio's: ``rnea`` adds ``armature * a`` and ``crba``
    has the armature on its diagonal, so ``rnea(q, v, a) = M(q) a + nle(q, v)``.

    Args:
        model: A Pinocchio model of revolute, prismatic, continuous and mimic joints.
        frames: Frame names or ids to generate kinematics of.
        forward: ``"aba"`` or ``"ldlt"``; by default the one with fewer operations
            (:func:`choose_forward_method`).
        task: Frame names or ids of the task kinematics (``kinematics``): one function for them all.

    Raises:
        UnsupportedJoint: naming the first joint of another type.
    """
    return generate_from_tree(read_tree(model, frames, task), forward)[0]


_DEF = re.compile(r"^def (\w+)\(", re.M)
_OP = re.compile(r"^    t\d+ = ", re.M)


def operation_counts(source: str) -> dict[str, int]:
    """Arithmetic operations (and cos/sin calls) of each function of a generated ``source``.

    Args:
        source: A module written by :func:`generate`.
    """
    counts: dict[str, int] = {}
    starts = [(m.group(1), m.start()) for m in _DEF.finditer(source)] + [("", len(source))]
    for (name, start), (_, end) in zip(starts, starts[1:], strict=False):
        counts[name] = len(_OP.findall(source, start, end))
    return counts
