"""Writers of the online mode: rows are appended as estimates become available, files renamed at the end.

The online mode writes the same files as the offline mode (``trajectory.csv``, ``imu_bias.csv``, the
sensor tables, ``trajectory.tum``, ``summary.json``) plus ``trajectory_filtered.csv`` (each keyframe's
estimate right after its own update), ``latency.csv`` (one row per update) and, when asked,
``propagated.csv`` (the IMU-rate state).  Nothing is held in memory for the whole run: rows go to
temporary files next to their destinations (flushed in batches) and are renamed over them only when
the run ends, so a failed run never leaves half-written outputs and memory does not grow with time.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from ..solution import Solution
from .atomic import temp_file
from .outputs import write_json


class _AppendCsv:
    """One CSV file written in batches to a temporary file, renamed over the destination on ``commit``."""

    def __init__(self, path: Path, float_format: str):
        self.path = Path(path)
        self.float_format = float_format
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = temp_file(self.path)
        self._header = True
        self._columns = None
        self.rows = 0

    def write(self, df: pd.DataFrame) -> None:
        if df is None or len(df) == 0:
            return
        if self._columns is None:
            self._columns = list(df.columns)
        else:
            df = df.reindex(columns=self._columns)
        df.to_csv(self.tmp, mode="a", header=self._header, index=False, float_format=self.float_format)
        self._header = False
        self.rows += len(df)

    def commit(self) -> None:
        if self.rows:
            os.replace(self.tmp, self.path)
        else:
            self.discard()

    def discard(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.tmp)


def nav_rows(frame, recs: list) -> pd.DataFrame:
    """``trajectory.csv`` rows of keyframe records (see :class:`fgnav.online.KeyframeRecord`), with
    ``available_s`` (stream time at which the estimate was available) appended."""
    sol = records_solution(frame, recs, [])
    tab = sol.navigation_table()
    tab["available_s"] = [r.available_s for r in recs]
    return tab


def records_solution(frame, nav: list, bias: list, tables: dict | None = None, method: str = "online") -> Solution:
    """A :class:`~fgnav.solution.Solution` from keyframe and bias records."""
    K = len(nav)
    t = np.array([r.t_s for r in nav], float)
    R = np.array([r.R_wb for r in nav], float).reshape(K, 3, 3)
    p = np.array([r.p_w for r in nav], float).reshape(K, 3)
    v = np.array([r.v_w for r in nav], float).reshape(K, 3)
    Pp = np.array([r.P_pose if r.P_pose is not None else np.full((6, 6), np.nan) for r in nav]).reshape(K, 6, 6)
    Pv = np.array([r.P_vel if r.P_vel is not None else np.full((3, 3), np.nan) for r in nav]).reshape(K, 3, 3)
    J = len(bias)
    tb = np.array([r.t_s for r in bias], float)
    b = np.array([r.bias for r in bias], float).reshape(J, 6)
    Pb = np.array([r.P if r.P is not None else np.full((6, 6), np.nan) for r in bias]).reshape(J, 6, 6)
    sol = Solution(frame, t, R, p, v, Pp, Pv, tb, b, Pb, method=method)
    sol.tables = dict(tables or {})
    return sol


class FolderSink:
    """Streams the online mode's outputs into ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
    frame : LocalFrame
        Working frame (for geodetic columns).
    propagated : bool
        Also write ``propagated.csv``.
    batch : int
        Rows buffered per file before they are appended, at the latest.
    idle_batch : int
        Rows of one file that :meth:`idle` appends.  The online mode calls :meth:`idle` on updates
        without other work: converting and appending 500 trajectory rows takes 20 ms (measured), which
        fell on one keyframe update every 50 s with 10 Hz keyframes; 50 rows take 2-3 ms.
    """

    def __init__(self, out_dir, frame, propagated: bool = False, batch: int = 500, idle_batch: int = 50):
        self.out = Path(out_dir)
        self.frame = frame
        self.batch = batch
        self.idle_batch = idle_batch
        self._files: dict[str, _AppendCsv] = {}
        self._pending: dict[str, list] = {}
        self._tum = []
        self.propagated = propagated
        self._tum_file = self._file("trajectory.tum.csv", "%.9f")

    def _file(self, name, fmt="%.10g") -> _AppendCsv:
        f = self._files.get(name)
        if f is None:
            f = self._files[name] = _AppendCsv(self.out / name, fmt)
        return f

    def _queue(self, name, rec):
        q = self._pending.setdefault(name, [])
        q.append(rec)
        if len(q) >= self.batch:
            self._flush(name)

    # ---------------------------------------------------------------- records
    def keyframe(self, rec, kind: str) -> None:
        """A keyframe estimate: ``kind`` "lag" (``trajectory.csv``) or "filtered"."""
        name = "trajectory.csv" if kind == "lag" else "trajectory_filtered.csv"
        self._queue(name, rec)

    def bias(self, rec) -> None:
        self._queue("imu_bias.csv", rec)

    def table_rows(self, stem: str, df: pd.DataFrame) -> None:
        self._file(f"{stem}.csv").write(df)

    def update(self, row: dict) -> None:
        self._queue("latency.csv", row)

    def propagated_state(self, row: dict) -> None:
        if self.propagated:
            self._queue("propagated.csv", row)

    # ---------------------------------------------------------------- flushing
    def _flush(self, name) -> None:
        """Append the queued rows of one file (converted by the file's kind) and empty the queue."""
        q = self._pending.get(name)
        if not q:
            return
        if name in ("trajectory.csv", "trajectory_filtered.csv"):
            self._flush_nav(name, q)
        elif name == "imu_bias.csv":
            self._flush_bias(name, q)
        else:
            self._flush_dicts(name, q)
        q.clear()

    def idle(self) -> None:
        """A moment without other work: append the fullest queue if it holds ``idle_batch`` rows."""
        name, q = max(self._pending.items(), key=lambda kv: len(kv[1]), default=(None, []))
        if len(q) >= self.idle_batch:
            self._flush(name)

    def _flush_nav(self, name, recs):
        tab = nav_rows(self.frame, recs)
        self._file(name).write(tab)
        if name == "trajectory.csv":
            q = Rotation.from_matrix(np.array([r.R_wb for r in recs])).as_quat()
            p = np.array([r.p_w for r in recs])
            tum = pd.DataFrame({"t": [r.t_s for r in recs], "x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
                                "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3]})
            self._tum_file.write(tum)

    def _flush_bias(self, name, recs):
        sol = records_solution(self.frame, [], recs)
        tab = sol.bias_table()
        tab["available_s"] = [r.available_s for r in recs]
        self._file(name, "%.8g").write(tab)

    def _flush_dicts(self, name, rows):
        self._file(name).write(pd.DataFrame(rows))

    def close(self, summary: dict | None, ok: bool = True) -> None:
        """Flush everything; on success rename the files into place and write ``summary.json``."""
        try:
            if ok:
                for name in self._pending:
                    self._flush(name)
        finally:
            for name, f in self._files.items():
                if not ok:
                    f.discard()
                elif name == "trajectory.tum.csv":
                    self._commit_tum(f)
                else:
                    f.commit()
        if ok and summary is not None:
            write_json(self.out / "summary.json", summary)

    def _commit_tum(self, f: _AppendCsv) -> None:
        """TUM format: space-separated ``t x y z qx qy qz qw`` without header (what evo reads)."""
        if not f.rows:
            f.discard()
            return
        tab = pd.read_csv(f.tmp)
        f.discard()
        dest = self.out / "trajectory.tum"
        tmp = temp_file(dest)
        try:
            np.savetxt(tmp, tab.to_numpy(float), fmt="%.9f", delimiter=" ")
            os.replace(tmp, dest)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise


class MemorySink:
    """Keeps every record (for :func:`fgnav.online.run_method` and tests): a Solution at the end."""

    def __init__(self, frame):
        self.frame = frame
        self.lag: list = []
        self.filtered: list = []
        self.biases: list = []
        self.updates: list = []
        self.tables: dict[str, list] = {}
        self.propagated_rows: list = []

    def keyframe(self, rec, kind: str) -> None:
        (self.lag if kind == "lag" else self.filtered).append(rec)

    def bias(self, rec) -> None:
        self.biases.append(rec)

    def table_rows(self, stem: str, df: pd.DataFrame) -> None:
        self.tables.setdefault(stem, []).append(df)

    def update(self, row: dict) -> None:
        self.updates.append(row)

    def idle(self) -> None:
        """Nothing to flush (everything is kept in memory)."""

    def propagated_state(self, row: dict) -> None:
        self.propagated_rows.append(row)

    def close(self, summary, ok: bool = True) -> None:
        self.summary = summary

    def solution(self, kind: str = "lag") -> Solution:
        recs = self.lag if kind == "lag" else self.filtered
        tables = {k: pd.concat(v, ignore_index=True) for k, v in self.tables.items()}
        sol = records_solution(self.frame, recs, self.biases, tables)
        sol.stats["available_s"] = np.array([r.available_s for r in recs])
        return sol

    def latency_table(self) -> pd.DataFrame:
        return pd.DataFrame(self.updates)
