"""The cases of tools/faults.py: what each breaks, and the outcome it must have (``expect``, ``check``).

Batch cases run on the first 120 s of data/car-s1-demo, online cases on the first 60 s (the online
start-up is at t = 35 s there); each data fault runs in both modes.  Expectations are what the product
promises ("never a confident wrong answer"): a clear refusal naming file and line, an integrity
failure naming the sensor, or a solution whose accuracy against the truth is within 2x of the clean
run's.  ``owner`` says whose part of the work makes a case pass: ``outputs`` (output folder, exit codes,
flags, signals), ``inputs`` (file plausibility, bad rows), ``integrity`` (post-solve status, GNSS
screening).
"""
from __future__ import annotations

import json
import os
import re
import signal
import stat
import subprocess

import numpy as np
import pandas as pd
import yaml
from faults import Case, Run, dead_pid, horizontal_rms_m, snapshot

SECS = {"batch": 120, "online": 60}
M_PER_DEG_LAT = 111_320.0  # metres per degree of latitude (for faults given in metres)


# ------------------------------------------------------------------------------------------ helpers

def run_argv(ds, ws, mode, *extra):
    return ["run", ds, "--out", ws.out, "-q", "--no-plots", *(["--mode", "online"] if mode == "online" else []), *extra]


def edit_csv(path, fn) -> None:
    df = pd.read_csv(path)
    fn(df).to_csv(path, index=False, float_format="%.12g")


def edit_yaml(path, fn) -> None:
    cfg = yaml.safe_load(path.read_text())
    fn(cfg)
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))


def _grep(o, pattern) -> bool:
    return re.search(pattern, o.stderr, re.IGNORECASE) is not None


def exits(codes, msg=None, states=("untouched",)):
    """Exit code in ``codes``, stderr matching ``msg``, output folder in one of ``states``."""
    codes = set(codes) if isinstance(codes, (set, list, tuple)) else {codes}

    def check(o):
        if o.code not in codes:
            return False, f"exit {o.code}"
        if msg and not _grep(o, msg):
            return False, f"message does not match /{msg}/"
        if o.state not in states:
            return False, f"output folder {o.state}"
        return True, ""
    return check


def refused_or_dropped(file, line_re=r"line \d+"):
    """Exit 3 naming ``file`` and the line (previous outputs untouched), or exit 0 with the bad row
    dropped and a warning naming the file and the line."""
    def check(o):
        named = _grep(o, re.escape(file)) and _grep(o, line_re)
        if o.code == 3 and named and o.state == "untouched":
            return True, ""
        if o.code == 0 and named and o.state == "complete":
            return True, "dropped with a warning"
        return False, f"exit {o.code}, {'file and line named' if named else 'file and line not named'}, {o.state}"
    return check


def trustworthy(secs, mode, sensor="gnss", file="gnss.csv"):
    """Never a confident wrong answer: exit 4 (integrity failed) with a reason naming the sensor, exit 3
    naming the file, or exit 0 with a horizontal RMS within 2x of the clean run's against the truth
    (or with integrity status 'degraded' naming the sensor)."""
    def check(o):
        if o.code == 4 and _grep(o, sensor):
            return (o.state == "complete"), f"integrity failed, outputs {o.state}"
        if o.code == 3 and _grep(o, re.escape(file)):
            return (o.state == "untouched"), f"refused, outputs {o.state}"
        if o.code == 0 and o.state == "complete":
            out = o.ws.out
            status = json.loads((out / "summary.json").read_text()).get("integrity", {})
            if status.get("status") in ("degraded", "failed") and any(sensor in r.lower() for r in status.get("reasons", [])):
                return True, f"integrity {status['status']}"
            clean = o.ws.clean_rms_m(secs, mode)
            rms = horizontal_rms_m(out / "trajectory.csv", o.ws.cache / f"cut{secs:g}" / "truth.csv")
            return rms <= 2 * clean, f"solved, horizontal RMS {rms:.2f} m against {clean:.2f} m clean, status {status.get('status', 'absent')}"
        return False, f"exit {o.code}, {o.state}"
    return check


