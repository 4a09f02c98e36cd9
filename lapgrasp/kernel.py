"""The closed-loop step kernel: the simulator's inner loop, unrolled per joint.

numpy spends about 0.7 us dispatching each operation on a small array, while
Python adds two floats in a few tens of nanoseconds. For the few joints of a
grasper the loop is therefore written in plain floats, one variable per joint,
and only the two Pinocchio calls per step (RNEA for the controller, ABA for
the plant) see arrays. Writing that by hand for every joint count,
controller, integrator and option would multiply the code, so the kernel's
source is generated from the controller's :class:`~lapgrasp.controllers.Law`
(the same elementwise expressions its numpy ``evaluate`` compiles), the way
the standard library's dataclasses generate ``__init__``. The generated
source is kept on the kernel (``kernel.source``) for reading and debugging.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:  # pragma: no cover
    from .controllers import Controller, Law

#: Symbols of a law that are per-joint vectors: each becomes ``name{i}``.
VECTOR_SYMBOLS = ("q", "v", "z", "qd", "vd", "ad", "tau", "kp", "kd", "ki", "ko", "u", "r", "Mv", "CTv", "g")
_SYMBOL = re.compile(r"\b(" + "|".join(VECTOR_SYMBOLS) + r")\b")


def scalar_expression(expr: str, i: int, prefix: dict[str, str] | None = None) -> str:
    """``expr`` (elementwise, over vector symbols) for joint ``i`` in scalar names.

    ``prefix`` renames state symbols for an integrator stage (``q`` -> ``s2q``).
    """
    prefix = prefix or {}
    return _SYMBOL.sub(lambda m: f"{prefix.get(m.group(1), '')}{m.group(1)}{i}", expr)


@dataclass(frozen=True)
class KernelSpec:
    """What a kernel is generated for."""

    n: int
    nz: int
    rk4: bool
    ratio: int  # 0: continuous-time controller, else samples every `ratio` steps
    lossy: bool
    saturate: bool
    feedforward: bool
    anti_windup: str | None = None
    tool_force: bool = False  # the disturbance is a force at a frame, mapped through J(q)^T per stage


class _Writer:
    def __init__(self) -> None:
        self.lines: list[str] = []
        self.depth = 0

    def __call__(self, line: str = "") -> None:
        self.lines.append("    " * self.depth + line if line else "")



def _names(base: str, n: int, prefix: str = "") -> list[str]:
    return [f"{prefix}{base}{i}" for i in range(n)]


def _tuple(names: list[str]) -> str:
    return ", ".join(names) + ("," if len(names) == 1 else "")


class Kernel:
    """A generated closed-loop loop for one controller, plant and set of options.

    Call it with the precomputed inputs; it returns the recorded samples.
    """

    def __init__(self, controller: Controller, spec: KernelSpec, plant_model: pin.Model, tool_frame_id: int = 0):
        from .model import forward_dynamics_function

        self.spec = spec
        self.source, code = _compiled(controller.law, spec)
        g = controller.gains
        namespace: dict[str, Any] = {
            "math": math, "np": np, "rnea": pin.rnea, "aba": forward_dynamics_function(plant_model),
            "crba": pin.crba, "coriolis": pin.computeCoriolisMatrix, "gravity": pin.computeGeneralizedGravity,
            "jacobian": pin.computeFrameJacobian, "world": pin.LOCAL_WORLD_ALIGNED, "fid": tool_frame_id,
            "cmodel": controller.model, "cdata": controller.model.createData(),
            "pmodel": plant_model, "pdata": plant_model.createData(),
        }
        for i in range(spec.n):
            namespace[f"kp{i}"], namespace[f"kd{i}"], namespace[f"ki{i}"] = (
                float(g.kp[i]), float(g.kd[i]), float(g.ki[i]))
            namespace[f"lim{i}"] = float(controller.limit[i]) if controller.limit is not None else math.inf
            namespace[f"b{i}"] = float(plant_model.damping[i])
            namespace[f"f{i}"] = float(plant_model.friction[i])
            namespace[f"kb{i}"] = float(controller.kb[i]) if i < controller.nz else 0.0
            namespace[f"ko{i}"] = float(controller.ko[i])
        from .model import FRICTION_VELOCITY_SCALE

        namespace["inv_eps"] = 1.0 / FRICTION_VELOCITY_SCALE
        exec(code, namespace)  # noqa: S102
        self._run = namespace["run"]

    def __call__(self, steps: int, dt: float, x0: list[float], ref: list, ref_mid: list, dist: list,
                 dist_mid: list, meas: list) -> list[tuple[float, ...]]:
        """Run ``steps`` steps from ``x0 = q + v + z``.

        Args:
            ref, ref_mid: Per step, ``qd + vd + ad`` at t_k and t_k + dt/2 (tuples of floats).
            dist, dist_mid: Per step, the disturbance at t_k and t_k + dt/2: joint
                torques, or with ``spec.tool_force`` the world-frame force [N] at
                the frame ``tool_frame_id``.
            meas: Per step, the measured disturbance (feedforward only).

        Returns:
            The records ``q + v + a + u + z + d`` per sample (``d`` the joint
            torque of the disturbance): fewer than
            ``steps + 1`` if the state became non-finite.
        """
        return self._run(steps, dt, x0, ref, ref_mid, dist, dist_mid, meas)


@lru_cache(maxsize=64)
def _compiled(law: Law, spec: KernelSpec) -> tuple[str, Any]:
    source = generate_source(law, spec)
    return source, compile(source, f"<lapgrasp kernel n={spec.n}>", "exec")


def generate_source(law: Law, spec: KernelSpec) -> str:
    """Python source of ``run(...)`` for ``law`` under ``spec``."""
    n, nz = spec.n, spec.nz
    w = _Writer()
    q, v, z = _names("q", n), _names("v", n), _names("z", nz)
    qd, vd, ad = _names("qd", n), _names("vd", n), _names("ad", n)
    # constants and functions as keyword defaults: locals are the fastest names to read
    consts = ["rnea", "aba", "crba", "coriolis", "gravity", "jacobian", "world", "fid",
              "cmodel", "cdata", "pmodel", "pdata", "np", "math", "inv_eps"]
    consts += [f"{c}{i}" for i in range(n) for c in ("kp", "kd", "ki", "ko", "lim", "b", "f", "kb")]
    w("def run(steps, dt, x0, ref, ref_mid, dist, dist_mid, meas, *, " + ", ".join(f"{c}={c}" for c in consts) + "):")
    w.depth += 1
    w(f"{_tuple(q + v + z)} = x0")
    w("qa = np.empty(" + str(n) + "); va = np.empty(" + str(n) + "); ar = np.empty(" + str(n) + ")")
    w("ta = np.empty(" + str(n) + ")")
    # Pinocchio reads the arrays; the loop writes them through memoryviews, which store a float in half
    # the time numpy's item assignment takes
    w("qw = memoryview(qa); vw = memoryview(va); arw = memoryview(ar); taw = memoryview(ta)")
    w("h = dt; h2 = dt / 2; h3 = dt / 3; h6 = dt / 6")
    w("hc = dt * " + str(max(spec.ratio, 1)))
    w("out = []; push = out.append; isfinite = math.isfinite")
    w(f"{_tuple(_names('u', n))} = {_tuple(['0.0'] * n)}")
    if nz:
        w(f"{_tuple(_names('zr', nz))} = {_tuple(z)}")
    w("for k in range(steps + 1):")
    w.depth += 1
    w(f"{_tuple(qd + vd + ad)} = ref[k]")
    nd = 3 if spec.tool_force else n
    w(f"{_tuple(_names('d', nd))} = dist[k]")
    if spec.feedforward:
        w(f"{_tuple(_names('dm', n))} = meas[k]")

    def load(prefix: str) -> None:
        for i in range(n):
            w(f"qw[{i}] = {prefix}q{i}; vw[{i}] = {prefix}v{i}")

    def control(p: str) -> None:
        """The controller at the state named ``{p}q0``...: sets ``{p}u{i}`` and ``{p}zd{i}``."""
        pre = {"q": p, "v": p, "z": p, "u": p}
        for i in range(n):
            w(f"arw[{i}] = {scalar_expression(law.a_ref, i, pre)}")
        w(f"{_tuple(_names('tau', n))} = rnea(cmodel, cdata, qa, va, ar).tolist()")
        if law.momentum:  # p = M v, C^T v and g of the controller's model; r = ko (p - w)
            w("M = crba(cmodel, cdata, qa).tolist(); C = coriolis(cmodel, cdata, qa, va).tolist()")
            w(f"{_tuple(_names('g', n))} = gravity(cmodel, cdata, qa).tolist()")
            for i in range(n):
                w(f"Mv{i} = " + " + ".join(f"M[{min(i, j)}][{max(i, j)}] * {p}v{j}" for j in range(n)))
                w(f"CTv{i} = " + " + ".join(f"C[{j}][{i}] * {p}v{j}" for j in range(n)))
                w(f"r{i} = ko{i} * (Mv{i} - {p}z{i})")
        for i in range(n):
            u = scalar_expression(law.u, i, pre)
            if spec.feedforward:
                u = f"({u}) - dm{i}"
            if spec.saturate:  # keep the command before saturation: anti-windup reads it
                w(f"{p}ur{i} = {u}")
                w(f"{p}u{i} = lim{i} if {p}ur{i} > lim{i} else (-lim{i} if {p}ur{i} < -lim{i} else {p}ur{i})")
            else:
                w(f"{p}u{i} = {u}")
        if law.zdot is not None:
            for i in range(nz):
                w(f"{p}zd{i} = {scalar_expression(law.zdot, i, pre)}")
        elif law.zdot_mass is not None:
            w("M = crba(cmodel, cdata, qa).tolist()")
            for i in range(nz):
                w(f"x{i} = {scalar_expression(law.zdot_mass, i, pre)}")
            for i in range(nz):  # Pinocchio 3's crba fills the upper triangle only: M[min][max]
                w(f"{p}zd{i} = " + " + ".join(f"M[{min(i, j)}][{max(i, j)}] * x{j}" for j in range(nz)))
        for i in range(nz if spec.anti_windup else 0):
            if spec.anti_windup == "conditional":  # no integrating further into saturation
                w(f"if ({p}ur{i} - {p}u{i}) * {p}zd{i} > 0: {p}zd{i} = 0.0")
            else:  # back-calculation
                w(f"{p}zd{i} += kb{i} * ({p}u{i} - {p}ur{i})")

    def plant(p: str, u_prefix: str, d: str) -> None:
        """ABA at the state named ``{p}q0``...: sets ``{p}a{i}``; a tool force's torque is ``{p}dj{i}``."""
        if spec.tool_force:  # J(q)^T F with the translational rows of the frame's world-aligned Jacobian
            w("J = jacobian(pmodel, pdata, qa, fid, world).tolist()")
            for i in range(n):
                w(f"{p}dj{i} = J[0][{i}] * {d}0 + J[1][{i}] * {d}1 + J[2][{i}] * {d}2")
        torque = f"{p}dj" if spec.tool_force else d
        for i in range(n):
            tau = f"{u_prefix}u{i} + {torque}{i}"
            if spec.lossy:
                tau += f" - b{i} * {p}v{i} - f{i} * math.tanh({p}v{i} * inv_eps)"
            w(f"taw[{i}] = {tau}")
        w(f"{_tuple(_names('a', n, p))} = aba(pmodel, pdata, qa, va, ta).tolist()")

    continuous = spec.ratio == 0
    load("")
    if continuous:
        control("")
    else:
        w(f"if k % {spec.ratio} == 0:")
        w.depth += 1
        control("")
        for i in range(nz):  # a sampled controller's integral: forward Euler over its period
            w(f"zr{i} = z{i}; z{i} += hc * zd{i}")
        w.depth -= 1
    plant("", "", "d")
    # record the z that produced the command being applied
    zrec = z if continuous else _names("zr", nz)
    felt = _names("dj" if spec.tool_force else "d", n)  # the disturbance torque at this sample
    w(f"push(({', '.join(q + v + _names('a', n) + _names('u', n) + zrec + felt)},))")
    w("if k == steps:")
    w("    break")
    w(f"if k % 50 == 0 and not isfinite({' + '.join(q + v)}):")
    w("    break")

    if not spec.rk4:
        for i in range(n):
            w(f"v{i} += h * a{i}; q{i} += h * v{i}")
        if continuous:
            for i in range(nz):
                w(f"z{i} += h * zd{i}")
    else:
        w(f"{_tuple(_names('qdm', n) + _names('vdm', n) + _names('adm', n))} = ref_mid[k]")
        w(f"{_tuple(_names('dmid', nd))} = dist_mid[k]")
        w(f"{_tuple(_names('qdn', n) + _names('vdn', n) + _names('adn', n))} = ref[k + 1]")
        w(f"{_tuple(_names('dnext', nd))} = dist[k + 1]")
        # classical RK4: stage s uses the previous stage's rates
        for stage, step, prev, when, dvar in (("s2", "h2", "", "m", "dmid"), ("s3", "h2", "s2", "m", "dmid"),
                                              ("s4", "h", "s3", "n", "dnext")):
            for i in range(n):
                w(f"{stage}q{i} = q{i} + {step} * {prev}v{i}; {stage}v{i} = v{i} + {step} * {prev}a{i}")
            if continuous:
                for i in range(nz):
                    w(f"{stage}z{i} = z{i} + {step} * {prev}zd{i}")
                for i in range(n):  # the reference at this stage's time
                    w(f"qd{i} = qd{when}{i}; vd{i} = vd{when}{i}; ad{i} = ad{when}{i}")
            load(stage)
            if continuous:
                control(stage)
            plant(stage, stage if continuous else "", dvar)
        for i in range(n):
            w(f"q{i} += h6 * (v{i} + s4v{i}) + h3 * (s2v{i} + s3v{i})")
            w(f"v{i} += h6 * (a{i} + s4a{i}) + h3 * (s2a{i} + s3a{i})")
        if continuous:
            for i in range(nz):
                w(f"z{i} += h6 * (zd{i} + s4zd{i}) + h3 * (s2zd{i} + s3zd{i})")
    w.depth -= 1
    w("return out")
    return "\n".join(w.lines) + "\n"
