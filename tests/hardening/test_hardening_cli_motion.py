"""The motion commands on bad input, run as a user runs them: one line naming what is wrong and
a non-zero exit, never a traceback."""

from __future__ import annotations

import subprocess
import sys

import pytest

from services.motion.synthetic import DEFAULT_CODES

pytestmark = pytest.mark.slow  # every case starts a process that imports torch


def rgs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services", *args], capture_output=True, text=True, timeout=120)


def one_line_error(result: subprocess.CompletedProcess, *words: str) -> None:
    assert result.returncode != 0, result.stdout
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert all(w in lines[0] for w in words), lines[0]


# the largest is one short of DEFAULT_CODES training rows once the validation split is taken
@pytest.mark.parametrize("rows", [1, 2, DEFAULT_CODES - 1, DEFAULT_CODES])
def test_training_on_too_few_rows_says_how_many_it_needs(tmp_path, rows):
    data = tmp_path / "few.csv"
    assert rgs("dataset", "motion", "--out", str(data), "--samples", str(rows)).returncode == 0
    one_line_error(
        rgs("train", "motion", "--data", str(data), "--out", str(tmp_path / "ck"), "--no-progress"), "at least"
    )
    one_line_error(rgs("train", "motion", "--samples", str(rows), "--out", str(tmp_path / "ck")), f"has {rows}")


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("train", "motion", "--samples", "100", "--epochs", "0", "--out", "OUT"), ("--epochs",)),
        (("train", "motion", "--samples", "100", "--prior-epochs", "-1", "--out", "OUT"), ("--prior-epochs",)),
        (("dataset", "motion", "--samples", "-3", "--out", "OUT"), ("--samples",)),
        (("sample", "motion", "--target", "1e300", "0", "0"), ("reach",)),
        (("sample", "motion", "--target", "nan", "0", "0"), ("NaN",)),
        (("sample", "motion", "--target", "1", "0", "0", "--temperature", "0"), ("--temperature",)),
        (("sample", "motion", "--target", "1", "0", "0", "--n", "0"), ("--n",)),
        (("bench", "motion", "--shifts", "0", "--out", "OUT"), ("--shifts",)),
        (("eval", "motion", "--data", "MISSING"), ("does not exist",)),
    ],
)
def test_bad_numbers_and_files_are_one_line_errors(tmp_path, args, words):
    args = tuple(str(tmp_path / a) if a in ("OUT", "MISSING") else a for a in args)
    one_line_error(rgs(*args), *words)