def all_of(*checks):
    def check(o):
        notes = []
        for c in checks:
            ok, n = c(o)
            notes.append(n)
            if not ok:
                return False, "; ".join(x for x in notes if x)
        return True, "; ".join(x for x in notes if x)
    return check


# ------------------------------------------------------------------------------------------ data faults

def _gnss(fn):
    return lambda ds: edit_csv(ds / "gnss.csv", fn)


def _imu(fn):
    return lambda ds: edit_csv(ds / "imu.csv", fn)


def _flip_lon(d, first=0):
    d.loc[d.index >= first, "lon_deg"] *= -1
    return d


def _moved(d):
    rng = np.random.default_rng(3)
    idx = rng.choice(len(d), size=int(0.3 * len(d)), replace=False)
    d.loc[idx, "lat_deg"] += 1000.0 / M_PER_DEG_LAT
    return d


def _noisy(d):
    rng = np.random.default_rng(4)
    d["lat_deg"] += rng.normal(0, 30.0, len(d)) / M_PER_DEG_LAT
    d["lon_deg"] += rng.normal(0, 30.0, len(d)) / (M_PER_DEG_LAT * np.cos(np.radians(d["lat_deg"])))
    d["h_m"] += rng.normal(0, 30.0, len(d))
    return d


def _swap_cols(d, a, b):
    d[a], d[b] = d[b].to_numpy(), d[a].to_numpy()
    return d


def _gyro_accel_swapped(d):
    for g, a in zip(("wx_radps", "wy_radps", "wz_radps"), ("ax_mps2", "ay_mps2", "az_mps2"), strict=False):
        _swap_cols(d, g, a)
    return d


def _gyro_deg(d):
    d[["wx_radps", "wy_radps", "wz_radps"]] *= 180.0 / np.pi
    return d


def _set_cell(col, row, value):
    def fn(d):
        d[col] = d[col].astype(float)
        d.loc[row, col] = value
        return d
    return fn


def _truncate_last_line(ds):
    p = ds / "imu.csv"
    text = p.read_text().rstrip("\n")
    p.write_text(text[: text.rfind("\n") + 18])  # the last row cut after 17 characters, no newline


def _duplicate_stamp(d):
    d.loc[500, "t_s"] = d.loc[499, "t_s"]
    return d


def _binary(ds):
    (ds / "imu.csv").write_bytes(np.random.default_rng(5).integers(0, 256, 20000, dtype=np.uint8).tobytes())


def _non_utf8(ds):
    p = ds / "gnss.csv"
    lines = p.read_bytes().split(b"\n")
    lines[20] = lines[20].replace(b",1,12", b",1,\xff\xfe12")
    p.write_bytes(b"\n".join(lines))


def _proc_file(ds):
    (ds / "imu.csv").unlink()
    os.symlink("/proc/self/status", ds / "imu.csv")


def _lever_500(ds):
    edit_yaml(ds / "dataset.yaml", lambda c: c["gnss"].__setitem__("lever_arm_b_m", [500.0, 0.0, 1.3]))


def _broken_yaml(ds):
    (ds / "dataset.yaml").write_text((ds / "dataset.yaml").read_text().replace("imu:\n", "imu: [unclosed\n", 1))


