"""Straight-line dynamics generated from a Pinocchio model, compiled with numba.

``generate(model)`` writes the Python source of a model's RNEA, CRBA,
gravity, nonlinear effects, forward dynamics, ``M v``, ``C^T v`` and frame
kinematics with the loops over joints unrolled and the model's constants
folded in; ``compile_dynamics(model)`` compiles it once per machine (numba's
cache) and checks it against Pinocchio, which stays the oracle
(:func:`verify`)::

    dyn = compile_dynamics(robot.model, frames=["tip"])
    dyn.rnea(q, v, a, tau)          # writes tau
    dyn.frame("tip").jacobian(q, J)

Conventions are Pinocchio's, armature included: ``rnea`` adds
``armature * a``, ``crba``'s diagonal holds the armature, so
``rnea(q, v, a) = M(q) a + nle(q, v)`` with that ``M``. ``C`` is any matrix
with ``dM/dt = C + C^T`` and ``C v = nle - g`` (Pinocchio's
``computeCoriolisMatrix``): ``C^T v`` is the same for all of them.
"""

from ..exceptions import CodegenMismatch, UnsupportedJoint
from .build import CodegenCacheWarning, CompiledDynamics, CompiledFrame, compile_dynamics, default_cache_dir
from .oracle import TOLERANCE, verify
from .source import CODEGEN_VERSION, choose_forward_method, generate, operation_counts

__all__ = [
    "CODEGEN_VERSION",
    "TOLERANCE",
    "CodegenCacheWarning",
    "CodegenMismatch",
    "CompiledDynamics",
    "CompiledFrame",
    "UnsupportedJoint",
    "choose_forward_method",
    "compile_dynamics",
    "default_cache_dir",
    "generate",
    "operation_counts",
    "verify",
]
