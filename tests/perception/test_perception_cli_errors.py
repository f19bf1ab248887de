"""Bad paths given to ``rgs perceive`` are one line on stderr and a non-zero exit, no traceback."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("flag", ["--image", "--audio"])
@pytest.mark.parametrize("what", ["dir", "missing", "not_media"])
def test_bad_input_paths_are_one_line_errors(tmp_path, flag, what):
    path = {"dir": tmp_path, "missing": tmp_path / "nothing.png", "not_media": tmp_path / "notes.txt"}[what]
    (tmp_path / "notes.txt").write_text("not an image or a sound\n")
    proc = subprocess.run(
        [sys.executable, "-m", "services", "perceive", flag, str(path)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr, proc.stderr
    assert str(path) in proc.stderr.strip().splitlines()[-1]
