"""lapgrasp benchmarks: `make bench` prints one table, every figure measured in this run.

For each plant, the computed-torque law with integral action (triple pole at
5 rad/s) tracks a small sinusoid around the middle of the joint range against
a constant 0.01 N m torque, at dt = 1 ms:

- simulate(): the public call on the compiled back-end, end to end (reference
  and disturbance sampled, the loop run, the result assembled), warm (after a
  first call that compiles or loads the loop), semi-implicit Euler (the
  headline) and RK4;
- loop: the compiled loop alone, ``lapgrasp.loop.run(...)`` called with the
  very arguments simulate() passed it;
- reference: ``backend="reference"``, the same loop as Python on Pinocchio;
- straightforward: the closed loop written plainly on Pinocchio
  (benchmarks/straightforward.py), checked to give simulate()'s trajectory;
- C++ rnea+aba: Pinocchio's rneaInParallel + abaInParallel on one thread over
  a large batch, per column: the two algorithms of an Euler step without Python
  around them (n/a where ABA refuses mimic joints);
- batch: simulate_batch on the compiled back-end, per point-step, at N = 1,
  1,000 and 10,000 (long runs for small N, shorter for large N: the header says
  how long);
- cold / warm: seconds the first simulate() of a fresh process spends beyond
  a warm call, with an empty cache (compiling the loop and the dynamics) and
  with the cache filled (loading them).

Then a study of gain sets through run_study, and the targets, each met or not
on this run's figures. Timings are the best of several repeats (the machine
may be shared); ratios are taken between figures of this run only.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from straightforward import straightforward_loop  # noqa: E402

import lapgrasp  # noqa: E402
from lapgrasp import loop  # noqa: E402
from lapgrasp.batch import simulate_batch  # noqa: E402
from lapgrasp.controllers import ComputedTorqueIntegral, Gains  # noqa: E402
from lapgrasp.disturbances import ConstantDisturbance  # noqa: E402
from lapgrasp.references import Sinusoid  # noqa: E402
from lapgrasp.simulation import simulate  # noqa: E402

DT = 1e-3  # [s]
NAN = float("nan")

#: key -> (label, source, joints)
PLANTS = {
    "section5": ("section5 (2 dof)", "section5_two_link", None),
    "wrist": ("grasper wrist (2 dof)", "lapgrasp", ["wrist_pitch", "wrist_yaw"]),
    "grasper": ("grasper (5 dof, mimic)", "lapgrasp", None),
    "ur5": ("ur5 (6 dof)", "example-robot-data:ur5", None),
    "panda": ("panda (7 dof)", "example-robot-data:panda", [f"panda_joint{i}" for i in range(1, 8)]),
}
BATCH_SIZES = (1, 1000, 10000)

#: The targets: Section 5 end to end and the loop alone, RK4, UR5, the batch, the study, compile and load times.
VS_PLAIN = 150.0  # [x] Section 5 simulate() (Euler) faster than the straightforward loop
LOOP_US = 0.08  # [us/step] Section 5, the loop alone (Euler)
RK4_US = 0.3  # [us/step] Section 5 simulate(), RK4
UR5_US = 0.5  # [us/step] UR5 simulate(), Euler
VS_CPP = 3.0  # [x] under Pinocchio's C++ rnea + aba per step
BATCH_US = 0.05  # [us/point-step] Section 5 at N = 1,000 and 10,000
UR5_BATCH_US = 0.5  # [us/point-step] UR5 at N = 1,000 and 10,000
STUDY_S = 15.0  # [s] wall, 10,000 gain sets x 10 s x 1 kHz
COLD_2DOF_S, COLD_UR5_S, WARM_S = 10.0, 30.0, 0.3  # one (robot, law): the dynamics and one variant of the loop


def best_of(fn, repeats: int):
    """(best seconds of ``repeats`` calls, the last call's return value)."""
    best, out = float("inf"), None
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def setup(source, joints):
    robot = lapgrasp.load_robot(source, joints=joints)
    n = robot.nv
    mid = 0.5 * (np.clip(robot.lower, -1.0, 1.0) + np.clip(robot.upper, -1.0, 1.0))
    reference = Sinusoid(amplitude=0.05, omega=1.0, offset=mid)
    disturbance = ConstantDisturbance(0.01 * np.ones(n))
    return robot, ComputedTorqueIntegral(robot, Gains.triple_pole(n, 5.0)), reference, disturbance


def cpp_per_column(robot, batch: int = 20000, repeats: int = 5, threads: int = 1) -> float:
    """Seconds per column of rneaInParallel + abaInParallel, or nan where ABA refuses the model."""
    if robot.has_mimic_joints:
        return NAN
    pool = pin.ModelPool(robot.model, threads)
    rng = np.random.default_rng(0)
    q = np.asfortranarray(robot.sample_configurations(batch, seed=1).T)
    v = np.asfortranarray(rng.normal(size=(robot.nv, batch)))
    a = np.asfortranarray(rng.normal(size=(robot.nv, batch)))
    tau, acc = np.zeros_like(a), np.zeros_like(a)

    def run():
        pin.rneaInParallel(threads, pool, q, v, a, tau)
        pin.abaInParallel(threads, pool, q, v, tau, acc)

    return best_of(run, repeats)[0] / batch


def loop_call(run_simulate):
    """A function that repeats the ``lapgrasp.loop.run`` call ``run_simulate()`` makes, arguments and all."""
    calls = []
    original = loop.run

    def spy(*args, **kwargs):
        calls.append((args, kwargs))
        return original(*args, **kwargs)

    loop.run = spy  # simulate() looks loop.run up at call time
    try:
        run_simulate()
    finally:
        loop.run = original
    (args, kwargs), = calls
    return lambda: original(*args, **kwargs)


def batch_steps(N: int, steps: int, point_steps: int) -> int:
    """Steps of the batch run at N points: the full run for small N, ``point_steps`` in all for large N."""
    return max(10, min(steps, point_steps // N))


def batch_cost(robot, controller, reference, disturbance, N: int, steps: int, repeats: int, threads: int) -> float:
    """Seconds per point-step of simulate_batch (compiled, semi-implicit Euler) with kp varied over N points."""
    g = controller.gains
    kp = g.kp[:, None] * np.linspace(0.8, 1.2, N)[None, :]

    def run(steps=steps):
        return simulate_batch(robot, controller, {"kp": kp}, reference, disturbance, duration=steps * DT, dt=DT,
                              integrator="euler", threads=threads)

    run(10)  # the parallel region is compiled or loaded on first use; not timed
    seconds, result = best_of(run, repeats)
    if np.any(result.diverged):
        raise RuntimeError(f"the benchmark's batch diverged on {robot.description.source}")
    return seconds / (N * steps)


_FIRST_CALL = """
import sys, time
import numba  # imported before the clock: the same for every plant
import numpy as np
sys.path.insert(0, sys.argv[1])
from run import setup
from lapgrasp import loop
from lapgrasp.simulation import simulate
robot, controller, reference, disturbance = setup(sys.argv[2], sys.argv[3].split(",") if sys.argv[3] else None)
t0 = time.perf_counter()
loop.bind(robot.model, robot.model, 0, "compiled")  # the dynamics, compiled or loaded
dynamics = time.perf_counter() - t0
times = []
for _ in range(3):
    t0 = time.perf_counter()
    simulate(robot, controller, reference, disturbance, duration=1.0, dt=1e-3, integrator="euler",
             backend="compiled")
    times.append(time.perf_counter() - t0)
print(dynamics, dynamics + times[0] - min(times[1:]))
"""


def first_call_seconds(source, joints) -> tuple[float, float, float]:
    """(cold, warm, cold dynamics): what the first simulate() of a fresh process costs beyond a warm call, with
    an empty cache (numba's too) and then with the cache that first process filled; and the part of the cold
    one the generated dynamics took (the rest is the loop's one variant)."""
    with tempfile.TemporaryDirectory(prefix="lapgrasp-bench-") as tmp:
        env = dict(os.environ, LAPGRASP_CACHE=tmp, NUMBA_CACHE_DIR=str(Path(tmp) / "numba"))
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
        out = []
        for _ in ("cold", "warm"):
            proc = subprocess.run([sys.executable, "-c", _FIRST_CALL, str(Path(__file__).resolve().parent),
                                   source, ",".join(joints or [])], env=env, capture_output=True, text=True,
                                  check=False)
            if proc.returncode:
                raise RuntimeError(f"the first-call subprocess failed on {source}: {proc.stderr.strip()[-500:]}")
            out.append([float(x) for x in proc.stdout.split()[-2:]])
        return out[0][1], out[1][1], out[0][0]


def measure(source, joints, ns) -> dict:
    """Every figure of one plant's row (seconds per step, per point-step, or seconds)."""
    robot, controller, reference, disturbance = setup(source, joints)
    steps, short, repeats = ns.steps, min(ns.steps, ns.short_steps), ns.repeats

    def sim(backend="compiled", integrator="euler", n_steps=steps):
        return simulate(robot, controller, reference, disturbance, duration=n_steps * DT, dt=DT,
                        integrator=integrator, backend=backend, start="reference")  # where the plain loop starts

    row: dict = {}
    sim()  # compiles or loads the loop; not timed
    row["sim"], compiled = best_of(sim, repeats)
    row["sim"] /= steps
    row["loop"] = best_of(loop_call(sim), repeats)[0] / steps
    row["call"] = best_of(lambda: sim(n_steps=1), repeats)[0]  # what a call costs beyond its steps
    sim(integrator="rk4")
    row["rk4"] = best_of(lambda: sim(integrator="rk4"), repeats)[0] / steps
    row["ref"], reference_run = best_of(lambda: sim("reference", n_steps=short), repeats)
    row["ref"] /= short
    t = np.arange(steps + 1) * DT
    q_ref, v_ref, a_ref = reference(t)
    d = disturbance.torques(t, robot.nv)
    row["plain"], plain_q = best_of(lambda: straightforward_loop(robot, controller.gains, q_ref, v_ref, a_ref, d, DT),
                                    repeats)
    row["plain"] /= steps
    row["d_ref"] = float(np.max(np.abs(reference_run.q - compiled.q[:short + 1])))
    row["d_plain"] = float(np.max(np.abs(plain_q - compiled.q)))
    row["cpp"] = cpp_per_column(robot, repeats=repeats)
    row["batch"], row["batch_steps"] = {}, {}
    for N in BATCH_SIZES:
        n_steps = batch_steps(N, steps, ns.batch_point_steps)
        row["batch_steps"][N] = n_steps
        row["batch"][N] = batch_cost(robot, controller, reference, disturbance, N, n_steps, repeats, ns.threads)
    row["bare"] = bare_loop_seconds(robot, controller.gains, q_ref, v_ref, a_ref, d) / steps
    row["cold"], row["warm"], row["cold_dyn"] = first_call_seconds(source, joints) if ns.compile_times else \
        (NAN, NAN, NAN)
    return row


def bare_loop_seconds(robot, gains, q_ref, v_ref, a_ref, d) -> float:
    """Seconds of a bare straight-line numba loop over the same generated dynamics: the integral law, Euler,
    the plant's damping, and nothing else (no metrics, records, options): the floor of the loop's step."""
    import numba

    from lapgrasp.codegen import compile_dynamics, inertial_parameters

    dyn = compile_dynamics(robot.model, frames=[loop.default_tool_frame(robot.model)])
    rnea, aba = dyn.rnea, dyn.aba

    @numba.njit(error_model="numpy")
    def bare(theta, q, v, ref, d, damping, kp, kd, ki, dt, out):
        n = q.shape[0]
        z, a_ref, tau, tp, a = np.zeros(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        for k in range(ref.shape[0]):
            for i in range(n):
                e = ref[k, i] - q[i]
                a_ref[i] = ref[k, 2 * n + i] + kd[i] * (ref[k, n + i] - v[i]) + kp[i] * e + ki[i] * z[i]
            rnea(theta, q, v, a_ref, tau)
            for i in range(n):
                tp[i] = tau[i] + d[k, i] - damping[i] * v[i]
            aba(theta, q, v, tp, a)
            for i in range(n):
                z[i] += dt * (ref[k, i] - q[i])
                v[i] += dt * a[i]
                q[i] += dt * v[i]
                out[k, i] = q[i]

    theta = inertial_parameters(robot.model)
    ref = np.ascontiguousarray(np.hstack([q_ref, v_ref, a_ref]))
    dd = np.ascontiguousarray(d, dtype=float)
    damping = np.asarray(robot.model.damping, dtype=float)
    out = np.empty_like(q_ref)

    def call():
        bare(theta, q_ref[0].copy(), v_ref[0].copy(), ref, dd, damping, gains.kp, gains.kd, gains.ki, DT, out)

    call()  # compiles; not timed
    return best_of(call, 3)[0]


def trocar_figures(repeats: int, short: float = 0.25) -> dict:
    """The task-space law through a trocar (panda-trocar-suture: 11 dof, RCM, 1 kHz sampled control, RK4 at
    0.5 ms), per plant step: simulate() on the compiled back-end over the whole 11 s run, and the reference
    back-end over its first ``short`` seconds; with the largest state difference between the two."""
    robot, controller, reference, disturbance, kw = lapgrasp.load_scenario("panda-trocar-suture").build()
    kw = dict(kw)
    kw.pop("backend")

    def sim(backend="compiled", duration=kw["duration"]):
        return simulate(robot, controller, reference, disturbance, backend=backend, **dict(kw, duration=duration))

    sim()  # compiles or loads the loop; not timed
    steps = int(round(kw["duration"] / kw["dt"]))
    compiled_s, compiled = best_of(sim, repeats)
    ref_s, ref = best_of(lambda: sim("reference", short), 1)
    n = len(ref.t)
    return {"dt": kw["dt"], "steps": steps, "sim": compiled_s / steps, "ref": ref_s / (n - 1),
            "gap": float(max(np.abs(ref.q - compiled.q[:n]).max(), np.abs(ref.v - compiled.v[:n]).max()))}


def study_seconds(points: int, duration: float, threads: int) -> float:
    """Wall time [s] of run_study over ``points`` random gain sets x ``duration`` s x 1 kHz on the Section 5
    plant (the paper's Fig. 7 scenario, semi-implicit Euler), in this process."""
    from lapgrasp.studies import from_mapping, run_study

    spec = {"name": "bench", "base": "paper-fig7", "method": "random", "samples": points, "seed": 0,
            "chunk_size": min(points, 5000), "duration": duration, "integrator": "euler",
            "parameters": {"kp": {"min": 1.0, "max": 40.0}, "ki": {"min": 0.2, "max": 20.0},
                           "kd": {"min": 4.0, "max": 25.0}}}
    with tempfile.TemporaryDirectory(prefix="lapgrasp-bench-study-") as tmp:
        start = time.perf_counter()
        study = from_mapping(spec)
        run_study(study, Path(tmp) / "bench.parquet", threads=threads)
        return time.perf_counter() - start


def us(x: float, digits: int = 2) -> str:
    return "n/a" if not np.isfinite(x) else f"{x * 1e6:.{digits}f}"


def num(x: float, digits: int = 1) -> str:
    return "n/a" if not np.isfinite(x) else f"{x:.{digits}f}"


COLUMNS = (  # (header, unit, width)
    ("plant", "", 24), ("simulate()", "us/step", 11), ("sim rk4", "us/step", 9), ("loop", "us/step", 9),
    ("1-step call", "ms", 12),
    ("reference", "us/step", 11), ("straightfwd", "us/step", 12),
    ("C++ rnea+aba", "us/step", 13), ("batch N=1", "us/pt-step", 11), ("N=1,000", "us/pt-step", 11),
    ("N=10,000", "us/pt-step", 11), ("bare loop", "us/step", 10), ("cold", "s", 7), ("warm", "s", 7),
    ("vs straightfwd", "x faster", 15),
    ("vs C++", "x faster", 9),
)


def table_line(cells) -> str:
    widths = [w for _, _, w in COLUMNS]
    return "".join(f"{c:<{w}}" if i == 0 else f"{c:>{w}}" for i, (c, w) in enumerate(zip(cells, widths, strict=True)))


def row_cells(label: str, r: dict) -> list[str]:
    return [label, us(r["sim"]), us(r["rk4"]), us(r["loop"]), num(r["call"] * 1e3, 2), us(r["ref"], 1),
            us(r["plain"], 1), us(r["cpp"]), *(us(r["batch"][N], 3) for N in BATCH_SIZES), us(r["bare"], 3),
            num(r["cold"]), num(r["warm"], 2),
            num(r["plain"] / r["sim"]), num(r["cpp"] / r["sim"], 2)]


def targets(rows: dict, study: tuple[int, float, float], ns) -> list[tuple[str, bool, str]]:
    """(what, met, the measured figure or why not) for every target, from this run's figures; each per-step
    figure with its ratio against the straightforward Pinocchio loop of the same plant beside it."""
    out = []
    s5 = rows.get("section5")
    missing = "not measured: the Section 5 plant is not in --plants"

    def check(what, ok, measured, reason_if_not):
        out.append((what, bool(ok), measured if ok else reason_if_not))

    def vs(r, key):  # the ratio against the straightforward loop, beside a figure
        return f"{us(r[key], 3)} us/step, {r['plain'] / r[key]:.0f}x the straightforward loop"

    def floor(r, key):  # why a per-step figure is above its target: the bare loop on the same dynamics
        return (f"{vs(r, key)}; a bare straight-line numba loop on the same dynamics takes {us(r['bare'], 3)} "
                f"us/step, so {us(r[key] - r['bare'], 3)} us/step is the loop's own (metrics, reference, "
                "records, options) and the call around it")

    if s5:
        ratio = s5["plain"] / s5["sim"]
        check(f"Section 5 simulate() (Euler, 1 ms) >= {VS_PLAIN:g}x faster than the straightforward loop",
              ratio >= VS_PLAIN, vs(s5, "sim"), floor(s5, "sim"))
        check(f"Section 5 loop alone <= {LOOP_US:g} us/step (Euler)", s5["loop"] * 1e6 <= LOOP_US,
              vs(s5, "loop"), floor(s5, "loop"))
        check(f"Section 5 simulate() RK4 <= {RK4_US:g} us/step", s5["rk4"] * 1e6 <= RK4_US, vs(s5, "rk4"),
              f"{vs(s5, 'rk4')}: four stages of the law and the dynamics a step")
        ratio = s5["cpp"] / s5["sim"]
        check(f"Section 5 simulate() >= {VS_CPP:g}x under Pinocchio's C++ rnea + aba per step", ratio >= VS_CPP,
              f"{ratio:.2f}x", f"{ratio:.2f}x (simulate() at {us(s5['sim'])}, C++ at {us(s5['cpp'])} us/step): "
              "see the vs C++ column")
        for N in BATCH_SIZES[1:]:
            cost = s5["batch"][N] * 1e6
            check(f"Section 5 batch <= {BATCH_US:g} us/point-step at N = {N:,} on {ns.threads} threads",
                  cost <= BATCH_US, f"{cost:.3f}, {s5['plain'] * 1e6 / cost:.0f}x the straightforward loop",
                  f"batch at {cost:.3f} us/point-step: each point runs the scalar "
                  "loop, the points split over the threads; the arithmetic is not vectorised across points "
                  f"(SIMD lanes), which the target needs: see the N={N:,} column")
    else:
        out += [(w, False, missing) for w in (
            f"Section 5 simulate() (Euler, 1 ms) >= {VS_PLAIN:g}x faster than the straightforward loop",
            f"Section 5 loop alone <= {LOOP_US:g} us/step (Euler)",
            f"Section 5 simulate() RK4 <= {RK4_US:g} us/step",
            f"Section 5 simulate() >= {VS_CPP:g}x under Pinocchio's C++ rnea + aba per step",
            *(f"Section 5 batch <= {BATCH_US:g} us/point-step at N = {N:,} on {ns.threads} threads"
              for N in BATCH_SIZES[1:]))]
    ur5 = rows.get("ur5")
    what = f"UR5 simulate() (Euler) <= {UR5_US:g} us/step"
    if ur5:
        check(what, ur5["sim"] * 1e6 <= UR5_US, vs(ur5, "sim"), floor(ur5, "sim"))
    else:
        out.append((what, False, "not measured: ur5 is not in --plants"))
    what = f"UR5 batch <= {UR5_BATCH_US:g} us/point-step at N = 1,000 and 10,000 on {ns.threads} threads"
    if ur5:
        worst = max(ur5["batch"][N] for N in BATCH_SIZES[1:]) * 1e6
        check(what, worst <= UR5_BATCH_US, f"{worst:.3f} at worst",
              f"batch at {worst:.3f} us/point-step at worst: see the ur5 row")
    else:
        out.append((what, False, "not measured: ur5 is not in --plants"))
    points, seconds, wall = study
    what = f"a 10,000 gain sets x 10 s x 1 kHz study <= {STUDY_S:g} s wall"
    if points >= 10000 and seconds >= 10.0:
        check(what, wall <= STUDY_S, f"{wall:.1f} s", f"the study took {wall:.1f} s: see the study line")
    else:
        out.append((what, False, f"not measured: this run's study is {points:,} x {seconds:g} s "
                                 f"({wall:.1f} s); --study-points 10000 --study-seconds 10 measures it"))
    skipped = "not measured: --no-compile-times"

    def cold(r):
        return (f"{r['cold']:.1f} s: the dynamics {r['cold_dyn']:.1f} s, the loop's variant "
                f"{r['cold'] - r['cold_dyn']:.1f} s")

    for key, limit, label in (("section5", COLD_2DOF_S, "2-DOF, section5"), ("wrist", COLD_2DOF_S, "2-DOF, wrist"),
                              ("ur5", COLD_UR5_S, "UR5")):
        what = f"cold compile of one (robot, law) <= {limit:g} s ({label})"
        r = rows.get(key)
        if r is None or not np.isfinite(r["cold"]):
            out.append((what, False, skipped if r else f"not measured: {key} is not in --plants"))
        else:
            check(what, r["cold"] <= limit, cold(r), f"cold compile took {cold(r)}")
    what = f"warm load <= {WARM_S:g} s (every plant measured)"
    warm = {k: r["warm"] for k, r in rows.items() if np.isfinite(r["warm"])}
    if not warm:
        out.append((what, False, skipped))
    else:
        slowest = max(warm, key=warm.get)
        check(what, warm[slowest] <= WARM_S, f"{warm[slowest]:.2f} s at most ({slowest})",
              f"{slowest} loads in {warm[slowest]:.2f} s")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30000, help="steps of the timed runs (default 30 s at 1 ms)")
    parser.add_argument("--short-steps", type=int, default=2000, help="steps of the reference back-end's runs")
    parser.add_argument("--repeats", type=int, default=3, help="timings are the best of this many calls")
    parser.add_argument("--batch-point-steps", type=int, default=1_000_000,
                        help="point-steps of a batch run where N x steps would exceed it (shorter runs for large N)")
    parser.add_argument("--study-points", type=int, default=10000, help="gain sets of the timed study")
    parser.add_argument("--study-seconds", type=float, default=10.0, help="simulated time of each [s]")
    parser.add_argument("--threads", type=int, default=2, help="numba threads of the batch and the study")
    parser.add_argument("--plants", nargs="+", choices=list(PLANTS), default=list(PLANTS))
    parser.add_argument("--no-compile-times", dest="compile_times", action="store_false",
                        help="skip the cold / warm first-call subprocesses (they compile every plant afresh)")
    ns = parser.parse_args(argv)
    if ns.steps < 1 or ns.short_steps < 1 or ns.repeats < 1 or ns.study_points < 1 or ns.threads < 1:
        parser.error("--steps, --short-steps, --repeats, --study-points and --threads must be >= 1")

    import numba

    started = time.perf_counter()
    rows = {}
    for key in ns.plants:
        _, source, joints = PLANTS[key]
        rows[key] = measure(source, joints, ns)
    study = (ns.study_points, ns.study_seconds, study_seconds(ns.study_points, ns.study_seconds, ns.threads))
    trocar = trocar_figures(ns.repeats)

    steps = ns.steps
    print(f"lapgrasp benchmark: integral computed torque, dt = {DT * 1e3:g} ms, best of {ns.repeats}; "
          f"pinocchio {pin.__version__}, numba {numba.__version__}, numpy {np.__version__}, "
          f"{os.cpu_count()} cpus")
    print(f"simulate() (compiled back-end, semi-implicit Euler; RK4 beside it), loop and straightforward: "
          f"{steps:,} steps ({steps * DT:g} s); reference: {min(steps, ns.short_steps):,} steps; batch: "
          + ", ".join(f"N={N:,} x {batch_steps(N, steps, ns.batch_point_steps):,} steps" for N in BATCH_SIZES)
          + f" on {ns.threads} threads")
    print()
    print(table_line([h for h, _, _ in COLUMNS]))
    print(table_line([u for _, u, _ in COLUMNS]))
    for key, r in rows.items():
        print(table_line(row_cells(PLANTS[key][0], r)))
    print()
    print("loop: lapgrasp.loop.run as simulate() calls it; 1-step call: a simulate() of one step, the cost of a "
          "call beyond its steps; C++ rnea+aba: Pinocchio's rneaInParallel + "
          "abaInParallel on 1 thread per column over 20,000 columns, n/a where ABA refuses the mimic jaw; "
          "bare loop: a straight-line numba loop (the integral law, Euler, on the same generated dynamics, nothing "
          "else); vs straightfwd and vs C++: that column's cost over simulate()'s.")
    if not ns.compile_times:
        print("cold, warm: not measured (--no-compile-times).")
    else:
        print("cold, warm: first simulate() of a fresh process beyond a warm call, with an empty cache (the "
              "loop and the dynamics compiled) and with the cache filled (loaded).")
    for key, r in rows.items():
        print(f"trajectories, {PLANTS[key][0]}: |q_compiled - q_reference| = {r['d_ref']:.1e} rad, "
              f"|q_compiled - q_straightforward| = {r['d_plain']:.1e} rad")
    print()
    points, seconds, wall = study
    print(f"study: {points:,} gain sets x {seconds:g} s x 1 kHz (paper-fig7, random kp, ki, kd, semi-implicit "
          f"Euler, run_study in process on {ns.threads} threads): {wall:.1f} s wall")
    print()
    print(f"task space through a trocar (panda-trocar-suture, 11 dof, tip + RCM rows, RK4 at "
          f"{trocar['dt'] * 1e3:g} ms, 1 kHz sampled): simulate() {us(trocar['sim'])} us/step compiled over "
          f"{trocar['steps']:,} steps, "
          f"{us(trocar['ref'], 1)} us/step on the reference back-end ({trocar['ref'] / trocar['sim']:.0f}x); "
          f"|state difference| {trocar['gap']:.1e}")
    print()
    print("targets:")
    for what, ok, why in targets(rows, study, ns):
        print(f"  {what}: {'met' if ok else 'NOT met'} ({why})")
    print(f"\nthe whole benchmark took {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
