"""The motion commands on bad input, each in a process of its own through the CLI's ``main``: one
line naming what is wrong and a non-zero exit, never a traceback."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from services.motion.synthetic import DEFAULT_CODES
from tests.cli_processes import CliProcesses

ROWS = [
    1,
    2,
    DEFAULT_CODES - 1,
    DEFAULT_CODES,
]  # the largest is one short of DEFAULT_CODES training rows once the validation split is taken
BAD = [
    (("train", "motion", "--samples", "100", "--epochs", "0", "--out", "OUT"), ("--epochs",)),
    (("train", "motion", "--samples", "100", "--prior-epochs", "-1", "--out", "OUT"), ("--prior-epochs",)),
    (("dataset", "motion", "--samples", "-3", "--out", "OUT"), ("--samples",)),
    (("sample", "motion", "--target", "1e300", "0", "0"), ("reach",)),
    (("sample", "motion", "--target", "nan", "0", "0"), ("NaN",)),
    (("sample", "motion", "--target", "1", "0", "0", "--temperature", "0"), ("--temperature",)),
    (("sample", "motion", "--target", "1", "0", "0", "--n", "0"), ("--n",)),
    (("bench", "motion", "--shifts", "0", "--out", "OUT"), ("--shifts",)),
    (("eval", "motion", "--data", "MISSING"), ("does not exist",)),
]


@pytest.fixture(scope="module")
def cli():
    """Each command in a fresh process forked from one that has imported the CLI and torch."""
    pool = CliProcesses()
    yield pool
    pool.close()


def one_line_error(result: subprocess.CompletedProcess, *words: str) -> None:
    assert result.returncode != 0, result.stdout
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert all(w in lines[0] for w in words), lines[0]


def too_few_rows(cli: CliProcesses, folder: Path, rows: int) -> list[subprocess.CompletedProcess]:
    """``rgs dataset motion`` of ``rows`` rows, then both ways of training on too few rows."""
    data = folder / "few.csv"
    made = cli.run("dataset", "motion", "--out", str(data), "--samples", str(rows))
    if made.returncode != 0:
        return [made]
    trains = [
        cli.submit("train", "motion", "--data", str(data), "--out", str(folder / "ck"), "--no-progress"),
        cli.submit("train", "motion", "--samples", str(rows), "--out", str(folder / "ck2")),
    ]
    return [made, *(t.result(timeout=120) for t in trains)]


@pytest.mark.parametrize("rows", ROWS)
def test_training_on_too_few_rows_says_how_many_it_needs(cli, tmp_path, rows):
    results = too_few_rows(cli, tmp_path, rows)
    assert results[0].returncode == 0, results[0].stderr[-2000:]
    one_line_error(results[1], "at least")
    one_line_error(results[2], f"has {rows}")


@pytest.mark.parametrize(("args", "words"), BAD)
def test_bad_numbers_and_files_are_one_line_errors(cli, tmp_path, args, words):
    one_line_error(cli.run(*(str(tmp_path / a) if a in ("OUT", "MISSING") else a for a in args)), *words)
