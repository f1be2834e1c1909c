"""flightctl installed as a package, not run from the checkout: build the wheel, install it into a fresh venv,
and fly from a directory outside the checkout.

The venv sees the machine's site-packages (``--system-site-packages``), so the dependencies are not
downloaded again; flightctl itself is the wheel's (checked: ``flightctl.__file__`` is inside the venv).
The flight runs with ``NUMBA_DISABLE_JIT=1``: a fresh install would spend about 40 s compiling the kernels
(their numba cache lives beside the installed sources), and what this test is about is the package (its
params, its entry point, its working directory), not the compiler; the same functions run as Python.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _env(tmp: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "FLIGHTCTL_PARAMS", "FLIGHTCTL_FLIGHTS_DIR")}
    env.update(NUMBA_DISABLE_JIT="1", PIP_DISABLE_PIP_VERSION_CHECK="1", HOME=str(tmp / "home"))
    (tmp / "home").mkdir(exist_ok=True)
    return env


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    """(venv bin directory, env): the wheel built from a copy of the checkout, installed into a new venv."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"          # a copy, so that the build leaves nothing (build/, *.egg-info) in the checkout
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", "build", "dist", "*.egg-info", "__pycache__",
                                                             "tests", "benchmarks", "flights", "*-replay", "out",
                                                             ".pytest_cache", "*.nbi", "*.nbc"))
    env = _env(tmp)
    run = lambda *cmd, **kw: subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, **kw)  # noqa: E731
    r = run(sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"), str(src))
    assert r.returncode == 0, r.stdout + r.stderr
    wheels = list((tmp / "dist").glob("flightctl-*.whl"))
    assert len(wheels) == 1, wheels
    r = run(sys.executable, "-m", "venv", "--system-site-packages", str(tmp / "venv"))
    assert r.returncode == 0, r.stdout + r.stderr
    bindir = tmp / "venv" / "bin"
    r = run(str(bindir / "python"), "-m", "pip", "install", "-q", "--no-deps", "--force-reinstall", str(wheels[0]))
    assert r.returncode == 0, r.stdout + r.stderr
    return bindir, env, wheels[0], src


def test_the_wheel_holds_the_params_and_py_typed(venv):
    import zipfile

    names = set(zipfile.ZipFile(venv[2]).namelist())
    yamls = {p.name for p in (ROOT / "params").glob("*.yaml")}
    assert yamls and {f"flightctl/params/{n}" for n in yamls} <= names
    assert "flightctl/py.typed" in names
    assert not any(n.startswith("params/") for n in names)          # no top-level 'params' package


def test_installed_flightctl_flies_from_outside_the_checkout(venv, tmp_path):
    bindir, env = venv[:2]
    work = tmp_path / "elsewhere"
    work.mkdir()
    probe = subprocess.run([str(bindir / "python"), "-c",
                            "import flightctl, flightctl.config as c; print(flightctl.__file__); "
                            "print(c.default_params_dir())"],
                           cwd=work, env=env, capture_output=True, text=True, timeout=60)
    assert probe.returncode == 0, probe.stderr
    module, params = probe.stdout.split()
    venv_dir = bindir.parent.resolve()
    assert Path(module).resolve().is_relative_to(venv_dir), module        # the wheel's, not the checkout's
    assert Path(params).resolve().is_relative_to(venv_dir), params
    assert not Path(params).resolve().is_relative_to(ROOT)

    out = work / "summary.json"
    fly = subprocess.run([str(bindir / "flightctl"), "--in-process", "--profile", "short", "--json", str(out)],
                         cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert fly.returncode == 0, fly.stdout + fly.stderr
    assert "mission completed: landed and disarmed" in fly.stdout
    s = json.loads(out.read_text())
    assert s["completed"] is True and s["failsafe"] is None
    # the default recording goes under the working directory
    assert (list((work / "flights").iterdir())[0] / "flight.csv").is_file()

    version = subprocess.run([str(bindir / "flightctl"), "--version"], cwd=work, env=env, capture_output=True,
                             text=True, timeout=60)
    assert version.returncode == 0 and version.stdout.startswith("flightctl "), version.stdout + version.stderr


def test_the_default_params_are_found_through_importlib_resources_when_installed(venv, tmp_path):
    bindir, env = venv[:2]
    code = ("import importlib.resources as r, flightctl.config as c; "
            "print(r.files('flightctl.params') == c.default_params_dir() == c.bundled_params_dir())")
    r = subprocess.run([str(bindir / "python"), "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "True", r.stdout + r.stderr


def test_installed_params_are_overridden_by_env_dir_file_and_set(venv, tmp_path):
    """FLIGHTCTL_PARAMS, --params, --params-file and --set still override the installed defaults (the installed
    ``flightctl params`` command, run in one interpreter of the venv)."""
    bindir, env = venv[:2]
    mine = tmp_path / "mine"
    shutil.copytree(ROOT / "params", mine, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    text = (mine / "vehicle.yaml").read_text()
    assert "mass_kg: 1.5" in text
    (mine / "vehicle.yaml").write_text(text.replace("mass_kg: 1.5", "mass_kg: 2.5"))
    heavy = tmp_path / "heavy.yaml"
    heavy.write_text(text.replace("mass_kg: 1.5", "mass_kg: 3.5"))
    cases = [({}, []), ({"FLIGHTCTL_PARAMS": str(mine)}, []), ({}, ["--params", str(mine)]),
             ({}, ["--params-file", f"vehicle={heavy}"]), ({}, ["--params", str(mine), "--set", "vehicle.mass_kg=1.9"])]
    script = f"""
import contextlib, io, json, os
from flightctl.cli import main
out = []
for extra, args in {cases!r}:
    os.environ.pop("FLIGHTCTL_PARAMS", None)
    os.environ.update(extra)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["params", "vehicle.mass_kg", *args])
    lines = buf.getvalue().splitlines()
    row = next(ln for ln in lines if ln.startswith("vehicle.mass_kg "))
    out.append([rc, row.split()[1], lines[0]])
print(json.dumps(out))
"""
    r = subprocess.run([str(bindir / "python"), "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    (rc0, m0, src0), (rc1, m1, src1), (rc2, m2, _), (rc3, m3, src3), (rc4, m4, _) = json.loads(r.stdout)
    assert rc0 == rc1 == rc2 == rc3 == rc4 == 0
    assert m0 == "1.5" and "site-packages/flightctl/params/vehicle.yaml" in src0
    assert (m1, src1) == ("2.5", f"# {mine / 'vehicle.yaml'}")
    assert m2 == "2.5"
    assert (m3, src3) == ("3.5", f"# {heavy}")
    assert m4 == "1.9"


def test_an_editable_install_maps_the_params_package_to_the_checkouts_params(venv, tmp_path):
    """``pip install -e``: flightctl.params is the source tree's params/ itself (setuptools' editable finder)."""
    _, env, _, src = venv
    r = subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(tmp_path / "ve")], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    py = tmp_path / "ve" / "bin" / "python"
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "-e", str(src)], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    code = ("import importlib.resources as r, flightctl, flightctl.config as c; "
            "print(flightctl.__file__); print(r.files('flightctl.params')); print(c.default_params_dir())")
    r = subprocess.run([str(py), "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    module, resources, default = r.stdout.split()
    assert Path(module) == src / "flightctl" / "__init__.py"
    assert Path(resources) == Path(default) == src / "params"
