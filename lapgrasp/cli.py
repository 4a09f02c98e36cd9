"""The ``lapgrasp`` command line.

Every subcommand validates its input and its outputs before doing any work;
a bad input ends with one line on standard error naming the problem, exit
status 2, no traceback, and nothing written. Outputs are checked by
:mod:`lapgrasp._io`: an output may not be an input, a folder where a file is
meant (nor a file where a folder is), or a place that cannot be written.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
import re
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TextIO

from . import limits
from ._io import atomic_write, atomic_write_text, command_line, output_file, output_folder, write_together
from ._version import __version__
from .description import find_description, render_xacro, validate_urdf_text
from .exceptions import CompareError, LapgraspError, LapgraspWarning
from .loop import BACKENDS
from .model import load_robot
from .results import RUN_FORMATS
from .tuning import DEFAULT_MAX_SESSIONS

if TYPE_CHECKING:  # pragma: no cover
    from .experiments.compare import Comparison
    from .experiments.compare_payload import PayloadComparison
    from .experiments.compare_trocar import TrocarComparison
    from .model import Robot
    from .results import SimulationResult
    from .scenarios import Scenario

DEFAULT_ROBOT = "lapgrasp"


def _parse_args_option(items: Sequence[str] | None) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise LapgraspError(f"--arg {item!r} is not NAME=VALUE")
        out[name] = value
    return out


#: The commands that load robots of files they are given (a description, a scenario's, a run's, a study's):
#: each takes ``--package-dir``. The others load only the robots lapgrasp ships.
PACKAGE_DIR_COMMANDS = ("check", "simulate", "view", "tune", "sweep", "identify")


def _package_dirs(items: Sequence[str] | None) -> tuple[Path, ...]:
    """The folders of ``--package-dir`` (repeatable), each an existing folder, resolved.

    Raises:
        LapgraspError: one that is not a folder, or holds the path-list separator (``ROS_PACKAGE_PATH``'s).
    """
    out = []
    for item in items or ():
        path = Path(item)
        if not item or not path.is_dir():
            what = "not a folder" if item and path.exists() else "no such folder"
            raise LapgraspError(f"--package-dir {item!r}: {what}; give the folder that holds the package folders "
                                "package://PKG/... mesh URIs name (PKG/ inside it)")
        if os.pathsep in str(path.resolve()):
            raise LapgraspError(f"--package-dir {item!r}: its path holds {os.pathsep!r}, which separates "
                                "ROS_PACKAGE_PATH's folders; give a folder whose path has none")
        out.append(path.resolve())
    return tuple(out)


@contextlib.contextmanager
def _packages_searched(dirs: Sequence[Path]) -> Iterator[None]:
    """``dirs`` first on ``ROS_PACKAGE_PATH`` while a command runs, then the variable as it was.

    Every robot the command loads searches them (find_description takes ``ROS_PACKAGE_PATH`` after its
    ``package_dirs``): a scenario's, a saved run's, and those of the worker processes it spawns.
    """
    if not dirs:
        yield
        return
    saved = os.environ.get("ROS_PACKAGE_PATH")
    os.environ["ROS_PACKAGE_PATH"] = os.pathsep.join([*map(str, dirs), *([saved] if saved else [])])
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("ROS_PACKAGE_PATH", None)
        else:
            os.environ["ROS_PACKAGE_PATH"] = saved


#: A library message's call with ``package_dirs=`` (load_robot's hint), as the command line says it.
_PACKAGE_DIRS_CALL = re.compile(r"\w+\(\.\.\., package_dirs=\[(\w+)\]\)")


def _command_line_words(message: str) -> str:
    """A library message in the command line's words: its backticked arguments and ``package_dirs=`` as flags."""
    return command_line(_PACKAGE_DIRS_CALL.sub(r"--package-dir \1", message))




def cmd_check(ns: argparse.Namespace) -> int:
    """``lapgrasp check``: validate a robot description and print its summary.

    Args:
        ns: The parsed command line.
    """
    if ns.samples < 1:
        raise LapgraspError(f"--samples must be >= 1, got {ns.samples}")
    robot = load_robot(ns.source, joints=ns.joints, args=_parse_args_option(ns.arg),
                       package_dirs=_package_dirs(ns.package_dirs))
    print(robot.summary(ns.samples))
    return 0


def cmd_urdf(ns: argparse.Namespace) -> int:
    """``lapgrasp urdf``: render a xacro file to URDF.

    Args:
        ns: The parsed command line.
    """
    path = Path(ns.xacro)
    args = _parse_args_option(ns.arg)
    output = output_file(ns.output, inputs=[path], what="-o")
    desc = find_description(path, args)  # resolves, validates, and reports a bad source first
    if not path.name.endswith(".xacro"):
        raise LapgraspError(f"{path}: not a .xacro file; a URDF needs no rendering")
    text = render_xacro(path, args)
    validate_urdf_text(text, str(path))
    output_file(output, inputs=[p for p in (path, desc.urdf_path) if p is not None], what="-o")
    atomic_write_text(output, text)
    print(f"wrote {ns.output}")
    return 0


def cmd_simulate(ns: argparse.Namespace) -> int:
    """``lapgrasp simulate``: run a scenario; write its figure, CSV and metrics.

    Args:
        ns: The parsed command line.
    """
    from .results import record_every, run_table
    from .scenarios import load_scenario

    scenario = _with_backend(load_scenario(ns.scenario), ns.backend)  # validated before anything runs
    suffixes = (".csv", ".json") if ns.format == "csv" else (".parquet",)
    out = output_folder(ns.out, inputs=[p for p in (scenario.path,) if p is not None],
                        files=[f"{scenario.name}{suffix}" for suffix in (*suffixes, ".png", ".md")],
                        what="--out")
    record_dt = scenario.dt if ns.full_rate else ns.record_dt if ns.record_dt is not None else scenario.record_dt
    # a record_dt off the step, or longer than the run, refused before the run
    record_every(round(scenario.duration / scenario.dt) + 1, 1, scenario.dt, record_dt)
    result = scenario.run()
    table = run_table(scenario.name, result, scenario.rejection_band)  # a task-space run's: tip and RCM first
    with write_together():  # the run's files all or nothing: a failure leaves a previous run of the name whole
        written = result.save(out, scenario.name, format=ns.format, record_dt=record_dt)
        atomic_write_text(out / f"{scenario.name}.md", f"# {scenario.name}\n\n{scenario.description}\n\n{table}\n")
    print(table)
    for path in [*written, out / f"{scenario.name}.md"]:
        print(f"wrote {path}")
    return 0


def _with_backend(scenario: Scenario, backend: str | None) -> Scenario:
    """``scenario`` on ``backend`` (``--backend``) if given."""
    return scenario if backend is None else scenario.with_changes(top={"backend": backend})


def _load_target(target: str, backend: str | None = None) -> tuple[Robot, SimulationResult | Scenario]:
    """``(robot, run)`` of a saved result (CSV or Parquet: the run is the result) or of a scenario (to run)."""
    from .results import SimulationResult
    from .scenarios import load_scenario

    if target.endswith((".csv", ".parquet")):
        result = SimulationResult.load(target)  # the sidecar is data: its robot is checked as a literal
        assert result.robot is not None  # a loaded result carries the robot it ran on
        return result.robot, result
    scenario = _with_backend(load_scenario(target), backend)
    robot = scenario.build().robot
    return robot, scenario


def _result_of(run: SimulationResult | Scenario) -> SimulationResult:
    """``run`` if it is a result, else the result of running the scenario."""
    from .results import SimulationResult

    return run if isinstance(run, SimulationResult) else run.run()


def cmd_view(ns: argparse.Namespace) -> int:
    """``lapgrasp view``: show a scenario or a saved result in the browser, live or as an HTML replay.

    Args:
        ns: The parsed command line.
    """
    from .viewer import Viewer

    if not ns.html and not ns.live:
        raise LapgraspError("choose --html FILE (a replay to open offline) or --live (the browser viewer)")
    if not ns.speed > 0 or ns.speed == float("inf"):
        raise LapgraspError(f"--speed must be a finite number > 0, got {ns.speed}")
    if ns.zmq_url is not None:
        from .viewer.server import check_zmq_url

        try:
            check_zmq_url(ns.zmq_url)  # before the run, not after it
        except LapgraspError as e:
            raise LapgraspError(f"--zmq-url: {e}") from e
    if ns.html:
        inputs = [Path(t) for t in (ns.target, ns.compare) if t]
        inputs += [t.with_suffix(".json") for t in inputs if t.suffix == ".csv"]
        ns.html = output_file(ns.html, inputs=inputs, suffixes=(".html",), what="--html")
    robot, run = _load_target(ns.target, ns.backend)
    other = _load_target(ns.compare, ns.backend)[1] if ns.compare is not None else None
    result = _result_of(run)
    compare = _result_of(other) if other is not None else None
    with Viewer(robot, zmq_url=ns.zmq_url, live=ns.live) as viewer:
        if ns.html:
            frames = viewer.record(result, compare)
            path = viewer.save_html(ns.html)
            print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, {frames} frames)")
            if viewer.note:
                print(f"  {viewer.note}")
        if ns.live:
            print(f"viewer at {viewer.url}")
            viewer.play(result, speed=ns.speed)
            viewer.record(result, compare)  # leave the run in the page, for scrubbing
            if viewer.server is not None:
                print("the animation controls replay the run; Ctrl-C stops the viewer")
                viewer.server.process.wait()
    return 0


