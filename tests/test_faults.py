"""The fault-injection suite (tools/faults.py) as tests: each case's declared outcome must hold.

The quick cases (no solve) run unmarked; the others are ``slow``.  Every case must hold, whichever
part of fgnav gives its behaviour (the ``owner`` column: outputs, inputs, integrity).
"""
import sys
from pathlib import Path

import pytest

TOOLS = Path(__file__).resolve().parents[1] / "tools"
sys.path.insert(0, str(TOOLS))

from fault_cases import CASES
from faults import random_signal_runs, run_case


@pytest.fixture(scope="session")
def fault_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("faults")


def _param(case):
    # every case starts fgnav in a child process (1.5-5 s of CPU each): all run in ``make test``; the fast
    # tier keeps the suite's own checks
    marks = [pytest.mark.slow]
    return pytest.param(case, id=f"{case.name}-{case.mode}", marks=marks)


def test_the_suite_is_large_enough_and_names_are_unique():
    assert len(CASES) >= 60
    ids = [(c.name, c.mode) for c in CASES]
    assert len(set(ids)) == len(ids)


@pytest.mark.parametrize("case", [_param(c) for c in CASES])
def test_fault(case, fault_dir):
    o, ok, note = run_case(case, fault_dir)
    assert not o.traceback, o.stderr[-3000:]
    assert ok, f"expected {case.expect}; got exit {o.code}, {o.first_line!r}, output folder {o.state}; {note}"


@pytest.mark.slow
def test_sigterm_and_sigkill_at_random_moments_keep_the_previous_outputs(fault_dir):
    rows = random_signal_runs(20, fault_dir, seed=7)
    assert len(rows) == 20
    bad = [r for r in rows if not r["ok"]]
    assert not bad, bad
