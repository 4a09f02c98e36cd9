"""What :func:`lapgrasp.codegen.compile_dynamics` returns: a geometry's compiled functions, by name.

Below both the compiler (:mod:`lapgrasp.codegen.build`) and its check against Pinocchio
(:mod:`lapgrasp.codegen.oracle`), which the compiler runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..exceptions import FrameNotFound

#: A compiled generated function (numba's dispatcher, or a
#: :class:`lapgrasp.codegen.build.CheckedOnFirstCall`): it writes its
#: result into its last argument(s), float64 arrays, and returns None.
Compiled = Callable[..., None]


@dataclass(frozen=True)
class CompiledFrame:
    """The compiled kinematics of one frame.

    Attributes:
        name, id: The frame's name and Pinocchio index.
        position: ``position(theta, q, p)``: ``p`` (3) = the frame's origin in the world.
        jacobian: ``jacobian(theta, q, J)``: ``J`` (3 x nv) = the translational rows of its
            LOCAL_WORLD_ALIGNED Jacobian.
        classical_acceleration: ``classical_acceleration(theta, q, v, a, out)``: ``out`` (3) =
            ``J a + dJ/dt v``, the world acceleration of its origin (the drift at ``a = 0``).

    ``theta`` is taken for uniformity with the dynamics; kinematics do not read it.
    """

    name: str
    id: int
    position: Compiled
    jacobian: Compiled
    classical_acceleration: Compiled


@dataclass(frozen=True)
class CompiledDynamics:
    """A model geometry's generated dynamics, compiled. Every function writes into its last argument(s).

    Every function takes first ``theta``, the inertial parameters
    (:func:`lapgrasp.codegen.inertial_parameters` of the model, or of any model
    of the same geometry: a scaled one, one with a payload), ``n_parameters``
    float64 values.

    Attributes:
        name, nq, nv: The model's name and sizes.
        n_parameters: The length of ``theta``.
        rnea: ``rnea(theta, q, v, a, tau)``: ``tau = M(q) a + C(q, v) v + g(q)``, armature included.
        crba: ``crba(theta, q, M)``: the full symmetric ``M(q)`` (``nv x nv``), armature on the diagonal.
        gravity: ``gravity(theta, q, g)``: ``g(q)``.
        nle: ``nle(theta, q, v, h)`` with ``h = C(q, v) v + g(q)``.
        aba: ``aba(theta, q, v, tau, a)``: forward dynamics, by ``forward``.
        mass_times: ``mass_times(theta, q, v, out)``: ``M(q) v``.
        coriolis_transpose_times: ``coriolis_transpose_times(theta, q, v, out)``: ``C(q, v)^T v``.
        momentum_terms: ``momentum_terms(theta, q, v, p, ctv, g)``: the three terms of a momentum
            observer at once.
        frames: The compiled frames, in the order asked; ``frame_ids`` their ids.
        forward: How ``aba`` is computed: ``"aba"`` (the articulated-body algorithm) or ``"ldlt"``
            (CRBA + RNEA + an L^T D L solve).
        kinematics, task_frame_ids: The task kinematics of the task frames, and their ids.
        source: The generated module's source.
        path: Its file (``None`` when compiled in memory).
        key: The cache key (a hash of the source, numba's version and the generator's).
        operations: The operation count of each function, by name.
        loaded_from_cache: Whether numba loaded every function instead of compiling it.
        seconds: How long import and compilation (or loading) took [s].
    """

    name: str
    nq: int
    nv: int
    n_parameters: int
    rnea: Compiled = field(repr=False)
    crba: Compiled = field(repr=False)
    gravity: Compiled = field(repr=False)
    nle: Compiled = field(repr=False)
    aba: Compiled = field(repr=False)
    mass_times: Compiled = field(repr=False)
    coriolis_transpose_times: Compiled = field(repr=False)
    momentum_terms: Compiled = field(repr=False)
    frames: tuple[CompiledFrame, ...]
    forward: str
    #: ``kinematics(theta, q, v, K)`` of the task frames (``K`` (frames, 6, nv + 5),
    #: :func:`lapgrasp.codegen.source.kinematics_layout`), or ``None`` without task frames.
    kinematics: Compiled | None = field(repr=False)
    task_frame_ids: tuple[int, ...]
    source: str = field(repr=False)
    path: Path | None
    key: str
    operations: dict[str, int] = field(repr=False)
    loaded_from_cache: bool
    seconds: float

    @property
    def frame_ids(self) -> tuple[int, ...]:
        """The Pinocchio ids of the compiled frames, in their order."""
        return tuple(f.id for f in self.frames)

    @property
    def frame_names(self) -> tuple[str, ...]:
        """The names of the compiled frames, in their order."""
        return tuple(f.name for f in self.frames)

    def frame(self, which: str | int) -> CompiledFrame:
        """The compiled frame of that name or Pinocchio id.

        Args:
            which: The frame's name or Pinocchio id.

        Raises:
            FrameNotFound: not one of the frames compiled.
        """
        for f in self.frames:
            if which in (f.name, f.id):
                return f
        raise FrameNotFound(str(which), self.frame_names)
