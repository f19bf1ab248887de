"""deploy/systemd: the unit templates install with the checkout's path and pass systemd's own check."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
INSTALL = ROOT / "deploy" / "systemd" / "install.sh"


def _install(role: str, unit_dir: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "RGS_UNIT_DIR": str(unit_dir)}
    return subprocess.run(["bash", str(INSTALL), role, *extra], capture_output=True, text=True, env=env, check=False)


@pytest.mark.parametrize("role", ["board", "pc"])
def test_unit_installs_with_the_checkout_path_and_restarts_on_failure(tmp_path, role):
    done = _install(role, tmp_path)
    assert done.returncode == 0, done.stderr
    unit = (tmp_path / f"rgs-{role}.service").read_text()
    assert "@RGS_DIR@" not in unit
    assert f"ExecStart=/usr/bin/env bash {ROOT}/deploy/{role}.sh" in unit
    assert (ROOT / "deploy" / f"{role}.sh").exists()
    assert "Restart=on-failure" in unit and "KillSignal=SIGINT" in unit
    assert "WantedBy=default.target" in unit
    assert "systemctl --user enable --now" in done.stdout
    if shutil.which("systemd-analyze"):
        check = subprocess.run(
            ["systemd-analyze", "verify", str(tmp_path / f"rgs-{role}.service")], capture_output=True, text=True
        )
        assert check.returncode == 0, check.stderr


def test_system_unit_targets_multi_user(tmp_path):
    assert _install("board", tmp_path, "--system").returncode == 0
    assert "WantedBy=multi-user.target" in (tmp_path / "rgs-board.service").read_text()


def test_unknown_role_is_refused(tmp_path):
    done = _install("laptop", tmp_path)
    assert done.returncode == 2 and "usage" in done.stderr
    assert not list(tmp_path.iterdir())