def cmd_viewer(ns: argparse.Namespace) -> int:
    """``lapgrasp viewer``: serve the Meshcat viewer.

    Args:
        ns: The parsed command line.
    """
    from .viewer.server import serve

    argv = ["--host", ns.host] + (["--port", str(ns.port)] if ns.port else []) + \
        (["--zmq-port", str(ns.zmq_port)] if ns.zmq_port else [])
    return serve(argv)


def cmd_tune(ns: argparse.Namespace) -> int:
    """``lapgrasp tune``: tune a scenario's gains in the browser.

    Args:
        ns: The parsed command line.
    """
    from .scenarios import load_scenario
    from .tuning import serve
    from .viewer.server import is_loopback

    if ns.max_sessions < 1:
        raise LapgraspError(f"--max-sessions must be >= 1, got {ns.max_sessions}: the browser tabs the server "
                            f"holds at once (default {DEFAULT_MAX_SESSIONS})")
    scenario = load_scenario(ns.scenario)  # validated whole before the server starts
    if not 1 <= ns.port <= 65535:
        raise LapgraspError(f"--port must be between 1 and 65535, got {ns.port}")
    save_dir = output_folder(ns.save_dir, what="--save-dir")
    server = serve(scenario, host=ns.host, port=ns.port, save_dir=save_dir, max_sessions=ns.max_sessions)
    if not is_loopback(ns.host):
        print(f"lapgrasp tune: warning: --host {ns.host} is not a loopback address: anyone who can reach it can "
              "drive the tuner and save scenario files into --save-dir; omit --host to stay on 127.0.0.1",
              file=sys.stderr, flush=True)
    print(f"lapgrasp tune: {scenario.name}, saving into {save_dir.resolve()}; Ctrl-C stops it; open "
          f"http://{ns.host}:{ns.port}/", flush=True)
    try:
        server.io_loop.start()
    finally:
        server.stop()
    return 0


