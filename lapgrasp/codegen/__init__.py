"""Straight-line dynamics generated from a Pinocchio model, compiled with numba.

``generate(model)`` writes the Python source of a model's RNEA, CRBA,
gravity, nonlinear effects, forward dynamics, ``M v``, ``C^T v`` and frame
kinematics with the loops over joints unrolled and the model's geometry
(joint types, axes, placements, mimic maps, gravity, frames) folded in; the
inertial parameters (10 per body and the armature, :func:`inertial_parameters`)
are a runtime argument ``theta``, first of every function, so a scaled or
mismatched model of the same geometry runs on the same compiled code.
``compile_dynamics(model)`` compiles it once per machine and geometry
(numba's cache) and checks it against Pinocchio, which stays the oracle
(:func:`verify`)::

    dyn = compile_dynamics(robot.model, frames=["tip"])
    theta = inertial_parameters(robot.model)
    dyn.rnea(theta, q, v, a, tau)          # writes tau
    dyn.rnea(inertial_parameters(robot.scaled(1.3).model), q, v, a, tau)  # no new compile
    dyn.frame("tip").jacobian(theta, q, J)

Conventions are Pinocchio's, armature included: ``rnea`` adds
``armature * a``, ``crba``'s diagonal holds the armature, so
``rnea(q, v, a) = M(q) a + nle(q, v)`` with that ``M``. ``C`` is any matrix
with ``dM/dt = C + C^T`` and ``C v = nle - g`` (Pinocchio's
``computeCoriolisMatrix``): ``C^T v`` is the same for all of them.
"""

from ..exceptions import CacheWarning, CodegenMismatch, UnsupportedJoint
from .build import compile_dynamics, default_cache_dir
from .compiled import CompiledDynamics, CompiledFrame
from .oracle import TOLERANCE, verify
from .source import CODEGEN_VERSION, choose_forward_method, generate, operation_counts
from .tree import PER_BODY, inertial_parameters

__all__ = [
    "CODEGEN_VERSION",
    "TOLERANCE",
    "CacheWarning",
    "CodegenMismatch",
    "PER_BODY",
    "CompiledDynamics",
    "CompiledFrame",
    "UnsupportedJoint",
    "choose_forward_method",
    "compile_dynamics",
    "default_cache_dir",
    "generate",
    "inertial_parameters",
    "operation_counts",
    "verify",
]