DATA_FAULTS = [
    # name, owner, fault(ds), secs (None: the mode's), expectation (mode, secs) -> (check, words)
    ("gnss-lon-sign-flipped", "integrity", _gnss(_flip_lon), None, "trust"),
    ("gnss-lon-flipped-from-row-300", "integrity", _gnss(lambda d: _flip_lon(d, first=299)), 330, "trust"),
    ("gnss-lat-lon-swapped", "integrity", _gnss(lambda d: _swap_cols(d, "lat_deg", "lon_deg")), None, "trust"),
    ("gnss-30pct-moved-1km", "integrity", _gnss(_moved), None, "trust"),
    ("gnss-noise-30m-declared-0.5m", "integrity", _gnss(_noisy), None, "trust"),
    ("gnss-lever-arm-500m", "integrity", _lever_500, None, "trust"),
    ("imu-gyro-in-deg-per-s", "inputs", _imu(_gyro_deg), None, ("imu.csv", r"deg/s|degrees")),
    ("imu-gyro-accel-swapped", "inputs", _imu(_gyro_accel_swapped), None, ("imu.csv", r"gravity|swapped|accelerometer|gyro")),
    ("gnss-one-row-out-of-range", "inputs", _gnss(_set_cell("lat_deg", 30, 123.4)), None, ("drop", "gnss.csv")),
    ("imu-truncated-last-line", "inputs", _truncate_last_line, None, ("drop", "imu.csv")),
    ("imu-nan-row", "inputs", _imu(_set_cell("ax_mps2", 1000, np.nan)), None, ("drop", "imu.csv")),
    ("imu-huge-value", "inputs", _imu(_set_cell("ax_mps2", 1000, 1e30)), None, ("drop", "imu.csv")),
    ("imu-duplicate-stamp", "inputs", _imu(_duplicate_stamp), None, ("drop", "imu.csv")),
    ("gnss-empty-file", "inputs", lambda ds: (ds / "gnss.csv").write_text("t_s,lat_deg,lon_deg,h_m,sigma_e_m,sigma_n_m,sigma_u_m\n"),
     None, ("gnss.csv", r"empty|no (data|rows|epochs)")),
    ("imu-zero-bytes", "inputs", lambda ds: (ds / "imu.csv").write_text(""), None, ("imu.csv", r"empty|no (data|rows|header)")),
    ("gnss-missing-column", "inputs", _gnss(lambda d: d.drop(columns=["lon_deg"])), None, ("gnss.csv", "lon_deg")),
    ("imu-binary-file", "inputs", _binary, None, ("imu.csv", r"binary|text|utf-8|not a csv")),
    ("gnss-non-utf8", "inputs", _non_utf8, None, ("gnss.csv", r"utf-8|encoding|text")),
    ("imu-is-a-proc-file", "inputs", _proc_file, None, ("imu.csv", r"/proc|regular file|column|header|not a valid csv")),
    ("dataset-yaml-broken", "inputs", _broken_yaml, None, ("yaml2", "dataset.yaml")),
    ("dataset-yaml-missing", "outputs", lambda ds: (ds / "dataset.yaml").unlink(), None, ("yaml2", "dataset.yaml")),
]


def _data_case(name, owner, fault, secs, spec, mode):
    secs = secs or SECS[mode]

    def build(ws):
        ds = ws.cut(secs)
        fault(ds)
        ws.seed(SECS[mode], mode)
        return Run(run_argv(ds, ws, mode), out=ws.out)

    if spec == "trust":
        check, words = trustworthy(secs, mode), ("exit 4 naming gnss, or exit 3 naming gnss.csv, or solved within 2x "
                                                 "of the clean horizontal RMS (or status degraded naming gnss)")
    elif spec[0] == "drop":
        check = refused_or_dropped(spec[1])
        words = f"exit 3 naming {spec[1]} and the line, or exit 0 with the row dropped and a warning naming the line"
    elif spec[0] == "yaml2":
        check, words = exits(2, re.escape(spec[1])), f"exit 2 naming {spec[1]}, previous outputs untouched"
    else:
        check = exits(3, re.escape(spec[0]) + r".*(" + spec[1] + ")|(" + spec[1] + r").*" + re.escape(spec[0]))
        words = f"exit 3 naming {spec[0]} and saying what is wrong (/{spec[1]}/), previous outputs untouched"
    return Case(f"{name}", mode, owner, words, build, check, fast=False)


# ------------------------------------------------------------------------------------------ output faults

def _simple(name, mode, argv_fn, check, expect, owner="outputs", fast=True, seed=True, secs=None, **run_kw):
    secs = secs or SECS[mode if mode in SECS else "batch"]

    def build(ws):
        ds = ws.cut(secs)
        if seed:
            ws.seed(SECS[mode if mode in SECS else "batch"], mode if mode in SECS else "batch")
        return Run(argv_fn(ds, ws), out=ws.out, **run_kw)
    return Case(name, mode, owner, expect, build, check, fast=fast)