def cmd_sweep(ns: argparse.Namespace) -> int:
    """``lapgrasp sweep``: run a gain study into a Parquet table (resumable).

    Args:
        ns: The parsed command line.
    """
    from .studies import load_study, run_study

    study = load_study(ns.study)  # validated whole before anything runs
    inputs = [Path(ns.study)] if Path(ns.study).is_file() else []
    output_file(ns.out, inputs=inputs, suffixes=(".parquet",), what="--out")
    table = run_study(study, ns.out, workers=ns.workers, scheduler=ns.scheduler, dask_local=ns.dask_local,
                      progress=not ns.quiet)
    counts = table["status"].value_counts().to_dict() if len(table) else {}
    print(f"wrote {ns.out}: {len(table)} of {len(study.points)} points "
          f"({', '.join(f'{v} {k}' for k, v in sorted(counts.items()))})")
    return 0


def cmd_report(ns: argparse.Namespace) -> int:
    """``lapgrasp report``: heatmaps, Pareto front and best gains of a study table.

    Args:
        ns: The parsed command line.
    """
    from .experiments.report import write_report

    if not ns.results or Path(ns.results).is_dir():
        raise LapgraspError(f"{ns.results!r} is not a results table; give the .parquet file `lapgrasp sweep` wrote")
    output_folder(ns.out, inputs=[ns.results], what="--out")
    for path in write_report(ns.results, ns.out):
        print(f"wrote {path}")
    return 0


