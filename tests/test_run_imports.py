"""What ``fgnav run`` imports: only what the command uses (docs/performance.md, imports).

The heavy modules a batch run without plots never needs are scipy.stats (``fgnav compare``'s tests),
matplotlib (the plots), dask (``fgnav montecarlo``), open3d and OpenCV (lidar, camera); each costs
tens of MB and a large share of a short run's CPU when it is imported at start-up anyway.
"""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("scipy.stats", "matplotlib", "dask", "distributed", "open3d", "cv2")


def _heavy_after(code: str) -> list[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    probe = (code + "\nimport sys\n"
             f"print('HEAVY', sorted(m for m in sys.modules if any(m == h or m.startswith(h + '.') for h in {HEAVY!r})))")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("HEAVY ")][-1]
    return ast.literal_eval(line[len("HEAVY "):])


def test_importing_the_run_path_imports_nothing_heavy():
    # what `fgnav run` imports before it reads a file: the CLI and the pipeline
    assert _heavy_after("import fgnav.cli, fgnav.pipeline") == []


@pytest.mark.slow
def test_run_without_plots_imports_nothing_heavy(tmp_path):
    demo = ROOT / "data" / "car-s1-demo"
    code = ("from fgnav.cli import main\n"
            f"rc = main(['run', {str(demo)!r}, '--out', {str(tmp_path / 'out')!r}, '-q', '--no-plots'])\n"
            "assert rc == 0, rc")
    assert _heavy_after(code) == []