def _readonly(mode):
    def build(ws):
        ds = ws.cut(SECS[mode])
        parent = ws.dir / "ro"
        parent.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(parent)], capture_output=True)
        ws.out = parent / "out"
        ws.seed(SECS[mode], mode)
        preexec = None
        if r.returncode == 0:
            subprocess.run(["mount", "-o", "remount,ro", str(parent)], check=True)
            ws.cleanup.append(lambda: subprocess.run(["umount", str(parent)]))
            ws.method = "read-only tmpfs"
        else:  # no mount: a folder without write permission, run as nobody when we are root
            for p in (parent, ws.out):
                p.chmod(0o555)
            ws.cleanup.append(lambda: [p.chmod(0o755) for p in (parent, ws.out)])
            if os.geteuid() == 0:
                def preexec():
                    os.setuid(65534)
            ws.method = "chmod 555"
        return Run(run_argv(ds, ws, mode), out=ws.out, preexec=preexec)
    return Case("out-read-only", mode, "outputs", "exit 5 naming --out and saying read-only/permission; untouched",
                build, exits(5, r"read-only|permission"), fast=True)


def _disk_full(mode, command="run"):
    def build(ws):
        ds = ws.cut(SECS[mode])
        parent = ws.dir / "small"
        parent.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=96k", "tmpfs", str(parent)], capture_output=True)
        ws.out = parent / "out"
        preexec = None
        if r.returncode == 0:
            ws.cleanup.append(lambda: subprocess.run(["umount", str(parent)]))
        else:  # no mount: a file-size limit in the child (SIGXFSZ ignored, so writes fail with EFBIG)
            def preexec():
                import resource
                signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
                resource.setrlimit(resource.RLIMIT_FSIZE, (48_000, 48_000))
        ws.method = "tmpfs of 96 kB" if r.returncode == 0 else "RLIMIT_FSIZE 48 kB"
        ws.out.mkdir()  # previous outputs that fit: the marker, a summary and a file no new run writes
        for name, text in ((".fgnav-output", "{}\n"), ("summary.json", "{}\n"), ("old_only.txt", "old\n")):
            (ws.out / name).write_text(text)
        ws.snapshot = snapshot(ws.out)
        if command == "simulate":
            argv = ["simulate", "car-s1", "--duration", "120", "--out", ws.out]
        else:
            argv = run_argv(ds, ws, mode)
        return Run(argv, out=ws.out, preexec=preexec, kind=command)
    name = "simulate-disk-full" if command == "simulate" else "disk-full"
    return Case(name, "-" if command == "simulate" else mode, "outputs", "exit 5 saying the disk is full (or the file-size limit); untouched, no stray files",
                build, exits(5, r"disk is full|file-size limit"), fast=False)


def _signal_case(name, mode, sig, trigger, code, expect, secs=None):
    def build(ws):
        ds = ws.cut(secs or SECS[mode])
        ws.seed(SECS[mode], mode)
        return Run(run_argv(ds, ws, mode), out=ws.out, signal_at=(sig, trigger))
    return Case(name, mode, "outputs", expect, build, exits(code, None), fast=False)


def _two_runs(mode):
    def build(ws):
        ws.cut(SECS[mode])
        long = ws.cut(600, name="long")  # the whole demo drive, online: the first run holds the folder for a while
        ws.seed(SECS[mode], mode)
        second = Run(run_argv(long, ws, mode), out=ws.out)
        return Run(run_argv(long, ws, "online"), out=ws.out, alongside=second)

    def check(o):
        if o.other is None:
            return False, "the second run did not start while the first ran"
        pid = o.other.note.split()[-1]
        refused = o.other.code == 5 and re.search(rf"in use by another fgnav run \(pid {pid}\)", o.other.stderr)
        first_ok = (o.code == 143 and o.state == "untouched") or (o.code == 0 and o.state == "complete")
        return bool(refused and first_ok), (f"second run: exit {o.other.code} in {o.other.wall_s:.1f} s, "
                                            f"'{o.other.first_line[:70]}'; first run (then SIGTERM): exit {o.code}, {o.state}")
    return Case("two-runs-one-folder", mode, "outputs", "a second run on the folder while one runs exits 5 at once naming "
                "the first's pid; the first (then terminated) leaves the previous outputs", build, check, fast=False)


