"""The straightforward closed loop the benchmark measures lapgrasp's kernel against.

Computed torque with acceleration-level integral action, semi-implicit Euler,
written as one would first write it with numpy: CRBA and nonLinearEffects for
the law, ABA for the plant. It is a baseline for timing, and a second,
independent implementation of the closed loop for the benchmark's check.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from lapgrasp.model import forward_dynamics_function


def straightforward_loop(robot, gains, q_ref, v_ref, a_ref, d, dt):
    """Positions along the run, shape ``(len(q_ref), nv)``."""
    model = robot.model
    cdata, pdata = model.createData(), model.createData()
    q, v, z = q_ref[0].copy(), v_ref[0].copy(), np.zeros(robot.nv)
    damping = np.asarray(model.damping)
    forward = forward_dynamics_function(model)  # aba, or a solve where aba refuses mimic joints
    out = np.empty_like(q_ref)
    for k in range(len(q_ref)):
        out[k] = q
        e = q_ref[k] - q
        M = pin.crba(model, cdata, q)  # Pinocchio 4 fills both triangles
        h = pin.nonLinearEffects(model, cdata, q, v)
        u = M @ (a_ref[k] + gains.kd * (v_ref[k] - v) + gains.kp * e + gains.ki * z) + h
        a = forward(model, pdata, q, v, u + d[k] - damping * v)
        v = v + dt * a
        q = q + dt * v
        z = z + dt * e
    return out
