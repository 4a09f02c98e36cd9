"""The closed loop, written once: a controller law, saturation, anti-windup and the plant, stepped in time.

This file is the loop's one definition. It is ordinary Python over numpy
arrays that numba's nopython mode also compiles, and it calls names that are
not defined here; each back-end binds them (:mod:`lapgrasp.loop`):

- the law (:mod:`lapgrasp.controllers.pd` gives the interface):
  ``law_acceleration``, ``law_command``, ``law_rate``, and its flags
  ``LAW_USES_MASS`` and ``LAW_USES_MOMENTUM``;
- the controller's model: ``c_rnea(c_theta, q, v, a, tau)``, ``c_crba(c_theta, q, M)``
  and ``c_momentum(c_theta, q, v, p, ctv, g)`` (``p = M v``, ``ctv = C^T v``, ``g``);
- the plant's model: ``p_aba(p_theta, q, v, tau, a)`` and ``p_jacobian(p_theta, q, J)``,
  the translational rows of the tool frame's world-aligned Jacobian.

``c_theta`` and ``p_theta`` are the two models' inertial parameters, runtime
arguments of :func:`run` passed first to every ``c_*`` and ``p_*`` call: the
generated dynamics read them (:func:`lapgrasp.codegen.inertial_parameters`),
so a controller with a scaled or mismatched model runs on the same compiled
code; the reference's bindings ignore them (they hold their Pinocchio models).

The *reference* back-end binds Pinocchio's ``rnea``, ``crba``, ``aba``,
``computeCoriolisMatrix``, ``computeGeneralizedGravity`` and
``computeFrameJacobian`` and runs this file as Python: it is the executable
definition of the loop. The *compiled* back-end binds the straight-line
dynamics generated from the same Pinocchio models (:mod:`lapgrasp.codegen`)
and compiles this file with numba. One differential test holds them equal.

Options are runtime values (:class:`lapgrasp.loop.LoopOptions` declares and
validates them), so one compiled loop per law and model serves every option:
integrator, sampled or continuous control, saturation and anti-windup,
feed-forward of a measured disturbance, joint damping and friction, and a
disturbance that is a joint torque or a force at the tool frame.
"""

import math

import numpy as np

EULER = 0
RK4 = 1
AW_NONE = 0
AW_CONDITIONAL = 1
AW_BACK_CALCULATION = 2


def control(c_theta, q, v, z, qd, vd, ad, dm, kp, kd, ki, ko, kb, lim, saturate, anti_windup, feedforward,
            a_ref, tau, p, ctv, g, M, u_raw, u, zdot):
    """The law at one state: writes the applied command ``u`` and the rate ``zdot`` of ``z``."""
    n = q.shape[0]
    law_acceleration(q, v, z, qd, vd, ad, kp, kd, ki, a_ref)  # noqa: F821 - bound by the back-end
    c_rnea(c_theta, q, v, a_ref, tau)  # noqa: F821
    if LAW_USES_MOMENTUM:  # noqa: F821
        c_momentum(c_theta, q, v, p, ctv, g)  # noqa: F821
    law_command(tau, z, ko, p, u_raw)  # noqa: F821
    for i in range(n):
        if feedforward:
            u_raw[i] = u_raw[i] - dm[i]
        x = u_raw[i]
        if saturate:  # the command before saturation is kept: anti-windup reads it
            x = lim[i] if x > lim[i] else (-lim[i] if x < -lim[i] else x)
        u[i] = x
    if z.shape[0] == 0:
        return
    if LAW_USES_MASS:  # noqa: F821
        c_crba(c_theta, q, M)  # noqa: F821
    law_rate(u, q, z, qd, ki, ko, M, p, ctv, g, zdot)  # noqa: F821
    if anti_windup == AW_CONDITIONAL:  # no integrating further into saturation
        for i in range(n):
            if (u_raw[i] - u[i]) * zdot[i] > 0:
                zdot[i] = 0.0
    elif anti_windup == AW_BACK_CALCULATION:
        for i in range(n):
            zdot[i] += kb[i] * (u[i] - u_raw[i])


