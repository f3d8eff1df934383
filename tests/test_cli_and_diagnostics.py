"""Bad input and bad graphs give clear messages (never a traceback); keyframes and atomic writes."""
import gtsam
import numpy as np
import pandas as pd
import pytest
from helpers import straight_drive

from fgnav.cli import main
from fgnav.errors import UnderconstrainedError
from fgnav.graph.keyframes import choose_keyframes
from fgnav.graph.problem import Problem
from fgnav.io import atomic
from fgnav.io.dataset import read_dataset
from fgnav.options import RunOptions
from fgnav.solvers.batch import diagnose_indeterminant


def test_cli_reports_bad_input_without_traceback(tmp_path, capsys):
    ds = straight_drive(tmp_path / "ds", duration_s=10.0)
    df = pd.read_csv(ds / "imu.csv")
    df.loc[50, "t_s"] = df.loc[10, "t_s"]
    df.to_csv(ds / "imu.csv", index=False)
    assert main(["run", str(ds), "--out", str(tmp_path / "out"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "fgnav: error:" in err and "imu.csv, line 52, field 't_s': time goes backwards" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "trajectory.csv").exists()


def test_cli_bad_outage_argument(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["run", str(tmp_path), "--out", str(tmp_path / "o"), "--outage", "600"])
    assert "expected START_S:DURATION_S" in capsys.readouterr().err


def test_missing_dataset_and_missing_run_output(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "dataset folder not found" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path), "--truth", str(tmp_path / "t.csv")]) == 2
    assert "run 'fgnav run DATASET" in capsys.readouterr().err


def test_static_data_report_heading_unobservable(tmp_path):
    # issue 4: a static MEMS IMU without a baseline solves and says heading is unobservable until motion
    # (instead of raising); the marginal against the prior is tested in tests/test_alignment.py
    from fgnav.pipeline import run

    ds = straight_drive(tmp_path / "ds", duration_s=30.0, v_w=(0.0, 0.0, 0.0))
    sol, summary = run(read_dataset(ds), None, RunOptions(progress=False))
    assert summary["alignment"]["heading_method"] == "none" and not summary["alignment"]["heading_observable"]
    assert any("heading unobservable until motion" in d for d in summary["diagnostics"])


def test_imu_gap_is_diagnosed_with_time_and_line(tmp_path):
    ds = straight_drive(tmp_path / "ds", duration_s=20.0)
    df = pd.read_csv(ds / "imu.csv")
    df = df.drop(index=range(500, 800)).reset_index(drop=True)  # 3 s without IMU
    df.to_csv(ds / "imu.csv", index=False)
    rec = read_dataset(ds)
    with pytest.raises(UnderconstrainedError, match=r"IMU data missing for 3.010 s before t = 8.010 s \(imu file line 502\)"):
        Problem(rec, RunOptions())


def test_indeterminant_exception_is_translated(tmp_path):
    ds = straight_drive(tmp_path / "ds", duration_s=20.0)
    problem = Problem(read_dataset(ds), RunOptions(gnss={"outages": [(5.0, 10.0)]}))
    msg = ("\nIndeterminate linear system detected while working near variable\n"
           f"{gtsam.symbol('x', 9)} (Symbol: x9).\n\nThrown when a linear system is ill-posed.")
    err = diagnose_indeterminant(problem, RuntimeError(msg))
    assert err.variable == "x9" and err.t_s == pytest.approx(problem.t_kf[9])
    assert f"the pose x9 at t = {problem.t_kf[9]:.3f} s" in str(err)
    assert "no GNSS epoch within" not in str(err)  # GNSS 4 s away: the message must not invent a cause
    far = straight_drive(tmp_path / "far", duration_s=60.0)
    p2 = Problem(read_dataset(far), RunOptions(gnss={"outages": [(10.0, 40.0)]}))
    i = int(np.argmin(np.abs(p2.t_kf - 30.0)))
    err = diagnose_indeterminant(p2, RuntimeError(f"near variable {gtsam.symbol('v', i)} (Symbol: v{i})."))
    assert "the velocity v" in str(err) and "no GNSS epoch within 10 s" in str(err)


def test_keyframes_keep_aiding_epochs_exactly_and_fill_gaps():
    t_g = np.array([0.37, 1.37, 2.37, 9.5, 10.13])
    kf = choose_keyframes(0.0, 12.0, t_g, max_interval_s=1.0, min_interval_s=0.05)
    assert set(t_g) <= set(kf)  # no rounding of epochs
    assert kf[0] == 0.0 and kf[-1] == 12.0
    assert np.all(np.diff(kf) <= 1.0 + 1e-12) and np.all(np.diff(kf) > 0)
    kf2 = choose_keyframes(0.0, 10.14, t_g, 1.0, 0.05)
    assert kf2[-1] == 10.13  # an aiding epoch closer than min_interval to the end replaces the end


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    p = tmp_path / "f.txt"
    atomic.write_text(p, "old")
    with pytest.raises(RuntimeError):
        with atomic.atomic_path(p) as tmp:
            tmp.write_text("half")
            raise RuntimeError("disk full")
    assert p.read_text() == "old" and sorted(x.name for x in tmp_path.iterdir()) == ["f.txt"]
