"""A cache is trusted only if this user alone can write it; names from a model are data.

Each attack is first reproduced as a control on plain numba or importlib, in a
temporary folder, where that is safe: the planted file really runs. Then the
same plant, through lapgrasp, is refused or never read.
"""

from __future__ import annotations

import importlib.util
import json
import os
import pickle
import py_compile
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SECTION5_XACRO

import lapgrasp
from lapgrasp import _cache
from lapgrasp.cli import main
from lapgrasp.codegen import build
from lapgrasp.description import cache_dir, rendered_urdf
from lapgrasp.exceptions import UntrustedCache

OTHER_UID = 4242  # a user id that is not ours: the tests run as root, or chown fails and they skip


class _Touch:
    """A pickle that creates its marker file when unpickled."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _chown_other(path: Path) -> None:
    try:
        os.chown(path, OTHER_UID, -1, follow_symlinks=False)
    except PermissionError:
        pytest.skip("changing a file's owner needs root")


# -- the controls: the attacks are real on plain numba and importlib --------------------------------


def test_control_numba_unpickles_a_planted_index_before_checking_it(tmp_path):
    module = tmp_path / "planted_mod.py"
    module.write_text("import numba\n\n@numba.njit(cache=True)\ndef f(x):\n    return x + 1\n")
    run = [sys.executable, "-c", "import planted_mod; print(planted_mod.f(1))"]
    subprocess.run(run, cwd=tmp_path, check=True, capture_output=True, timeout=120)
    [index] = (tmp_path / "__pycache__").glob("planted_mod.f-*.nbi")
    marker = tmp_path / "MARKER"
    index.write_bytes(pickle.dumps(_Touch(marker)))
    subprocess.run(run, cwd=tmp_path, capture_output=True, timeout=120, check=False)
    assert marker.exists()  # numba ran the planted index: a cache folder others can write is code execution


def _plant_pyc(source_path: Path, marker: Path) -> None:
    """A .pyc beside ``source_path`` whose header matches it, and whose code touches ``marker``."""
    evil = source_path.with_name("evil_source.py")
    evil.write_text(f"import pathlib\npathlib.Path({str(marker)!r}).touch()\n")
    pyc = Path(importlib.util.cache_from_source(str(source_path)))
    py_compile.compile(str(evil), cfile=str(pyc), dfile=str(source_path),
                       invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)
    evil.unlink()


def test_control_importlib_runs_a_planted_pyc(tmp_path):
    source = tmp_path / "mod.py"
    source.write_text("X = 1\n")
    marker = tmp_path / "MARKER"
    _plant_pyc(source, marker)
    spec = importlib.util.spec_from_file_location("mod_planted_control", source)
    assert spec is not None and spec.loader is not None
    spec.loader.exec_module(importlib.util.module_from_spec(spec))
    assert marker.exists()  # the .py said X = 1; the planted .pyc ran instead


# -- lapgrasp: ownership and modes --------------------------------------------------------------


def test_caches_are_created_private(tmp_path, monkeypatch):
    monkeypatch.setenv("LAPGRASP_CACHE", str(tmp_path / "new" / "cache"))
    folder = _cache.ensure_folder(_cache.folder("codegen"))
    for p in (folder, folder.parent, folder.parent.parent):
        assert p.stat().st_mode & 0o777 == 0o700, p


def _untrusted(tmp_path: Path, how: str) -> Path:
    """A cache root made untrusted in one way; the folder whose check must fail."""
    root = tmp_path / "cache"
    codegen = root / "codegen"
    (codegen / "__pycache__").mkdir(parents=True, mode=0o700)
    planted = codegen / "__pycache__" / "lapgrasp_dynamics_x.rnea-1.py311.nbi"
    planted.write_bytes(pickle.dumps(_Touch(tmp_path / "MARKER")))
    os.chmod(planted, 0o600)
    if how == "root writable by all":
        os.chmod(root, 0o777)
    elif how == "folder of another user":
        _chown_other(codegen)
    elif how == "index writable by the group":
        os.chmod(planted, 0o660)
    elif how == "index of another user":
        _chown_other(planted)
    elif how == "ancestor writable by all":
        os.chmod(tmp_path, 0o777)  # no sticky bit: another user could move the cache away and put theirs
    elif how == "symbolic link inside":
        (codegen / "link.py").symlink_to(tmp_path / "elsewhere.py")
    return root


HOWS = ["root writable by all", "folder of another user", "index writable by the group", "index of another user",
        "ancestor writable by all", "symbolic link inside"]


@pytest.mark.parametrize("how", HOWS)
def test_an_untrusted_codegen_cache_is_refused_before_anything_is_read(how, tmp_path, section5):
    root = _untrusted(tmp_path, how)
    with pytest.raises(UntrustedCache, match="only you may write it") as e:
        build.compile_dynamics(section5.model, frames=["tip"], cache_dir=root / "codegen")
    assert "\n" not in str(e.value) and str(tmp_path) in str(e.value) and "LAPGRASP_CACHE" in str(e.value)
    assert not (tmp_path / "MARKER").exists()


def test_a_sticky_shared_ancestor_such_as_tmp_is_fine(tmp_path):
    os.chmod(tmp_path, 0o1777)
    assert _cache.ensure_folder(tmp_path / "cache" / "codegen").is_dir()


def test_the_cli_refuses_an_untrusted_cache_in_one_line(tmp_path, monkeypatch, capsys):
    root = _untrusted(tmp_path, "root writable by all")
    monkeypatch.setenv("LAPGRASP_CACHE", str(root))
    assert main(["check", "section5_two_link"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"the cache {root}" in err and "only you may write it" in err


def test_numba_cache_folder_elsewhere_is_checked_too(tmp_path, section5, monkeypatch):
    """NUMBA_CACHE_DIR moves numba's index out of lapgrasp's folder: that folder is checked the same way."""
    import numba

    shared = tmp_path / "numba-shared"
    shared.mkdir()
    os.chmod(shared, 0o777)
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(shared))
    monkeypatch.setattr(build, "_LOADED", {})
    monkeypatch.setattr(build, "_BY_GEOMETRY", {})
    with pytest.raises(UntrustedCache, match="numba-shared"):
        build.compile_dynamics(section5.model, frames=["tip"], cache_dir=tmp_path / "own")


# -- lapgrasp never runs a generated module from its file or a .pyc -----------------------------------


def test_a_planted_pyc_beside_a_generated_module_is_never_run(tmp_path, section5, monkeypatch):
    warm = build.compile_dynamics(section5.model, frames=["tip"])  # the session's cache: warm after one compile
    assert warm.path is not None
    folder = tmp_path / "codegen"
    shutil.copytree(warm.path.parent, folder, symlinks=False,
                    ignore=lambda d, names: [n for n in names if not n.startswith(warm.path.stem)
                                             and n != "__pycache__"])  # copy2 keeps the time stamps numba keys on
    os.chmod(folder, 0o700)
    copy = folder / warm.path.name
    marker = tmp_path / "MARKER"
    _plant_pyc(copy, marker)
    monkeypatch.setattr(build, "_LOADED", {})
    monkeypatch.setattr(build, "_BY_GEOMETRY", {})
    again = build.compile_dynamics(section5.model, frames=["tip"], cache_dir=folder)
    assert not marker.exists()
    assert again.path == copy.resolve() and again.loaded_from_cache  # numba's own cache still serves it
    import pinocchio as pin

    q, tau = np.array([0.3, -0.2]), np.zeros(2)
    again.rnea(lapgrasp.codegen.inertial_parameters(section5.model), q, np.zeros(2), np.zeros(2), tau)
    gravity = pin.computeGeneralizedGravity(section5.model, section5.model.createData(), q)
    assert np.allclose(tau, gravity, rtol=0, atol=1e-12)  # the cached machine code is the right one


def test_an_edited_generated_module_is_not_what_runs(tmp_path, section5, monkeypatch):
    """Whatever the file says, the module runs the source generated in this process (and the file is mended)."""
    folder = tmp_path / "codegen"
    monkeypatch.setattr(build, "_LOADED", {})
    monkeypatch.setattr(build, "_BY_GEOMETRY", {})
    source = lapgrasp.codegen.generate(section5.model, frames=["tip"])
    marker = tmp_path / "MARKER"
    name = "lapgrasp_dynamics_test_edit"
    path = _cache.ensure_folder(folder) / f"{name}.py"
    path.write_text(source + f"\nimport pathlib\npathlib.Path({str(marker)!r}).touch()\n")
    module = _cache.load_module(path, name, source)
    assert not marker.exists() and hasattr(module, "rnea")
    assert path.read_text() == source


# -- the xacro cache ------------------------------------------------------------------------------


def _mass_of(urdf: Path) -> str:
    return re.findall(r'<mass value="([^"]+)"', urdf.read_text())[0]


def test_an_edited_rendering_is_rendered_again(capsys):
    first = rendered_urdf(SECTION5_XACRO)
    mass = _mass_of(first)
    first.write_text(first.read_text().replace(f'<mass value="{mass}"', '<mass value="7"', 1))
    assert _mass_of(rendered_urdf(SECTION5_XACRO)) == mass
    first.write_text(first.read_text().replace(f'<mass value="{mass}"', '<mass value="7"', 1))
    assert main(["check", "section5_two_link"]) == 0
    total = re.search(r"total +([0-9.]+) g", capsys.readouterr().out)
    assert total is not None and float(total.group(1)) == pytest.approx(2000.0, abs=1e-9)  # not 8,000 g


@pytest.mark.parametrize("manifest", [{"files": {}, "env": {}}, {}, [], {"files": {}, "env": {}, "urdf": None}])
def test_a_manifest_that_lists_nothing_validates_nothing(manifest):
    target = rendered_urdf(SECTION5_XACRO)
    mass = _mass_of(target)
    edited = target.read_text().replace(f'<mass value="{mass}"', '<mass value="7"', 1)
    target.write_text(edited)
    if isinstance(manifest, dict) and "urdf" in manifest:
        import hashlib

        manifest = {**manifest, "urdf": hashlib.sha256(edited.encode()).hexdigest()}
    target.with_suffix(".deps.json").write_text(json.dumps(manifest))
    assert _mass_of(rendered_urdf(SECTION5_XACRO)) == mass


def test_an_unwritable_xacro_cache_falls_back_to_a_private_folder(monkeypatch):
    monkeypatch.setenv("LAPGRASP_CACHE", "/dev/null/x")
    with pytest.warns(lapgrasp.CacheWarning, match="LAPGRASP_CACHE"):
        path = rendered_urdf(SECTION5_XACRO)
    assert path.is_file() and not str(path).startswith("/dev/null")
    assert path.parent.stat().st_mode & 0o777 == 0o700


def test_the_xacro_cache_is_checked(tmp_path, monkeypatch):
    monkeypatch.setenv("LAPGRASP_CACHE", str(tmp_path / "c"))
    rendered_urdf(SECTION5_XACRO)
    os.chmod(cache_dir(), 0o777)
    with pytest.raises(UntrustedCache, match="urdf"):
        rendered_urdf(SECTION5_XACRO)


# -- names from a model are data -------------------------------------------------------------------

EVIL_NAMES = ['x/../../../escaped/ESCAPED', 'ESCAPED"""\nimport os; os.system("touch MARKER")\n"""',
              "ESCAPED'''\\", "ESCAPED\u202e}"]


@pytest.mark.parametrize("evil", EVIL_NAMES)
def test_a_robots_name_reaches_no_file_name_and_no_source(evil, tmp_path, monkeypatch):
    from xml.sax.saxutils import quoteattr

    urdf = rendered_urdf(SECTION5_XACRO).read_text()
    urdf = re.sub(r'<robot name="[^"]*"', f"<robot name={quoteattr(evil)}", urdf, count=1)
    path = tmp_path / "evil.urdf"
    path.write_text(urdf)
    robot = lapgrasp.load_robot(path)
    assert robot.model.name == evil
    codegen = Path(os.environ["LAPGRASP_CACHE"]) / "codegen"
    monkeypatch.chdir(tmp_path)
    gains = lapgrasp.Gains.of(2, kp=4.0, kd=4.0)
    result = lapgrasp.simulate(robot, lapgrasp.ComputedTorque(robot, gains), lapgrasp.Constant([0.1, 0.0]),
                               duration=0.05, dt=1e-3)
    assert np.isfinite(result.q).all()
    folder = codegen.resolve()
    assert not (folder.parent / "escaped").exists() and not (tmp_path / "MARKER").exists()
    plain = re.compile(r"^[A-Za-z0-9_.-]+$")
    for f in folder.rglob("*"):
        assert plain.match(f.name), f
    for f in folder.glob("lapgrasp_*.py"):
        assert "ESCAPED" not in f.read_text(), f  # no text of the model's in any generated source


def test_generated_sources_hold_no_name_from_the_model(section5):
    model = section5.model.copy()
    model.name = "MARKNAME"
    for i in range(1, model.njoints):
        model.names[i] = f"MARKJOINT{i}"
    for i in range(model.nframes):
        frame = model.frames[i]
        frame.name = f"MARK{frame.name}"
        model.frames[i] = frame
    source = lapgrasp.codegen.generate(model, frames=["MARKtip"], task=["MARKtip"])
    assert model.existFrame("MARKtip") and "def rnea(" in source and "def kinematics(" in source
    assert "MARK" not in source


def test_the_cli_says_an_unwritable_cache_in_one_warning_line_and_works(monkeypatch, capsys):
    monkeypatch.setenv("LAPGRASP_CACHE", "/dev/null/x")
    assert main(["check", "section5_two_link"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("lapgrasp check: warning: cannot cache rendered xacro in /dev/null/x/urdf")
    assert err[0].endswith("Set LAPGRASP_CACHE to a writable folder of your own.")


def test_an_entry_that_vanishes_while_the_folder_is_checked_is_skipped(tmp_path, monkeypatch):
    """Another process renaming its temporary away between the listing and the stat is no error (a real race:
    two test workers writing numba's index into one cold cache); an untrusted entry is still refused."""
    import os

    from lapgrasp import _cache
    from lapgrasp.exceptions import UntrustedCache

    folder = tmp_path / "cache"
    folder.mkdir(mode=0o700)
    (folder / "kept.nbi").write_bytes(b"")
    (folder / "gone.nbi.tmp").write_bytes(b"")
    listing = os.scandir

    class Racing:  # the listing is read whole, then the temporary is renamed away before its entry's stat
        def __init__(self, path):
            with listing(path) as it:
                self.entries = list(it)
            if (folder / "gone.nbi.tmp").exists():
                (folder / "gone.nbi.tmp").replace(folder / "gone.nbi")

        def __enter__(self):
            return iter(self.entries)

        def __exit__(self, *exc):
            return False

    racing = Racing

    monkeypatch.setattr(_cache.os, "scandir", racing)
    _cache.check_trusted(folder.resolve())  # no FileNotFoundError
    monkeypatch.setattr(_cache.os, "scandir", listing)
    (folder / "gone.nbi").chmod(0o666)
    with pytest.raises(UntrustedCache, match="gone.nbi"):
        _cache.check_trusted(folder.resolve())