def _permissions(mode, umask):
    want = 0o666 & ~umask

    def check(o):
        if o.code != 0 or o.state != "complete":
            return False, f"exit {o.code}, {o.state}"
        bad = [f"{p.name} {stat.S_IMODE(p.stat().st_mode):o}" for p in o.ws.out.rglob("*")
               if p.is_file() and stat.S_IMODE(p.stat().st_mode) != want]
        dmode = stat.S_IMODE(o.ws.out.stat().st_mode)
        if dmode != 0o777 & ~umask:
            bad.append(f"folder {dmode:o}")
        return not bad, f"want {want:o}; " + (", ".join(bad[:4]) if bad else "all files")
    return _simple(f"file-permissions-umask-{umask:03o}", mode, lambda ds, ws: run_argv(ds, ws, mode), check,
                   f"exit 0; every file {want:o}, the folder {0o777 & ~umask:o} (umask {umask:03o})", fast=False, umask=umask)


def _withheld_inside(mode):
    t = 100 if mode == "batch" else 50

    def check(o):
        if o.code != 0 or o.state != "complete":
            return False, f"exit {o.code}, {o.state}"
        s = json.loads((o.ws.out / "summary.json").read_text())
        end = s["dataset"]["t_end_s"]
        withheld = [w for w in s.get("gnss_withheld", []) if abs(w[0] - t) < 1e-6 and abs(w[0] + w[1] - end) < 1e-6]
        shaded = [g for g in s.get("gnss_outages", []) if g[0] <= t + 1.0 and g[1] >= end - 1e-6]
        return bool(withheld and shaded), f"gnss_withheld {s.get('gnss_withheld')}, gnss_outages {s.get('gnss_outages')}"
    return _simple("without-gnss-after-inside", mode, lambda ds, ws: run_argv(ds, ws, mode, "--without", "gnss", "--after", t),
                   check, f"exit 0; summary gnss_withheld has [{t}, end - {t}] and gnss_outages the span (plots, evaluate)",
                   fast=False)


def _evaluate_overlap():
    def build(ws):
        ds = ws.cut(120)
        ws.seed(120, "batch")
        tr = pd.read_csv(ds / "truth.csv")
        tr[(tr.t_s >= 50) & (tr.t_s <= 60)].to_csv(ds / "truth_10s.csv", index=False)
        return Run(["evaluate", ws.out, "--truth", ds / "truth_10s.csv", "--no-plots"], out=None)

    def check(o):
        if o.code != 0:
            return False, f"exit {o.code}"
        m = json.loads((o.ws.out / "metrics.json").read_text())
        c = m.get("compared") or {}
        ok = "WARNING" in o.stdout and c.get("warning") and 8 <= c.get("epochs_compared", 0) <= 12 and c["span_s"] <= 10.5
        return bool(ok), f"compared {c.get('epochs_compared')} epochs over {c.get('span_s')} s; warning printed: {'WARNING' in o.stdout}"
    return Case("evaluate-10s-overlap", "-", "outputs", "exit 0; prints and writes epochs, span, share; warns the overlap is small",
                build, check, fast=False)


def _stale_staging(mode):
    def build(ws):
        ds = ws.cut(SECS[mode])
        ws.seed(SECS[mode], mode)
        pid = dead_pid()
        st = ws.out.parent / f".out.staging-{pid}"
        st.mkdir()
        (st / "trajectory.csv").write_text("half")
        (ws.out.parent / ".out.lock").write_text(f"{pid}\n")
        return Run(run_argv(ds, ws, mode), out=ws.out)
    return Case("stale-staging-cleaned", mode, "outputs", "exit 0, complete; the dead run's staging folder and lock file gone",
                build, exits(0, None, states=("complete",)), fast=False)


def _killed_mid_swap():
    def build(ws):
        ds = ws.cut(120)
        (ds / "dataset.yaml").unlink()  # this run fails: the outputs put back must then stay as they were
        pid = dead_pid()
        old = ws.out.parent / f".out.old-{pid}"
        ws.seed(120, "batch", out=old)
        return Run(run_argv(ds, ws, "batch"), out=ws.out)
    return Case("killed-mid-swap-restored", "batch", "outputs",
                "a SIGKILL between the swap's renames left .out.old-PID: the next run puts it back (untouched)",
                build, exits(2, "dataset.yaml"), fast=True)


