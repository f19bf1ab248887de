"""The wheel carries everything the code reads at run time, and an install from it works from
any folder: robot files, the bundled scenarios and suite, the motion checkpoint, the prompt
templates, the deploy configs."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    cmd = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(out), str(ROOT)]
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    (found,) = out.glob("rgs-*.whl")
    return found


def tracked(pattern: str) -> set[str]:
    return {str(p.relative_to(ROOT)) for p in ROOT.glob(pattern)}


def test_the_wheel_holds_every_data_file_the_code_reads(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for pattern in (
        "deploy/robots/*.yaml",
        "deploy/config/*.yaml",
        "deploy/zenoh/*",
        "simulation/scenarios/*.yaml",
        "simulation/suite/H*/*.yaml",
        "services/motion/checkpoints/default/*",
        "services/reasoner/templates/*/*.md",
    ):
        files = tracked(pattern)
        assert files, pattern
        assert files <= names, sorted(files - names)


def test_an_install_from_the_wheel_works_from_another_folder(wheel: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(wheel)]
    subprocess.run(pip, check=True, capture_output=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    code = (
        "import common, json, sys; from services.cli import main; "
        "assert common.__file__.startswith(sys.argv[1]), common.__file__; "
        "raise SystemExit(main(['perceive', '--sample', '--json', '--out', 'marked.jpg']))"
    )
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    run = subprocess.run(
        [sys.executable, "-c", code, str(site)], cwd=elsewhere, env=env, capture_output=True, text=True, timeout=240
    )
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads(run.stdout)
    assert result["candidates"], result
    assert (elsewhere / "marked.jpg").exists()