def cmd_paper(ns: argparse.Namespace) -> int:
    """``lapgrasp paper``: reproduce the paper's Section 5 (Figs. 6-9) into a folder.

    Args:
        ns: The parsed command line.
    """
    from .experiments.paper import reproduce

    output_folder(ns.out, what="--out")
    if ns.format == "parquet":
        from ._io import require

        require("pyarrow", "studies", "Parquet runs")  # before the runs, not after them
    rep = reproduce()
    for path in rep.write(ns.out, format=ns.format, full_rate=ns.full_rate):
        print(f"wrote {path}")
    print()
    for claim in rep.claims:
        print(f"[{'holds' if claim.holds else 'FAILS'}] {claim.text}: {claim.evidence}")
    return 0


def cmd_compare(ns: argparse.Namespace) -> int:
    """``lapgrasp compare``: the laws side by side (tremor, saturation, model error, a payload, a trocar).

    Args:
        ns: The parsed command line.
    """
    from .experiments.compare import run_comparison

    trocar = bool(ns.plant) and "panda-trocar" in ns.plant
    if trocar and (ns.payload or len(set(ns.plant)) > 1):
        raise CompareError("--plant panda-trocar is a comparison of its own (trocar.md): give it alone, "
                           "without --payload or other plants")
    out = output_folder(ns.out, what="--out")
    progress = None if ns.quiet else (lambda line: print(line, file=sys.stderr))
    plants = tuple(ns.plant) if ns.plant else None
    comparison: Comparison | PayloadComparison | TrocarComparison
    if trocar:
        from .experiments.compare_trocar import run_trocar_comparison

        comparison = run_trocar_comparison(short=ns.short, progress=progress)
    elif ns.payload:
        from .experiments.compare_payload import run_payload_comparison

        comparison = run_payload_comparison(short=ns.short, plant_keys=plants, progress=progress)
    else:
        comparison = run_comparison(short=ns.short, plant_keys=plants, progress=progress, workers=ns.workers)
    for path in comparison.write(out):
        print(f"wrote {path}")
    print()
    print(comparison.table())
    return 0


def cmd_identify(ns: argparse.Namespace) -> int:
    """``lapgrasp identify``: least-squares base parameters of a run, beside the URDF's.

    Args:
        ns: The parsed command line.
    """
    import numpy as np

    from .identification import MAX_CONDITION, identify_result, noise_curve
    from .results import SimulationResult

    if len(ns.runs) > 1:
        raise LapgraspError(f"give one run CSV (got {len(ns.runs)}: {', '.join(ns.runs)}); identify each separately")
    for name in ns.runs:
        if not name or not Path(name).is_file():
            raise LapgraspError(f"{name!r}: no such file; give a result CSV written by `lapgrasp simulate --out`")
    if ns.max_condition is not None and not (math.isfinite(ns.max_condition) and ns.max_condition >= 1):
        raise LapgraspError(f"--max-condition must be a finite condition number >= 1, got {ns.max_condition:g}")
    for flag in ("start", "stop"):
        value = getattr(ns, flag)
        if value is not None and not math.isfinite(value):
            raise LapgraspError(f"--{flag} must be a finite time [s], got {value:g}")
    runs = [SimulationResult.load(path) for path in ns.runs]
    files = ["identified.json", "identified.md"] + (["noise.csv", "noise.png"] if ns.noise_curve else [])
    out = output_folder(ns.out, inputs=[Path(p) for p in ns.runs], files=files, what="--out")
    run = runs[0]
    ident = identify_result(run, frame=ns.frame, start=ns.start, stop=ns.stop,
                            max_condition=MAX_CONDITION if ns.max_condition is None else ns.max_condition)
    curve = None
    if ns.noise_curve:
        curve = noise_curve(run, np.array([0.0, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 3e-2, 1e-1]), frame=ns.frame,
                            start=ns.start, stop=ns.stop)
    with write_together():  # all or nothing, as a run's files
        written = ident.save(out)
        if curve is not None:
            from functools import partial

            from .plots import plot_noise_curve

            lines = ["noise_fraction_of_rms,relative_parameter_error"]
            lines += [f"{a:.6g},{b:.6g}" for a, b in zip(*curve, strict=True)]
            atomic_write_text(out / "noise.csv", "\n".join(lines) + "\n")
            atomic_write(out / "noise.png", partial(plot_noise_curve(*curve).savefig, dpi=110))
            written += [out / "noise.csv", out / "noise.png"]
    print(f"{ident.samples} samples over [{ident.start:g}, {ident.stop:g}] s, condition number {ident.condition:.4g}")
    print(ident.table())
    for path in written:
        print(f"wrote {path}")
    return 0


