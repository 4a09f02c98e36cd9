"""Optional extras: a feature whose dependencies are missing says, in one line, which pip install brings them."""

from __future__ import annotations

import sys

import pytest

import lapgrasp
from lapgrasp.cli import main


def _without(monkeypatch, *modules):
    for name in modules:  # None in sys.modules: 'import name' raises ImportError, as if never installed
        monkeypatch.setitem(sys.modules, name, None)


def test_the_viewer_without_meshcat(monkeypatch, section5):
    from lapgrasp.viewer import Viewer

    _without(monkeypatch, "meshcat")
    with pytest.raises(lapgrasp.MissingExtra, match="the viewer needs meshcat, which is not installed: "
                       "pip install 'lapgrasp\\[viewer\\]'") as info:
        Viewer(section5)
    assert info.value.extra == "viewer" and isinstance(info.value, ImportError)


def test_a_study_without_pyarrow_or_dask(monkeypatch, tmp_path):
    from lapgrasp.studies import from_mapping, run_study

    study = from_mapping({"base": "paper-fig7", "duration": 0.05, "integrator": "euler",
                          "parameters": {"kp": {"values": [1.0, 2.0]}}})
    _without(monkeypatch, "pyarrow", "pyarrow.parquet")
    with pytest.raises(lapgrasp.MissingExtra, match="pip install 'lapgrasp\\[studies\\]'"):
        run_study(study, tmp_path / "s.parquet")
    monkeypatch.undo()
    _without(monkeypatch, "distributed")
    with pytest.raises(lapgrasp.MissingExtra, match="a Dask executor needs dask\\[distributed\\]"):
        run_study(study, tmp_path / "s.parquet", dask_local=1)
    assert not any(tmp_path.iterdir())  # refused before anything was written


def test_tuning_without_bokeh_and_the_cli_says_it_in_one_line(monkeypatch, capsys, tmp_path):
    from lapgrasp.tuning import application

    _without(monkeypatch, "bokeh")
    with pytest.raises(lapgrasp.MissingExtra, match="tuning needs bokeh.*pip install 'lapgrasp\\[tune\\]'"):
        application("paper-fig7")
    assert main(["tune", "paper-fig7", "--save-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'lapgrasp[tune]'" in err
