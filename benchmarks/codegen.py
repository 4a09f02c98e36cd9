"""Micro-benchmark of lapgrasp.codegen: generated, compiled dynamics against Pinocchio.

For each plant: the operation counts of the generated functions, the cold
compile time (into a fresh cache folder), the load time of a later process
(a fresh interpreter, numba already imported), ns per call of the generated
rnea / crba / aba from Python and inside a numba loop against pin.rnea and
pin.aba called from Python, the us per step of a compiled 20,000-step
computed-torque PD loop, and the largest relative error of every function
against Pinocchio (lapgrasp.codegen.verify), on the model and on the model
scaled by 1.3 (its own inertial parameters, the same compiled code; "scaled
model s" is what getting that code for it costs in this process).

    python benchmarks/codegen.py [--plants section5 wrist grasper ur5 panda] [--steps 20000]

Not part of ``make bench``: it compiles every plant from scratch (about a
minute on one core).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import lapgrasp  # noqa: E402
from lapgrasp.codegen import compile_dynamics, generate, inertial_parameters, verify  # noqa: E402
from lapgrasp.model import forward_dynamics_function  # noqa: E402

PLANTS = {  # name -> (source, joints, frame)
    "section5": ("section5_two_link", None, "tip"),
    "wrist": ("lapgrasp", ["wrist_pitch", "wrist_yaw"], "tip"),
    "grasper": ("lapgrasp", None, "tip"),
    "ur5": ("example-robot-data:ur5", None, "tool0"),
    "panda": ("example-robot-data:panda", None, "panda_hand_tcp"),
}

_LOAD = """
import sys, time
import numba  # imported before the clock starts: its import is the same for every plant
import lapgrasp
from lapgrasp.codegen import compile_dynamics
source, joints, frame, folder = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
robot = lapgrasp.load_robot(source, joints=joints.split(",") if joints else None).scaled(1.3)  # another model
t0 = time.perf_counter()
dyn = compile_dynamics(robot.model, frames=[frame], cache_dir=folder, verify=False)
print(f"{time.perf_counter() - t0:.4f} {dyn.loaded_from_cache}")
"""


def _load_seconds(source, joints, frame, folder) -> tuple[float, bool]:
    run = subprocess.run([sys.executable, "-c", _LOAD, source, ",".join(joints or []), frame, str(folder)],
                         env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True, text=True, check=True)
    seconds, loaded = run.stdout.split()
    return float(seconds), loaded == "True"


def _loops(rnea, crba, aba):
    import numba

    @numba.njit(nogil=True)
    def per_call(kind, theta, q, v, a, reps):  # q moves a little each call so nothing is hoisted out of the loop
        n = v.shape[0]
        out = np.empty(n)
        M = np.empty((n, n))
        acc = 0.0
        for _ in range(reps):
            q[0] += 1e-12
            if kind == 0:
                rnea(theta, q, v, a, out)
                acc += out[0]
            elif kind == 1:
                crba(theta, q, M)
                acc += M[0, 0]
            else:
                aba(theta, q, v, a, out)
                acc += out[0]
        return acc

    @numba.njit(nogil=True)
    def closed_loop(theta, q0, v0, q_ref, v_ref, a_ref, kp, kd, dt, q_out):
        """Computed-torque PD on the exact model, semi-implicit Euler: u = rnea(q, v, a_ref + kp e + kd e'),
        a = aba(q, v, u)."""
        n = v0.shape[0]
        q, v = q0.copy(), v0.copy()
        cmd, u, a = np.empty(n), np.empty(n), np.empty(n)
        for k in range(q_ref.shape[0]):
            for i in range(n):
                cmd[i] = a_ref[k, i] + kp[i] * (q_ref[k, i] - q[i]) + kd[i] * (v_ref[k, i] - v[i])
            rnea(theta, q, v, cmd, u)
            aba(theta, q, v, u, a)
            for i in range(n):
                v[i] += dt * a[i]
                q[i] += dt * v[i]
        q_out[:] = q

    return per_call, closed_loop


def _best_ns(fn, number) -> float:
    return min(timeit.repeat(fn, number=number, repeat=15)) / number * 1e9


def _reference(robot, steps, dt):
    lo, hi = robot.lower, robot.upper
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    mid, amp = (lo + hi) / 2, np.minimum(0.2, 0.1 * (hi - lo))
    w = 2 * np.pi * 0.5 * (1 + np.arange(robot.nv) / robot.nv)
    t = np.arange(steps)[:, None] * dt
    return mid + amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w**2 * np.sin(w * t)


def bench(name, steps, folder):
    import numba

    source, joints, frame = PLANTS[name]
    robot = lapgrasp.load_robot(source, joints=joints)
    model, data, nv = robot.model, robot.model.createData(), robot.nv
    t0 = time.perf_counter()
    generate(model, frames=[frame])
    gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    dyn = compile_dynamics(model, frames=[frame], cache_dir=folder, verify=False)
    cold = time.perf_counter() - t0
    load, loaded = _load_seconds(source, joints, frame, folder)
    errors = verify(model, dyn, samples=50, seed=1)
    scaled = robot.scaled(1.3).model
    t0 = time.perf_counter()
    same = compile_dynamics(scaled, frames=[frame], cache_dir=folder, verify=False)
    scaled_seconds = time.perf_counter() - t0
    assert same.key == dyn.key
    scaled_errors = verify(scaled, dyn, samples=50, seed=1)
    theta = inertial_parameters(model)

    rng = np.random.default_rng(0)
    q = robot.sample_configurations(1, 0)[0]
    v, a = rng.normal(size=nv), rng.normal(size=nv)
    tau, M, acc = np.empty(nv), np.empty((nv, nv)), np.empty(nv)
    dyn.rnea(theta, q, v, a, tau)
    forward = forward_dynamics_function(model)
    row = {
        "plant": name, "nv": nv, "forward": dyn.forward,
        "ops rnea": dyn.operations["rnea"], "ops crba": dyn.operations["crba"], "ops aba": dyn.operations["aba"],
        "ops step": dyn.operations["rnea"] + dyn.operations["aba"], "generate s": gen, "cold compile s": cold,
        "warm load s": load, "loaded": loaded, "scaled model s": scaled_seconds, "theta size": theta.size,
        "rnea py ns": _best_ns(lambda: dyn.rnea(theta, q, v, a, tau), 5000),
        "crba py ns": _best_ns(lambda: dyn.crba(theta, q, M), 5000),
        "aba py ns": _best_ns(lambda: dyn.aba(theta, q, v, tau, acc), 5000),
        "pin.rnea ns": _best_ns(lambda: pin.rnea(model, data, q, v, a), 5000),
        "pin.crba ns": _best_ns(lambda: pin.crba(model, data, q), 5000),
        ("pin.aba ns" if forward is pin.aba else "pin solve ns"): _best_ns(lambda: forward(model, data, q, v, tau),
                                                                            5000),
    }
    per_call, closed_loop = _loops(dyn.rnea, dyn.crba, dyn.aba)
    timed = {"rnea": (per_call, 0), "crba": (per_call, 1), f"aba ({dyn.forward})": (per_call, 2)}
    if not robot.has_mimic_joints:  # the other forward method, compiled in memory for comparison
        other = "aba" if dyn.forward == "ldlt" else "ldlt"
        ns: dict = {}
        exec(generate(model, forward=other), ns)  # noqa: S102
        timed[f"aba ({other})"] = (_loops(dyn.rnea, dyn.crba, numba.njit(nogil=True, error_model="numpy")(
            ns["aba"]))[0], 2)
    reps, best = 20000, dict.fromkeys(timed, np.inf)
    for fn, kind in timed.values():
        fn(kind, theta, q.copy(), v, tau, 10)  # compile
    for _ in range(30):  # interleaved short runs, the best of each: a shared machine preempts long ones
        for label, (fn, kind) in timed.items():
            t0 = time.perf_counter()
            fn(kind, theta, q.copy(), v, tau, reps)
            best[label] = min(best[label], (time.perf_counter() - t0) / reps * 1e9)
    row.update({f"{label} jit ns": ns_ for label, ns_ in best.items()})
    dt = 1e-3
    q_ref, v_ref, a_ref = _reference(robot, steps, dt)
    kp, kd = np.full(nv, 100.0), np.full(nv, 20.0)
    q_end = np.empty(nv)
    closed_loop(theta, q_ref[0].copy(), v_ref[0].copy(), q_ref[:10], v_ref[:10], a_ref[:10], kp, kd, dt, q_end)
    best = min(timeit.repeat(lambda: closed_loop(theta, q_ref[0] + 0.01, v_ref[0].copy(), q_ref, v_ref, a_ref, kp,
                                                 kd, dt, q_end), number=1, repeat=15))
    row["loop us/step"] = best / steps * 1e6
    row["loop final error"] = float(np.abs(q_end - q_ref[-1]).max())
    # the same loop through Pinocchio from Python, for scale (2,000 steps at most)
    qq, vv = q_ref[0] + 0.01, v_ref[0].copy()
    python_steps = min(2000, steps)
    t0 = time.perf_counter()
    for k in range(python_steps):
        u = pin.rnea(model, data, qq, vv, a_ref[k] + kp * (q_ref[k] - qq) + kd * (v_ref[k] - vv))
        vv = vv + dt * forward(model, data, qq, vv, u)
        qq = qq + dt * vv
    row["pin python loop us/step"] = (time.perf_counter() - t0) / python_steps * 1e6
    row["errors"] = errors
    row["scaled errors"] = scaled_errors
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", nargs="+", default=list(PLANTS), choices=list(PLANTS))
    parser.add_argument("--steps", type=int, default=20000)
    args = parser.parse_args(argv)
    import numba

    t0 = time.perf_counter()
    numba.njit(lambda x: x + 1)(1)
    print(f"numba {numba.__version__}, pinocchio {pin.__version__}; numba's first jit {time.perf_counter() - t0:.2f} s",
          flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="lapgrasp-codegen-bench-") as folder:
        for name in args.plants:
            row = bench(name, args.steps, Path(folder))
            rows.append(row)
            errors, scaled_errors = row.pop("errors"), row.pop("scaled errors")
            print(f"\n{name}:")
            for k, v in row.items():
                print(f"  {k:24s} {v:.4g}" if isinstance(v, float) else f"  {k:24s} {v}")
            print("  largest relative error against Pinocchio (the model; the model scaled by 1.3):")
            for k, v in errors.items():
                print(f"    {k:44s} {v:.1e}  {scaled_errors[k]:.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
