"""bgc installs as a package: a wheel built from the checkout, installed (not editable) into a fresh virtual
environment, checks a model that imports the hydraulics library from a folder outside the checkout."""
import shutil
import subprocess
import sys
import sysconfig
import zipfile

import pytest

from .conftest import ROOT
from .frontend.test_imports import CIRCUIT as MODEL   # a model that imports the hydraulics library



def run(cmd, **kw):
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=600, **kw)
    assert r.returncode == 0, f"{cmd}:\n{r.stdout}\n{r.stderr}"
    return r


@pytest.mark.slow
def test_wheel_installs_and_checks_a_library_model(tmp_path):
    dist, src = tmp_path / "dist", tmp_path / "src"
    # a clean copy of the checkout: setuptools reuses a build/ folder, whose stale files would ship
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", ".venv", "build", "out", "*.egg-info",
                                                             "__pycache__"))
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", dist, src],
        cwd=tmp_path)
    (wheel,) = dist.glob("bgc-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "bgc/_data/grammar/bgc.lark" in names
    assert "bgc/_data/libraries/hydraulics/valves.bg" in names
    assert "bgc/backend_c/driver.c" in names
    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", venv])
    py = venv / "bin" / "python"
    run([py, "-m", "pip", "install", "-q", "--no-deps", "--no-index", wheel])
    # the dependencies come from this interpreter's site-packages, added as a plain path: its .pth files
    # (the editable install of the checkout among them) are not processed, so `bgc` is the wheel's
    site = run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    (__import__("pathlib").Path(site) / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    where = run([py, "-c", "import bgc; print(bgc.__file__)"], cwd=tmp_path).stdout.strip()
    assert where.startswith(str(venv)), where
    work = tmp_path / "work"
    work.mkdir()
    (work / "tank.bg").write_text(MODEL)
    r = run([venv / "bin" / "bgc", "check", "tank.bg"], cwd=work)
    assert "model PumpToTank: 1 states" in r.stdout and "states:" in r.stdout
    r = run([venv / "bin" / "bgc", "check", ROOT / "examples" / "mass_spring_damper.bg"], cwd=work)
    assert "model MassSpringDamper: 3 states" in r.stdout
