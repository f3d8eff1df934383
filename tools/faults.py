"""Fault-injection suite: run fgnav on broken copies of data/car-s1-demo and say how it behaved.

    python tools/faults.py                    # every case, one table
    python tools/faults.py --fast             # the cases that need no solve
    python tools/faults.py -k gnss --mode online
    python tools/faults.py --signals 20       # SIGTERM / SIGKILL at random moments of 20 runs

Each case prepares a folder (a cut of the demo drive, a fault written into it, usually an ``--out``
holding a previous run's outputs), runs the command line in a child process and records: the exit
code, the first line of stderr, whether a traceback was printed, and the state of the output folder:

``untouched``  the previous outputs exactly as they were (same files, same inodes), nothing stray beside
``complete``   this run's outputs only, with the files a run must write
``mixed``      some previous files kept next to new ones (two runs' files in one folder)
``partial``    new files, but some the command must write are missing
``none``       no output folder
``+stray``     appended when staging folders, lock files or temporary files were left behind

The case's declared expectation decides the verdict (``pass``/``FAIL``).  Cases owned by the input
and integrity work (``owner`` column) describe the behaviour those parts must give; see
docs/exit-codes.md, "Fault-injection suite".  The cases are in ``tools/fault_cases.py``.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "data" / "car-s1-demo"
REQUIRED = {"run": ("summary.json", "trajectory.csv", ".fgnav-output"),
            "simulate": ("dataset.yaml", "imu.csv", ".fgnav-output")}


@dataclass
class Run:
    """One command-line invocation of a case (argv after ``fgnav``) and how to drive it."""

    argv: list
    out: Path | None = None
    kind: str = "run"                       # which files a complete folder must hold (REQUIRED)
    signal_at: tuple | None = None          # (signal, trigger): "imports", "staging" or a delay in seconds
    umask: int = 0o022
    preexec: Callable | None = None
    timeout_s: float = 600.0
    alongside: Run | None = None          # a second run on the same folder while this one runs


@dataclass
class Outcome:
    code: int | None
    first_line: str
    traceback: bool
    state: str
    stderr: str
    stdout: str
    wall_s: float
    ws: Workspace
    other: Outcome | None = None
    note: str = ""


@dataclass
class Case:
    name: str
    mode: str               # batch, online or "-" (not a solve)
    owner: str              # outputs, inputs or integrity: whose work decides the verdict
    expect: str             # the expected outcome, in words (printed with a failing verdict)
    build: Callable         # (Workspace) -> Run
    check: Callable         # (Outcome) -> (bool, note)
    fast: bool = False      # no solve: part of the quick subset


# ----------------------------------------------------------------------------------------- workspace

class Workspace:
    """A case's scratch folder, with cached cuts of the demo drive and cached clean runs."""

    def __init__(self, root: Path, cache: Path | None = None):
        self.dir = root
        self.dir.mkdir(parents=True, exist_ok=True)
        self.cache = cache or root.parent / "_cache"  # shared by the cases of one session (fresh code each session)
        self.out = self.dir / "out"
        self.snapshot: dict | None = None
        self.cleanup: list = []
        self.method = ""  # how a case simulated its fault, when there are several ways (printed in the note)

    # datasets
    def cut(self, seconds: float, name: str = "ds") -> Path:
        """A fresh copy of the demo drive cut to its first ``seconds`` (every CSV by its first column)."""
        master = self.cache / f"cut{seconds:g}"
        if not master.is_dir():
            self.cache.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(dir=self.cache))
            for f in DEMO.iterdir():
                if f.suffix == ".csv":
                    lines = f.read_text().splitlines(True)
                    keep = [lines[0]] + [ln for ln in lines[1:] if float(ln.split(",", 1)[0]) <= seconds]
                    (tmp / f.name).write_text("".join(keep))
                else:
                    shutil.copy(f, tmp / f.name)
            try:
                os.rename(tmp, master)
            except OSError:  # another process made it first
                shutil.rmtree(tmp, ignore_errors=True)
        dst = self.dir / name
        shutil.copytree(master, dst)
        return dst

    def clean_run(self, seconds: float, mode: str) -> Path:
        """The outputs of a clean run on the cut (cached; the 'previous outputs' of most cases)."""
        master = self.cache / f"run{seconds:g}-{mode}"
        if not (master / "summary.json").is_file():
            ds = self.cut(seconds, name=f"_clean{seconds:g}")
            argv = ["run", str(ds), "--out", str(master), "-q", "--no-plots"] + (["--mode", "online"] if mode == "online" else [])
            r = subprocess.run(fgnav_cmd(argv), capture_output=True, text=True, env=child_env(), cwd=str(ROOT))
            if r.returncode != 0:
                raise RuntimeError(f"clean run failed: {r.stderr[-400:]}")
        return master

    def seed(self, seconds: float = 120, mode: str = "batch", out: Path | None = None) -> Path:
        """Put a previous run's outputs into ``out`` (plus ``old_only.txt``, which no new run writes)."""
        out = out or self.out
        shutil.copytree(self.clean_run(seconds, mode), out)
        (out / "old_only.txt").write_text("written by an earlier run\n")
        self.snapshot = snapshot(out)
        return out

    def clean_rms_m(self, seconds: float, mode: str) -> float:
        return horizontal_rms_m(self.clean_run(seconds, mode) / "trajectory.csv", self.cache / f"cut{seconds:g}" / "truth.csv")


