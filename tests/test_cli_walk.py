"""Every subcommand, every argument, a bad value of its kind: one line, exit 2, no traceback, nothing written.

Each argument of every subcommand is classified in :data:`KINDS`; the
meta-test fails when a new argument is added without a kind, so the walk
always covers the whole command line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest
from conftest import GRASPER_XACRO

from lapgrasp.cli import build_parser, main

#: (subcommand, dest) -> kind of the value; None: a flag with no value to get wrong.
KINDS = {
    ("check", "source"): "input", ("check", "joints"): "joints", ("check", "arg"): "xacro-arg",
    ("check", "samples"): "count",
    ("urdf", "xacro"): "input", ("urdf", "arg"): "xacro-arg", ("urdf", "output"): "output-file",
    ("simulate", "scenario"): "input", ("simulate", "out"): "output-folder", ("simulate", "backend"): "choice",
    ("simulate", "format"): "choice", ("paper", "format"): "choice", ("simulate", "record_dt"): "positive",
    ("simulate", "full_rate"): None, ("paper", "full_rate"): None,
    ("view", "target"): "input", ("view", "html"): "output-file", ("view", "live"): None,
    ("view", "zmq_url"): "url", ("view", "speed"): "positive", ("view", "compare"): "input",
    ("view", "backend"): "choice",
    ("viewer", "host"): "host", ("viewer", "port"): "port", ("viewer", "zmq_port"): "port",
    ("sweep", "study"): "input", ("sweep", "out"): "output-file", ("sweep", "workers"): "count",
    ("sweep", "scheduler"): "url", ("sweep", "dask_local"): "count", ("sweep", "quiet"): None,
    ("report", "results"): "input", ("report", "out"): "output-folder",
    ("paper", "out"): "output-folder",
    ("compare", "out"): "output-folder", ("compare", "plant"): "choice", ("compare", "short"): None,
    ("compare", "workers"): "count", ("compare", "quiet"): None, ("compare", "payload"): None,
    ("identify", "runs"): "input", ("identify", "out"): "output-folder", ("identify", "frame"): "frame",
    ("identify", "start"): "time", ("identify", "stop"): "time", ("identify", "max_condition"): "positive",
    ("identify", "noise_curve"): None,
    ("demo", "out"): "output-folder",
    ("tune", "scenario"): "input", ("tune", "host"): "host", ("tune", "port"): "port",
    ("tune", "save_dir"): "output-folder", ("tune", "max_sessions"): "count",
    ("check", "package_dirs"): "input-folder", ("simulate", "package_dirs"): "input-folder",
    ("view", "package_dirs"): "input-folder", ("tune", "package_dirs"): "input-folder",
    ("sweep", "package_dirs"): "input-folder", ("identify", "package_dirs"): "input-folder",
}


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _arguments(sub: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in sub._actions if not isinstance(a, argparse._HelpAction)]


def test_every_argument_has_a_kind():
    seen = {(name, a.dest) for name, sub in _subparsers().items() for a in _arguments(sub)}
    assert seen == set(KINDS), f"classify in KINDS: {sorted(seen - set(KINDS))}; stale: {sorted(set(KINDS) - seen)}"


@pytest.fixture(scope="module")
def place(tmp_path_factory):
    """Inputs the walk needs: a garbage file, a folder, a small study and its table."""
    root = tmp_path_factory.mktemp("walk")
    (root / "garbage.bin").write_bytes(bytes(range(256)) * 8)
    (root / "folder").mkdir()
    (root / "a-file").write_text("not a folder")
    study = root / "tiny.toml"
    study.write_text('name = "tiny"\nbase = "paper-fig7"\nmethod = "grid"\nduration = 0.05\nintegrator = "euler"\n'
                     '[parameters]\nkp = { values = [1.0, 2.0] }\n')
    assert main(["sweep", str(study), "--out", str(root / "tiny.parquet"), "--quiet"]) == 0
    assert main(["simulate", "paper-fig6", "--out", str(root / "run")]) == 0
    return root


def _valid(command: str, root: Path, out: Path) -> dict[str, list[str]]:
    """A valid value per argument (by dest) of ``command``; the walk replaces one at a time."""
    return {
        "check": {"source": ["lapgrasp"], "samples": ["--samples", "4"]},
        "urdf": {"xacro": [str(GRASPER_XACRO)], "output": ["-o", str(out / "g.urdf")]},
        "simulate": {"scenario": ["paper-fig6"], "out": ["--out", str(out)]},
        "view": {"target": ["paper-fig6"], "html": ["--html", str(out / "r.html")]},
        "viewer": {},
        "sweep": {"study": [str(root / "tiny.toml")], "out": ["--out", str(out / "s.parquet")],
                  "quiet": ["--quiet"]},
        "report": {"results": [str(root / "tiny.parquet")], "out": ["--out", str(out)]},
        "paper": {"out": ["--out", str(out)]},
        "compare": {"out": ["--out", str(out)], "short": ["--short"], "plant": ["--plant", "section5"],
                    "quiet": ["--quiet"]},
        "demo": {"out": ["--out", str(out)]},
        "identify": {"runs": [str(root / "run" / "paper-fig6.csv")], "out": ["--out", str(out)]},
        "tune": {"scenario": ["paper-fig6"], "save_dir": ["--save-dir", str(out)]},  # every case fails first
    }[command]


def _bad_values(kind: str, root: Path) -> list[str]:
    return {
        "input": ["", str(root / "nonexistent.toml"), str(root / "folder"), str(root / "garbage.bin")],
        "output-file": ["", str(root / "folder"), str(root / "a-file" / "below.x")],
        "output-folder": ["", str(root / "a-file"), str(root / "a-file" / "below")],
        "input-folder": ["", str(root / "nonexistent"), str(root / "a-file"), str(root / "garbage.bin")],
        "count": ["-1", "0", "abc", "1e400"],
        "positive": ["-1", "0", "nan", "inf", "abc"],
        "port": ["-1", "70000", "abc"],
        "host": ["not a host", "203.0.113.999"],
        "url": ["not a url", "tcp://", "http://127.0.0.1:1"],
        "joints": ["no_such_joint"],
        "xacro-arg": ["noequals", "L1=${1}", "nope=1", "L1=__import__('os')"],
        "choice": ["bogus"],
        "frame": ["", "nowhere", "base_link"],
        "time": ["abc", "nan", "inf"],
    }[kind]


def _cases():
    for (command, dest), kind in sorted(KINDS.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        if kind is not None:
            yield pytest.param(command, dest, kind, id=f"{command}-{dest}")


@pytest.mark.parametrize("command, dest, kind", list(_cases()))
def test_a_bad_value_is_one_line_exit_2_and_nothing_written(place, tmp_path, capsys, monkeypatch, command, dest,
                                                            kind):
    sub = _subparsers()[command]
    action = next(a for a in _arguments(sub) if a.dest == dest)
    out = tmp_path / "out"
    cwd = tmp_path / "cwd"  # an empty --out once meant the working directory: nothing may land there either
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    for bad in _bad_values(kind, place):
        argv = {k: list(v) for k, v in _valid(command, place, out).items()}
        if action.option_strings:
            argv[dest] = [action.option_strings[-1], bad]
        else:
            argv[dest] = [bad]
        full = [command] + [x for k, v in argv.items() if not (action.option_strings and k == dest) for x in v]
        if action.option_strings:
            full += argv[dest]
        if command == "view" and dest not in ("html", "live") and "html" not in argv:
            full += ["--html", str(out / "r.html")]
        try:
            code = main(full)
        except SystemExit as e:  # argparse's own refusals
            code = e.code
        captured = capsys.readouterr()
        assert code == 2, f"{full}: exit {code}; {captured.err}"
        assert captured.err.count("\n") == 1 and "Traceback" not in captured.err, f"{full}: {captured.err}"
        assert not out.exists() or not any(out.iterdir()), f"{full} wrote {list(out.iterdir())}"
        assert not any(cwd.iterdir()), f"{full} wrote {list(cwd.iterdir())} into the working directory"


def test_the_walk_sees_no_traceback_from_a_subprocess(tmp_path):
    import subprocess

    proc = subprocess.run([sys.executable, "-m", "lapgrasp", "check", str(tmp_path)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