def plant(p_theta, q, v, u, d, tool_force, lossy, damping, friction, inv_eps, J, dj, tau_p, a):
    """The plant's acceleration ``a`` under ``u`` and the disturbance ``d``; ``dj`` the joint torque it felt."""
    n = q.shape[0]
    if tool_force:  # J(q)^T F, the world-aligned translational Jacobian of the tool frame
        p_jacobian(p_theta, q, J)  # noqa: F821
        for i in range(n):
            dj[i] = J[0, i] * d[0] + J[1, i] * d[1] + J[2, i] * d[2]
    else:
        for i in range(n):
            dj[i] = d[i]
    for i in range(n):
        x = u[i] + dj[i]
        if lossy:
            x = x - damping[i] * v[i] - friction[i] * math.tanh(v[i] * inv_eps)
        tau_p[i] = x
    p_aba(p_theta, q, v, tau_p, a)  # noqa: F821


def run(c_theta, p_theta, x0, nz, steps, dt, integrator, ratio, ref, ref_mid, dist, dist_mid, meas,
        kp, kd, ki, ko, kb, lim, saturate, anti_windup, feedforward,
        tool_force, lossy, damping, friction, inv_eps, rec):
    """Run ``steps`` steps from ``x0 = (q, v, z)``; record ``(q, v, a, u, z, d)`` per sample into ``rec``.

    Args:
        c_theta, p_theta: The inertial parameters of the controller's and the plant's models, first
            argument of every ``c_*`` and ``p_*`` call (float64; empty for the reference back-end).
        x0: Initial ``q`` (n), ``v`` (n), ``z`` (nz), concatenated.
        nz: Size of the law's internal state.
        steps, dt: Number of plant steps and their length [s].
        integrator: :data:`EULER` (semi-implicit) or :data:`RK4`.
        ratio: 0 for a continuous-time controller, else the controller samples
            every ``ratio`` steps, holding ``u`` and advancing ``z`` by forward
            Euler over its period.
        ref, ref_mid: ``(q_d, v_d, a_d)`` per sample ``(steps + 1, 3 n)`` and at
            the midpoints ``(steps, 3 n)`` (RK4 only; may be empty otherwise).
        dist, dist_mid: The disturbance per sample and at the midpoints: a joint
            torque (n) or, with ``tool_force``, a world force (3) at the tool frame.
        meas: The measured disturbance per sample (feed-forward), ``(steps + 1, n)``.
        kp, kd, ki, ko, kb, lim: Gains, observer gain, back-calculation gain and
            effort limits per joint.
        saturate, anti_windup, feedforward, tool_force, lossy: The options.
        damping, friction, inv_eps: The plant's joint losses.
        rec: ``(steps + 1, 5 n + nz)`` records, written in place.

    Returns:
        The number of samples recorded: ``steps + 1``, or fewer if the state
        became non-finite (checked every 50 steps).
    """
    n = kp.shape[0]
    nd = 3 if tool_force else n
    q = x0[:n].copy()
    v = x0[n:2 * n].copy()
    z = x0[2 * n:2 * n + nz].copy()
    zr = z.copy()
    a_ref = np.zeros(n)
    tau = np.zeros(n)
    p = np.zeros(n)
    ctv = np.zeros(n)
    g = np.zeros(n)
    M = np.zeros((n, n))
    u_raw = np.zeros(n)
    u = np.zeros(n)
    zd = np.zeros(nz)
    J = np.zeros((3, n))
    dj = np.zeros(n)
    tau_p = np.zeros(n)
    a = np.zeros(n)
    qd = np.zeros(n)
    vd = np.zeros(n)
    ad = np.zeros(n)
    d = np.zeros(nd)
    dm = np.zeros(n)
    # RK4 stages: state, rates, the command of a continuous controller, the felt disturbance
    sq = np.zeros((3, n))
    sv = np.zeros((3, n))
    sz = np.zeros((3, nz))
    sa = np.zeros((3, n))
    szd = np.zeros((3, nz))
    su = np.zeros(n)
    sdj = np.zeros(n)
    scratch_zd = np.zeros(nz)
    sacc = np.zeros(n)
    hc = dt * max(ratio, 1)
    h2 = dt / 2
    h3 = dt / 3
    h6 = dt / 6
    count = 0
    for k in range(steps + 1):
        for i in range(n):
            qd[i] = ref[k, i]
            vd[i] = ref[k, n + i]
            ad[i] = ref[k, 2 * n + i]
        for i in range(nd):
            d[i] = dist[k, i]
        if feedforward:
            for i in range(n):
                dm[i] = meas[k, i]
        if ratio == 0:
            control(c_theta, q, v, z, qd, vd, ad, dm, kp, kd, ki, ko, kb, lim, saturate, anti_windup, feedforward,
                    a_ref, tau, p, ctv, g, M, u_raw, u, zd)
        elif k % ratio == 0:
            control(c_theta, q, v, z, qd, vd, ad, dm, kp, kd, ki, ko, kb, lim, saturate, anti_windup, feedforward,
                    a_ref, tau, p, ctv, g, M, u_raw, u, zd)
            for i in range(nz):  # record the z that produced the command being applied
                zr[i] = z[i]
                z[i] += hc * zd[i]
        plant(p_theta, q, v, u, d, tool_force, lossy, damping, friction, inv_eps, J, dj, tau_p, a)
        for i in range(n):
            rec[k, i] = q[i]
            rec[k, n + i] = v[i]
            rec[k, 2 * n + i] = a[i]
            rec[k, 3 * n + i] = u[i]
            rec[k, 4 * n + nz + i] = dj[i]
        for i in range(nz):
            rec[k, 4 * n + i] = z[i] if ratio == 0 else zr[i]
        count = k + 1
        if k == steps:
            break
        if k % 50 == 0:
            total = 0.0
            for i in range(n):
                total += q[i] + v[i]
            if not math.isfinite(total):
                break
        if integrator == EULER:
            for i in range(n):
                v[i] += dt * a[i]
                q[i] += dt * v[i]
            if ratio == 0:
                for i in range(nz):
                    z[i] += dt * zd[i]
            continue
        # classical RK4: stage s uses the previous stage's rates
        for s in range(3):
            step = dt if s == 2 else h2
            for i in range(n):
                sq[s, i] = q[i] + step * (v[i] if s == 0 else sv[s - 1, i])
                sv[s, i] = v[i] + step * (a[i] if s == 0 else sa[s - 1, i])
            if s == 2:
                for i in range(n):
                    qd[i] = ref[k + 1, i]
                    vd[i] = ref[k + 1, n + i]
                    ad[i] = ref[k + 1, 2 * n + i]
                for i in range(nd):
                    d[i] = dist[k + 1, i]
            else:
                for i in range(n):
                    qd[i] = ref_mid[k, i]
                    vd[i] = ref_mid[k, n + i]
                    ad[i] = ref_mid[k, 2 * n + i]
                for i in range(nd):
                    d[i] = dist_mid[k, i]
            if ratio == 0:
                for i in range(nz):
                    sz[s, i] = z[i] + step * (zd[i] if s == 0 else szd[s - 1, i])
                control(c_theta, sq[s], sv[s], sz[s], qd, vd, ad, dm, kp, kd, ki, ko, kb, lim, saturate, anti_windup,
                        feedforward, a_ref, tau, p, ctv, g, M, u_raw, su, scratch_zd)
                for i in range(nz):
                    szd[s, i] = scratch_zd[i]
                plant(p_theta, sq[s], sv[s], su, d, tool_force, lossy, damping, friction, inv_eps, J, sdj, tau_p, sacc)
            else:
                plant(p_theta, sq[s], sv[s], u, d, tool_force, lossy, damping, friction, inv_eps, J, sdj, tau_p, sacc)
            for i in range(n):
                sa[s, i] = sacc[i]
        for i in range(n):
            q[i] += h6 * (v[i] + sv[2, i]) + h3 * (sv[0, i] + sv[1, i])
            v[i] += h6 * (a[i] + sa[2, i]) + h3 * (sa[0, i] + sa[1, i])
        if ratio == 0:
            for i in range(nz):
                z[i] += h6 * (zd[i] + szd[2, i]) + h3 * (szd[0, i] + szd[1, i])
    return count