def fgnav_cmd(argv) -> list:
    return [sys.executable, "-m", "fgnav.cli"] + [str(a) for a in argv]


def child_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["MPLBACKEND"] = "Agg"
    return env


def dead_pid() -> int:
    """The pid of a process that has ended (for stale staging folders and lock files)."""
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


# ------------------------------------------------------------------------------------------ state

def snapshot(folder: Path) -> dict:
    """``relative path -> (inode, sha1)`` of every file under ``folder``."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(folder))] = (p.stat().st_ino, hashlib.sha1(p.read_bytes()).hexdigest())
    return out


def stray_files(out: Path) -> list[str]:
    """Staging folders, set-aside outputs, lock and temporary files left beside or inside ``out``."""
    found = [p.name for p in out.parent.glob(f".{out.name}.*")] if out.parent.is_dir() else []
    if out.is_dir():
        found += [str(p.relative_to(out)) for p in out.rglob(".*.tmp")]
    return sorted(found)


def folder_state(out: Path | None, before: dict | None, kind: str = "run") -> str:
    if out is None:
        return "-"
    stray = stray_files(out)
    if not out.is_dir():
        state = "none" if not out.exists() else "not-a-folder"
    else:
        now = snapshot(out)
        old_inodes = {ino for ino, _ in (before or {}).values()}
        kept = [k for k, (ino, _) in now.items() if ino in old_inodes]
        if before is not None and now == before:
            state = "untouched"
        elif kept and len(kept) < len(now):
            state = "mixed"
        elif kept:
            state = "changed"   # the previous files, some removed or rewritten in place
        else:
            state = "complete" if all(n in now for n in REQUIRED.get(kind, ())) else "partial"
    return state + ("+stray" if stray else "")


def horizontal_rms_m(traj_csv: Path, truth_csv: Path) -> float:
    """Horizontal RMS error of a written trajectory against a truth file (fgnav.evaluate)."""
    import pandas as pd

    from fgnav.evaluate import evaluate
    from fgnav.io.dataset import read_truth

    m, _ = evaluate(pd.read_csv(traj_csv), read_truth(truth_csv))
    return float(m["horiz_rms_m"])


# ------------------------------------------------------------------------------------------ running

def _start(run: Run) -> subprocess.Popen:
    def pre():
        os.umask(run.umask)
        os.setsid()
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # a background parent passes SIGINT ignored; a user's shell does not
        if run.preexec is not None:
            run.preexec()
    return subprocess.Popen(fgnav_cmd(run.argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=child_env(), preexec_fn=pre, cwd=str(ROOT))


def _wait_for(cond: Callable, proc: subprocess.Popen, limit_s: float = 300.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s:
        if cond():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.02)
    return False


def _maps_contain(pid: int, text: str) -> bool:
    try:
        return text in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def _staging_exists(out: Path) -> bool:
    return out.parent.is_dir() and any(out.parent.glob(f".{out.name}.staging-*"))


def execute(run: Run, ws: Workspace) -> Outcome:
    """Run one invocation (and its signal, and the run started alongside) and record the outcome."""
    t0 = time.monotonic()
    proc = _start(run)
    other = None
    note = ""
    if run.signal_at is not None:
        sig, trigger = run.signal_at
        if trigger == "staging":
            hit = _wait_for(lambda: _staging_exists(run.out), proc)
            time.sleep(0.3)
        elif trigger == "imports":  # in the start-up: numpy is being loaded (fgnav's imports), nothing solved yet
            hit = _wait_for(lambda: _maps_contain(proc.pid, "numpy"), proc)
        else:
            time.sleep(float(trigger))
            hit = proc.poll() is None
        if proc.poll() is None:
            os.kill(proc.pid, sig)
        note = "signal sent while running" if hit else "the run ended before the signal"
    if run.alongside is not None:  # a second run once this one holds the folder; then this one is terminated
        if _wait_for(lambda: _staging_exists(run.out), proc):
            other = execute(run.alongside, ws)
            other.note = f"first run pid {proc.pid}"
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGTERM)
        else:
            note = "the first run ended before the second started"
    try:
        stdout, stderr = proc.communicate(timeout=run.timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate()
        note = f"timed out after {run.timeout_s:.0f} s"
    lines = [ln for ln in stderr.splitlines() if ln.strip() and "Warning" not in ln[:40]]
    errs = [ln for ln in lines if re.match(r"fgnav( \w+)?: (error|interrupted|terminated)", ln)]
    first = (errs or lines or [""])[0]
    return Outcome(code=proc.returncode, first_line=first, traceback="Traceback (most recent call last)" in stderr,
                   state=folder_state(run.out, ws.snapshot, run.kind), stderr=stderr, stdout=stdout,
                   wall_s=time.monotonic() - t0, ws=ws, other=other, note=note)


def run_case(case: Case, workdir: Path) -> tuple[Outcome, bool, str]:
    """Build, run and judge one case in ``workdir / case.name``; returns ``(outcome, passed, note)``."""
    folder = workdir / f"{case.name}-{case.mode.replace('-', 'x')}"
    shutil.rmtree(folder, ignore_errors=True)
    ws = Workspace(folder)
    try:
        run = case.build(ws)
        outcome = execute(run, ws)
        ok, note = case.check(outcome)
        if outcome.traceback and ok:
            ok, note = False, "a traceback was printed"
        return outcome, ok, "; ".join(n for n in (ws.method, outcome.note, note) if n)
    finally:
        for fn in reversed(ws.cleanup):
            fn()


# ------------------------------------------------------------------------------------------ signals

def random_signal_runs(n: int, workdir: Path, seed: int = 1) -> list[dict]:
    """SIGTERM or SIGKILL at a random moment of ``n`` runs (half offline, half online) into a folder
    holding a previous run: the previous outputs must be intact, or the new ones complete when the
    signal came after the swap; never mixed or partial; nothing stray once a next run has cleaned up
    after a SIGKILL."""
    from fgnav.io.transaction import FolderLock, clean_stale

    rng = random.Random(seed)
    rows = []
    base = Workspace(workdir / "_signals")
    wall = {m: None for m in ("batch", "online")}
    for i in range(n):
        mode = "online" if i % 2 else "batch"
        secs = 60 if mode == "online" else 120
        shutil.rmtree(workdir / f"signal-{i:02d}", ignore_errors=True)
        ws = Workspace(workdir / f"signal-{i:02d}")
        ds = ws.cut(secs)
        ws.seed(secs, mode)
        if wall[mode] is None:  # how long a run takes here (the random moment falls inside it)
            r = execute(Run(["run", ds, "--out", base.dir / f"probe-{mode}", "-q", "--no-plots"]
                            + (["--mode", "online"] if mode == "online" else []), out=base.dir / f"probe-{mode}"), base)
            wall[mode] = r.wall_s
        sig = rng.choice([signal.SIGTERM, signal.SIGKILL])
        delay = rng.uniform(0.1, wall[mode])
        run = Run(["run", ds, "--out", ws.out, "-q", "--no-plots"] + (["--mode", "online"] if mode == "online" else []),
                  out=ws.out, signal_at=(sig, delay))
        o = execute(run, ws)
        state = o.state
        if sig == signal.SIGKILL:  # what the next run on the folder does first: clean up
            lock = FolderLock(ws.out.resolve()).acquire()
            try:
                clean_stale(ws.out.resolve())
            finally:
                lock.release()
            state_after = folder_state(ws.out, ws.snapshot)
        else:
            state_after = state
        # a signal before the swap must leave the previous outputs, one after it (while printing or exiting)
        # the new ones: never a mix, a part or nothing; -15 is SIGTERM before or after fgnav's handler ran
        codes = {0, -signal.SIGKILL} if sig == signal.SIGKILL else {0, 143, -signal.SIGTERM}
        ok = (o.code in codes and not o.traceback and state_after in ("untouched", "complete")
              and (o.code != 0 or state_after == "complete") and "stray" not in state_after)
        rows.append({"run": i, "mode": mode, "signal": signal.Signals(sig).name, "at_s": delay, "code": o.code,
                     "state": state, "after_cleanup": state_after, "ok": ok})
    return rows


# ------------------------------------------------------------------------------------------ table

def format_table(results) -> str:
    head = f"{'case':34s} {'mode':6s} {'owner':9s} {'exit':>4s}  {'first line of the message':60s} {'tb':3s} {'output folder':15s} verdict"
    lines = [head, "-" * len(head)]
    for case, o, ok, note in results:
        first = o.first_line.replace("fgnav: error: ", "")[:60]
        code = "-" if o.code is None else str(o.code)
        lines.append(f"{case.name:34s} {case.mode:6s} {case.owner:9s} {code:>4s}  {first:60s} {'yes' if o.traceback else 'no':3s} "
                     f"{o.state:15s} {'pass' if ok else 'FAIL'}" + ("" if ok else f"  (expected: {case.expect}{'; ' + note if note else ''})"))
    n_ok = sum(1 for r in results if r[2])
    lines.append(f"{n_ok} passed, {len(results) - n_ok} failed")
    return "\n".join(lines)


def main(argv=None) -> int:
    from fault_cases import CASES

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-k", metavar="PATTERN", help="only cases whose name matches this regular expression")
    p.add_argument("--mode", choices=["batch", "online", "-"], help="only cases of this mode")
    p.add_argument("--owner", choices=["outputs", "inputs", "integrity"], help="only cases of this owner")
    p.add_argument("--fast", action="store_true", help="only the cases that need no solve")
    p.add_argument("--signals", type=int, default=0, metavar="N", help="also SIGTERM/SIGKILL at random moments of N runs")
    p.add_argument("--workdir", help="scratch folder (default: a new temporary folder, removed at the end)")
    p.add_argument("--list", action="store_true", help="list the cases and their expectations")
    a = p.parse_args(argv)
    cases = [c for c in CASES if (not a.k or re.search(a.k, c.name)) and (not a.mode or c.mode == a.mode)
             and (not a.owner or c.owner == a.owner) and (not a.fast or c.fast)]
    if a.list:
        for c in cases:
            print(f"{c.name:34s} {c.mode:6s} {c.owner:9s} {c.expect}")
        return 0
    work = Path(a.workdir) if a.workdir else Path(tempfile.mkdtemp(prefix="fgnav-faults-"))
    results = []
    try:
        for c in cases:
            o, ok, note = run_case(c, work)
            results.append((c, o, ok, note))
            print(f"  {c.name} [{c.mode}]: exit {o.code}, {o.state}, {'pass' if ok else 'FAIL'} ({o.wall_s:.1f} s)",
                  file=sys.stderr, flush=True)
        print(format_table(results))
        sig_ok = True
        if a.signals:
            rows = random_signal_runs(a.signals, work)
            print(f"\n{'run':>3s} {'mode':6s} {'signal':8s} {'at_s':>6s} {'exit':>5s} {'state':18s} {'after clean-up':15s} verdict")
            for r in rows:
                print(f"{r['run']:3d} {r['mode']:6s} {r['signal']:8s} {r['at_s']:6.2f} {str(r['code']):>5s} {r['state']:18s} "
                      f"{r['after_cleanup']:15s} {'pass' if r['ok'] else 'FAIL'}")
            sig_ok = all(r["ok"] for r in rows)
            print(f"{sum(r['ok'] for r in rows)} passed, {sum(not r['ok'] for r in rows)} failed")
    finally:
        if not a.workdir:
            shutil.rmtree(work, ignore_errors=True)
    return 0 if all(r[2] for r in results) and sig_ok else 1


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