def cmd_demo(ns: argparse.Namespace) -> int:
    """``lapgrasp demo``: the grasper's summary, then the paper's Section 5 into ``OUT/paper``.

    Args:
        ns: The parsed command line.
    """
    output_folder(ns.out, what="--out")
    print(load_robot(DEFAULT_ROBOT).summary())
    print()
    return cmd_paper(argparse.Namespace(out=str(Path(ns.out) / "paper"), format="csv", full_rate=False))


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line (``lapgrasp CMD: error: ...``) like every other error."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


#: An example of each subcommand, shown by its ``--help``.
EXAMPLES = {
    "check": "lapgrasp check lapgrasp --joints wrist_pitch wrist_yaw",
    "urdf": "lapgrasp urdf urdf/lapgrasp.urdf.xacro --arg housing_length=0.3 -o out/grasper.urdf",
    "simulate": "lapgrasp simulate paper-fig7 --out out/fig7",
    "view": "lapgrasp view paper-fig8 --html out/fig8.html",
    "viewer": "lapgrasp viewer --port 7000",
    "tune": "lapgrasp tune paper-fig7 --save-dir out/tuned",
    "sweep": "lapgrasp sweep section5-gains --out out/gains.parquet",
    "report": "lapgrasp report out/gains.parquet --out out/report",
    "paper": "lapgrasp paper --out out/paper",
    "compare": "lapgrasp compare --short --plant section5 --out out/compare",
    "identify": "lapgrasp identify out/excite/section5-excite.csv --out out/identified",
    "demo": "lapgrasp demo --out out",
}