def _imu_only(mode):
    def fault(ds):
        def cfg(c):
            for k in ("gnss", "odometer"):
                c.pop(k, None)
        edit_yaml(ds / "dataset.yaml", cfg)
    return _simple("imu-only-recording", mode, lambda ds, ws: (fault(ds), run_argv(ds, ws, mode))[1],
                   exits((2, 3, 6), r"gnss|aiding|position|initiali"),
                   "a clear refusal (exit 2, 3 or 6) saying what aiding is missing; untouched", fast=False)


def _user_folder():
    def build(ws):
        ds = ws.cut(120)
        ws.out.mkdir()
        (ws.out / "thesis.tex").write_text("my own file\n")
        ws.snapshot = snapshot(ws.out)
        return Run(run_argv(ds, ws, "batch"), out=ws.out)
    return Case("out-holds-user-files", "batch", "outputs", "exit 5: the folder holds files fgnav did not write; untouched",
                build, exits(5, "did not write"), fast=True)


def _out_is_file(mode):
    def build(ws):
        ds = ws.cut(SECS[mode])
        ws.out.write_text("a file\n")
        return Run(run_argv(ds, ws, mode), out=ws.out)
    return Case("out-is-a-file", mode, "outputs", "exit 5: --out is not a folder; the file untouched",
                build, exits(5, "not a folder", states=("not-a-folder",)), fast=True)


def _out_vs_input(name, target, expect_msg):
    def build(ws):
        ds = ws.cut(120)
        ws.out = target(ds)
        ws.snapshot = snapshot(ws.out) if ws.out.is_dir() else None
        return Run(run_argv(ds, ws, "batch"), out=ws.out)
    return Case(name, "batch", "outputs", f"exit 5: {expect_msg}; the dataset untouched", build,
                exits(5, expect_msg, states=("untouched", "none")), fast=True)


