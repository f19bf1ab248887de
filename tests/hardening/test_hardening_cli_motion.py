"""The motion commands on bad input, run as a user runs them: one line naming what is wrong and
a non-zero exit, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import pytest

from services.motion.synthetic import DEFAULT_CODES

pytestmark = pytest.mark.slow  # every case starts a process that imports torch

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


def rgs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services", *args], capture_output=True, text=True, timeout=120)


def one_line_error(result: subprocess.CompletedProcess, *words: str) -> None:
    assert result.returncode != 0, result.stdout
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert all(w in lines[0] for w in words), lines[0]


def too_few_rows(folder: Path, rows: int) -> list[subprocess.CompletedProcess]:
    """``rgs dataset motion`` of ``rows`` rows, then both ways of training on too few rows."""
    data = folder / "few.csv"
    made = rgs("dataset", "motion", "--out", str(data), "--samples", str(rows))
    if made.returncode != 0:
        return [made]
    return [
        made,
        rgs("train", "motion", "--data", str(data), "--out", str(folder / "ck"), "--no-progress"),
        rgs("train", "motion", "--samples", str(rows), "--out", str(folder / "ck")),
    ]


def bad_command(folder: Path, args: tuple[str, ...]) -> subprocess.CompletedProcess:
    return rgs(*(str(folder / a) if a in ("OUT", "MISSING") else a for a in args))


@pytest.fixture(scope="module")
def runs(request, tmp_path_factory):
    """Every selected case's commands, started together on first use: the processes (each mostly
    imports torch) run side by side, and each case asserts on what its own returned."""
    wanted = [
        item.callspec.params
        for item in request.session.items
        if item.module is request.module and hasattr(item, "callspec")
    ]
    with ThreadPoolExecutor(3) as pool:
        jobs: dict[object, Future] = {}
        for params in wanted:
            if "rows" in params:
                folder = tmp_path_factory.mktemp(f"rows{params['rows']}")
                jobs[("rows", params["rows"])] = pool.submit(too_few_rows, folder, params["rows"])
            elif "args" in params:
                jobs[("args", params["args"])] = pool.submit(
                    bad_command, tmp_path_factory.mktemp("bad"), params["args"]
                )
        yield jobs


def _result(runs, key, run):
    """The case's result from the module's processes (run here when the case was not selected with them)."""
    return runs[key].result(timeout=300) if key in runs else run()


@pytest.mark.parametrize("rows", ROWS)
def test_training_on_too_few_rows_says_how_many_it_needs(runs, tmp_path, rows):
    results = _result(runs, ("rows", rows), lambda: too_few_rows(tmp_path, rows))
    assert results[0].returncode == 0, results[0].stderr[-2000:]
    one_line_error(results[1], "at least")
    one_line_error(results[2], f"has {rows}")


@pytest.mark.parametrize(("args", "words"), BAD)
def test_bad_numbers_and_files_are_one_line_errors(runs, tmp_path, args, words):
    one_line_error(_result(runs, ("args", args), lambda: bad_command(tmp_path, args)), *words)