def _command(sub: Any, name: str, help: str) -> argparse.ArgumentParser:  # noqa: A002 - argparse's own name
    """A subcommand whose ``--help`` describes it and shows its example from :data:`EXAMPLES`."""
    parser: argparse.ArgumentParser = sub.add_parser(
        name, help=help, description=help[0].upper() + help[1:] + ".", epilog=f"example:\n  {EXAMPLES[name]}",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    return parser


def build_parser() -> argparse.ArgumentParser:
    """The ``lapgrasp`` command's parser: the limits' options and every subcommand."""
    parser = _Parser(prog="lapgrasp", description="lapgrasp: computed-torque control of a laparoscopic grasper, "
                     "simulated and shown in the browser. `lapgrasp COMMAND --help` describes each command.")
    parser.add_argument("--version", action="version", version=f"lapgrasp {__version__}")
    for name, default in limits.DEFAULTS.items():
        flag = "--" + name.replace("_", "-")
        parser.add_argument(flag, type=int, metavar="N", dest=name,
                            help=f"raise the limit on {name.removeprefix('max_').replace('_', ' ')} (default "
                                 f"{default:,})")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = _command(sub, "check", help="validate a robot description and print its summary")
    p.add_argument("source", help=".xacro/.urdf path, example-robot-data:NAME, or a shipped name (lapgrasp, ...)")
    p.add_argument("--joints", nargs="+", metavar="JOINT", help="keep only these joints free (lock the rest)")
    p.add_argument("--arg", action="append", metavar="NAME=VALUE", help="xacro argument (repeatable)")
    p.add_argument("--samples", type=int, default=256, help="configurations sampled for the M(q) bounds")
    p.set_defaults(func=cmd_check)

    p = _command(sub, "urdf", help="render a xacro file to URDF")
    p.add_argument("xacro", help="the .xacro file")
    p.add_argument("--arg", action="append", metavar="NAME=VALUE", help="xacro argument (repeatable)")
    p.add_argument("-o", "--output", required=True, help="the URDF file to write")
    p.set_defaults(func=cmd_urdf)

    p = _command(sub, "simulate", help="run a scenario; write its figure, CSV and metrics")
    p.add_argument("scenario", help="a shipped scenario name (paper-fig7, ...) or a TOML file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--backend", choices=BACKENDS, help="the loop's back-end (default: the scenario's, compiled)")
    p.add_argument("--format", choices=RUN_FORMATS, default="csv",
                   help="csv (with a .json of what ran) or parquet (one file, what ran inside; needs pyarrow)")
    rate = p.add_mutually_exclusive_group()
    rate.add_argument("--record-dt", type=float, metavar="SECONDS",
                      help="the file's rows every SECONDS, a multiple of dt (default: the scenario's record_dt, else "
                           "about 2 MB of CSV); the metrics are over every step")
    rate.add_argument("--full-rate", action="store_true", help="a row per step")
    p.set_defaults(func=cmd_simulate)

    p = _command(sub, "view", help="show a scenario or a saved result in the browser, live or as an HTML replay")
    p.add_argument("target", help="a scenario (name or TOML file) or a run (.csv or .parquet) written by "
                                  "`simulate --out`")
    p.add_argument("--html", metavar="FILE", help="write a self-contained HTML replay")
    p.add_argument("--live", action="store_true", help="play it in the live viewer")
    p.add_argument("--zmq-url", help="attach to a running `lapgrasp viewer` instead of starting one")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed, x real time (live)")
    p.add_argument("--compare", metavar="TARGET", help="a second scenario or result, shown beside the first")
    p.add_argument("--backend", choices=BACKENDS, help="the loop's back-end for scenarios (default: compiled)")
    p.set_defaults(func=cmd_view)

    p = _command(sub, "viewer", help="serve the Meshcat viewer (loopback only unless --host says otherwise)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on")
    p.add_argument("--port", type=int, help="web port (default: first free from 7000)")
    p.add_argument("--zmq-port", type=int, help="ZeroMQ port (default: first free from 6000)")
    p.set_defaults(func=cmd_viewer)

    p = _command(sub, "tune", help="tune a scenario's gains in the browser: every change re-simulates the run")
    p.add_argument("scenario", help="a shipped scenario name (paper-fig7, ...) or a TOML file")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default loopback only)")
    p.add_argument("--port", type=int, default=5006, help="web port (default 5006)")
    p.add_argument("--save-dir", default=".", help="folder that 'Save scenario' writes into (default: here)")
    p.add_argument("--max-sessions", type=int, default=DEFAULT_MAX_SESSIONS, metavar="N",
                   help=f"browser tabs tuning at once, about 22 MB each (default {DEFAULT_MAX_SESSIONS}); "
                        "a tab past them shows one line saying so")
    p.set_defaults(func=cmd_tune)

    p = _command(sub, "sweep", help="run a gain study into a Parquet table (resumable)")
    p.add_argument("study", help="a shipped study name (section5-gains) or a TOML file")
    p.add_argument("--out", required=True, help="the results table (.parquet); a rerun skips finished points")
    p.add_argument("--workers", type=int, help="local worker processes")
    p.add_argument("--scheduler", help="a Dask scheduler, tcp://HOST:PORT, or tls://HOST:PORT with its certificates "
                                       "in Dask's config (DASK_DISTRIBUTED__COMM__TLS__CA_FILE, ...)")
    p.add_argument("--dask-local", type=int, metavar="N",
                   help="start a Dask LocalCluster of N workers on 127.0.0.1, TLS with a certificate of this run's "
                        "alone, so no other process can use it")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)

    p = _command(sub, "report", help="heatmaps, Pareto front and best gains of a study table")
    p.add_argument("results", help="a table written by `lapgrasp sweep`")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_report)

    p = _command(sub, "paper", help="reproduce the paper's Section 5 (Figs. 6-9) into a folder")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--format", choices=RUN_FORMATS, default="csv", help="the runs' files: csv (default) or parquet")
    p.add_argument("--full-rate", action="store_true",
                   help="a row per step in the runs' files (default: about 2 MB of CSV each; the metrics are over "
                        "every step)")
    p.set_defaults(func=cmd_paper)

    p = _command(sub, "compare", help="PD, integral laws, anti-windup and the momentum observer side by side: "
                                       "tremor, saturation, model error")
    p.add_argument("--out", required=True, help="output folder: compare.md, compare.json and figures")
    p.add_argument("--plant", action="append", choices=("section5", "grasper", "panda-trocar"),
                   help="only this plant (repeatable; default section5 and grasper); panda-trocar, alone: the "
                        "joint-space baseline against task-space PD and PD+I through a trocar (trocar.md)")
    p.add_argument("--short", action="store_true", help="shorter tremor runs and three model scales (quick look)")
    p.add_argument("--payload", action="store_true",
                   help="instead: a payload grasped mid-run, PD, integral, observer and adaptive (payload.md)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="worker processes (default: one per core; 1: this process)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_compare)

    p = _command(sub, "identify", help="least-squares base parameters of a run, beside the URDF's (identification)")
    p.add_argument("runs", nargs="+", metavar="RUN",
                   help="a run written by `lapgrasp simulate --out` (.csv or .parquet)")
    p.add_argument("--out", required=True, help="output folder: identified.json and identified.md")
    p.add_argument("--frame", help="identify the payload this frame holds (from the run's grasp on), not the robot")
    p.add_argument("--start", type=float, help="first time [s] used (default: the run's, or the grasp's)")
    p.add_argument("--stop", type=float, help="last time [s] used (default: the run's end)")
    p.add_argument("--max-condition", type=float, help="refuse runs worse conditioned than this (default 1e5)")
    p.add_argument("--noise-curve", action="store_true",
                   help="also the parameter error against measurement noise (noise.csv, noise.png)")
    p.set_defaults(func=cmd_identify)

    p = _command(sub, "demo", help="the grasper's summary, then the paper's Section 5 into OUT/paper")
    p.add_argument("--out", default="out", help="output folder")
    p.set_defaults(func=cmd_demo)

    commands = _subcommands(parser)
    for name in PACKAGE_DIR_COMMANDS:
        commands[name].add_argument(
            "--package-dir", action="append", metavar="DIR", dest="package_dirs",
            help="a folder holding the ROS packages that package://PKG/... mesh URIs name (repeatable); searched "
                 "first, then ROS_PACKAGE_PATH, for every robot the command loads (local worker processes too)")
    return parser


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The subcommands' parsers of ``parser``, by name."""
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lapgrasp`` console script.

    Args:
        argv: The arguments (default: the process's).

    Returns:
        The exit status: 0, 2 for an error, 130 when interrupted.
    """
    _encodable_output()
    parser = build_parser()
    ns = parser.parse_args(argv)
    _log_to_stderr()
    func: Callable[[argparse.Namespace], int] = ns.func
    chosen = {name: getattr(ns, name) for name in limits.DEFAULTS if getattr(ns, name) is not None}
    interrupts: list[int] = []
    try:
        with _noting_interrupts(interrupts), _warnings_in_one_line(ns.command):
            for name, value in chosen.items():
                if value < 1:
                    raise LapgraspError(f"--{name.replace('_', '-')} must be >= 1, got {value}")
            package_dirs = _package_dirs(getattr(ns, "package_dirs", None))  # before anything runs
            with limits.raised(**chosen), _packages_searched(package_dirs):
                return func(ns)
    except KeyboardInterrupt:
        print(f"lapgrasp {ns.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        if interrupts or _interrupted(e):  # raised while stopping for Ctrl-C (a Dask connection closing, say)
            print(f"lapgrasp {ns.command}: interrupted", file=sys.stderr)
            return 130
        if not isinstance(e, (LapgraspError, OSError)):
            raise
        if isinstance(e, LapgraspError):
            print(f"lapgrasp {ns.command}: error: {_command_line_words(_one_line(e))}", file=sys.stderr)
        else:  # a full disk, a file that vanished: what the system said, on one line
            where = f"{e.filename}: " if e.filename else ""
            print(f"lapgrasp {ns.command}: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2


class _StderrHandler(logging.Handler):
    """The library's messages (compiles) as bare lines on ``sys.stderr`` as it is at the time (a test's too)."""

    def emit(self, record: logging.LogRecord) -> None:
        """Print the record's message.

        Args:
            record: The log record.
        """
        print(record.getMessage(), file=sys.stderr, flush=True)


@contextlib.contextmanager
def _warnings_in_one_line(command: str) -> Iterator[None]:
    """Lapgrasp's warnings as ``lapgrasp COMMAND: warning: ...`` on one line; other libraries' as they are."""
    with warnings.catch_warnings():
        default = warnings.showwarning

        def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                 file: TextIO | None = None, line: str | None = None) -> None:
            if issubclass(category, LapgraspWarning):
                text = _one_line(message if isinstance(message, BaseException) else Warning(message))
                print(f"lapgrasp {command}: warning: {command_line(text.removeprefix('lapgrasp: '))}",
                      file=sys.stderr, flush=True)
            else:
                default(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        yield


def _log_to_stderr() -> None:
    """Show the ``lapgrasp`` logger's INFO messages (a cold compile, its time) on stderr, once a process."""
    log = logging.getLogger("lapgrasp")
    if not any(isinstance(h, _StderrHandler) for h in log.handlers):
        log.addHandler(_StderrHandler())
    log.setLevel(logging.INFO)