def _build_cases() -> list[Case]:
    cases = []
    for mode in ("batch", "online"):
        for name, owner, fault, secs, spec in DATA_FAULTS:
            cases.append(_data_case(name, owner, fault, secs, spec, mode))
    for mode in ("batch", "online"):
        cases += [
            _simple("keyframe-interval-0", mode, lambda ds, ws, m=mode: run_argv(ds, ws, m, "--keyframe-interval", "0"),
                    exits(2, r"--keyframe-interval.*greater than 0"), "exit 2 naming --keyframe-interval; untouched"),
            _simple("without-gnss-after-past-end", mode,
                    lambda ds, ws, m=mode: run_argv(ds, ws, m, "--without", "gnss", "--after", "5000"),
                    exits(2, r"--after 5000.*recording spans"), "exit 2: T is past the end; untouched"),
            _withheld_inside(mode), _out_is_file(mode), _disk_full(mode), _permissions(mode, 0o022),
            _signal_case("ctrl-c-at-start-up", mode, signal.SIGINT, "imports", 130,
                         "exit 130 'interrupted', no traceback; previous outputs untouched"),
            _signal_case("sigterm-mid-run", mode, signal.SIGTERM, "staging", 143,
                         "exit 143 'terminated'; previous outputs untouched, no stray files",
                         secs=600 if mode == "batch" else 120),
            _simple("rerun-into-used-folder", mode, lambda ds, ws, m=mode: run_argv(ds, ws, m), exits(0, None, ("complete",)),
                    "exit 0; only the new run's files (old_only.txt gone)", fast=False),
            _imu_only(mode), _stale_staging(mode),
        ]
    cases += [
        _simple("keyframe-interval-minus-1", "batch", lambda ds, ws: run_argv(ds, ws, "batch", "--keyframe-interval", "-1"),
                exits(2, r"--keyframe-interval.*greater than 0"), "exit 2 naming --keyframe-interval; untouched"),
        _simple("lag-minus-5", "online", lambda ds, ws: run_argv(ds, ws, "online", "--lag", "-5"),
                exits(2, r"--lag.*greater than or equal to 0"), "exit 2 naming --lag; untouched"),
        _simple("bias-interval-0", "batch", lambda ds, ws: run_argv(ds, ws, "batch", "--bias-interval", "0"),
                exits(2, r"--bias-interval"), "exit 2 naming --bias-interval; untouched"),
        _simple("lag-not-a-number", "online", lambda ds, ws: run_argv(ds, ws, "online", "--lag", "ten"),
                exits(2, r"invalid float"), "exit 2 (usage); untouched"),
        _simple("after-without-without", "batch", lambda ds, ws: run_argv(ds, ws, "batch", "--after", "50"),
                exits(2, r"--after T needs --without"), "exit 2; untouched"),
        _simple("without-unknown-sensor", "batch", lambda ds, ws: run_argv(ds, ws, "batch", "--without", "sonar"),
                exits(2, r"sonar.*unknown sensor"), "exit 2 naming the sensor and the known ones; untouched"),
        _simple("lag-in-offline-mode", "batch", lambda ds, ws: run_argv(ds, ws, "batch", "--lag", "5"),
                exits(2, r"--mode online"), "exit 2: --lag needs --mode online; untouched"),
        _simple("options-file-bad-value", "batch",
                lambda ds, ws: ((ws.dir / "opt.yaml").write_text("keyframes:\n  max_interval_s: 0\n"),
                                run_argv(ds, ws, "batch", "--options", ws.dir / "opt.yaml"))[1],
                exits(2, r"opt.yaml.*max_interval_s"), "exit 2 naming the file and field; untouched"),
        _simple("options-file-missing", "batch", lambda ds, ws: run_argv(ds, ws, "batch", "--options", ws.dir / "nope.yaml"),
                exits(2, r"nope.yaml"), "exit 2 naming the file; untouched"),
        _simple("dataset-folder-missing", "batch", lambda ds, ws: run_argv(ws.dir / "nope", ws, "batch"),
                exits(3, r"nope.*not found"), "exit 3 naming the folder; untouched"),
        _readonly("batch"), _user_folder(), _killed_mid_swap(), _two_runs("batch"),
        _out_vs_input("out-equal-to-input", lambda ds: ds, "is the input"),
        _out_vs_input("out-inside-input", lambda ds: ds / "results", "inside the input"),
        _out_vs_input("out-contains-input", lambda ds: ds.parent, "contains the input"),
        _permissions("batch", 0o027),
        _signal_case("ctrl-c-in-online-start-up", "online", signal.SIGINT, "staging", 130,
                     "exit 130, no traceback; previous outputs untouched", secs=120),
        _disk_full("batch", command="simulate"),
        _simple("simulate-into-used-folder", "-",
                lambda ds, ws: ["simulate", "car-s1", "--duration", "120", "--out", ws.out],
                exits(0, None, ("complete",)), "exit 0; the folder holds the new dataset only", fast=False, kind="simulate"),
        _simple("simulate-unknown-preset", "-", lambda ds, ws: ["simulate", "car-s9", "--out", ws.out],
                exits(2, r"unknown preset"), "exit 2 listing the presets; untouched"),
        _evaluate_overlap(),
        _simple("evaluate-missing-truth", "-", lambda ds, ws: ["evaluate", ws.out, "--truth", ws.dir / "nope.csv", "--no-plots"],
                exits(3, r"nope.csv"), "exit 3 naming the truth file; the run folder untouched"),
        _simple("evaluate-without-run", "-", lambda ds, ws: ["evaluate", ws.dir / "empty", "--truth", ds / "truth.csv"],
                exits(2, r"fgnav run DATASET", states=("none",)), "exit 2 saying to run first", seed=False),
        _simple("evaluate-truth-no-overlap", "-",
                lambda ds, ws: (edit_csv(ds / "truth.csv", lambda d: d.assign(t_s=d.t_s + 10_000)),
                                ["evaluate", ws.out, "--truth", ds / "truth.csv", "--no-plots"])[1],
                exits(3, r"do not overlap"), "exit 3: no overlap in time; the run folder untouched"),
    ]
    return cases


CASES = _build_cases()