@contextlib.contextmanager
def _noting_interrupts(interrupts: list[int]) -> Iterator[None]:
    """Note each SIGINT in ``interrupts`` (then raise KeyboardInterrupt, as Python does).

    Whatever a Ctrl-C makes fail on its way out (a Dask connection closing, a worker pool
    shutting down) is then reported as the interruption it is, whether or not the error
    carries the KeyboardInterrupt in its chain. Outside the main thread, signals are not ours.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_sigint(signum: int, frame: object) -> None:
        interrupts.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _interrupted(e: BaseException) -> bool:
    """Whether ``e`` was raised while a KeyboardInterrupt was being handled."""
    seen = set()
    cause: BaseException | None = e
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return True
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return False


#: What a character the terminal's encoding cannot print becomes (the metrics' ``N\u00b2m\u00b2s``, say) before
#: the fallback ``\xNN``: ASCII that reads the same (superscripts, micro, degree, dashes, quotes, comparisons).
_ASCII_SUBSTITUTES = {"\u00b2": "^2", "\u00b3": "^3", "\u00b5": "u", "\u00b0": " deg", "\u00b1": "+-",
                      "\u00d7": "x", "\u00b7": " ", "\u2212": "-", "\u2013": "-", "\u2014": "--", "\u2264": "<=",
                      "\u2265": ">=", "\u2248": "~", "\u2026": "...", "\u2018": "'", "\u2019": "'",
                      "\u201c": '"', "\u201d": '"'}
#: The codec error handler :func:`_encodable_output` gives stdout and stderr.
_ENCODE_ERRORS = "lapgrasp-ascii-substitute"
#: The error handlers it replaces: Python's defaults for stdout (strict) and stderr (backslashreplace).
_REPLACED = ("strict", "backslashreplace")


def _substitute(error: UnicodeError) -> tuple[str, int]:
    """A codec error handler: :data:`_ASCII_SUBSTITUTES`, else a backslash escape, for what cannot be encoded."""
    if not isinstance(error, UnicodeEncodeError):
        raise error
    text = error.object[error.start:error.end]
    return "".join(_ASCII_SUBSTITUTES.get(c) or c.encode("ascii", "backslashreplace").decode("ascii")
                   for c in text), error.end


def _encodable_output() -> None:
    """Make stdout and stderr print what their encoding cannot (``PYTHONIOENCODING=ascii``) as ASCII.

    Characters the encoding has are printed as before; the others become :data:`_ASCII_SUBSTITUTES` or a
    backslash escape, instead of a UnicodeEncodeError after every output is written.
    """
    import codecs

    try:
        codecs.lookup_error(_ENCODE_ERRORS)
    except LookupError:
        codecs.register_error(_ENCODE_ERRORS, _substitute)
    for stream in (sys.stdout, sys.stderr):
        encoding = getattr(stream, "encoding", None)
        reconfigure = getattr(stream, "reconfigure", None)
        if not encoding or reconfigure is None or getattr(stream, "errors", "strict") not in _REPLACED:
            continue  # not a text stream to change, or one that already replaces its own way
        try:
            "".join(_ASCII_SUBSTITUTES).encode(encoding)
            continue  # it prints them all
        except (LookupError, UnicodeEncodeError):
            pass
        with contextlib.suppress(AttributeError, OSError, ValueError):
            reconfigure(errors=_ENCODE_ERRORS)


def _one_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


if __name__ == "__main__":
    sys.exit(main())
