"""Install and API: the demo ships in the package, the optional extras fail with a message, heavy
modules stay unimported where they are not needed, the typed API and the options reference are current."""
from __future__ import annotations

import inspect
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

import fgnav
from fgnav.options import RunOptions, load_options

ROOT = Path(__file__).resolve().parents[1]


def _py(code: str, cwd=None, timeout=300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout)


def test_demo_is_package_data_and_data_folder_is_the_same_files():
    pkg = ROOT / "fgnav" / "data" / "car-s1-demo"
    assert (pkg / "dataset.yaml").is_file()
    link = ROOT / "data" / "car-s1-demo"
    assert link.resolve() == pkg.resolve()  # one copy: data/car-s1-demo links into the package


def test_help_imports_nothing_heavy():
    heavy = ["numpy", "pandas", "scipy", "gtsam", "matplotlib", "dask", "open3d", "cv2", "fgnav.compare"]
    r = _py("import sys\nfrom fgnav.cli import build_parser\nbuild_parser().format_help()\n"
            f"print(sorted(m for m in {heavy!r} if m in sys.modules))")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


@pytest.mark.slow
def test_run_does_not_import_scipy_stats_dask_open3d_or_opencv(tmp_path):
    demo = ROOT / "data" / "car-s1-demo"
    r = _py("import sys\nfrom fgnav.cli import main\n"
            f"rc = main(['run', {str(demo)!r}, '--out', {str(tmp_path / 'out')!r}, '-q'])\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed', 'open3d', 'cv2') "
            "or m.startswith('scipy.stats'))\nprint('RC', rc, bad)")
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "RC 0 []"


def test_missing_extra_is_a_message_with_the_pip_command(tmp_path):
    # OpenCV made unimportable (as without fgnav[camera]): `fgnav features` says what to install, exit 2
    r = _py("import sys\nsys.modules['cv2'] = None\nfrom fgnav.cli import main\n"
            f"sys.exit(main(['features', {str(tmp_path)!r}, '--out', {str(tmp_path / 'f.csv')!r}]))")
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "pip install 'fgnav[camera]'" in r.stderr and "Traceback" not in r.stderr
    r = _py("import sys\nsys.modules['open3d'] = None\nfrom fgnav.extras import require_extra, MissingExtraError\n"
            "try:\n    require_extra('open3d')\nexcept MissingExtraError as e:\n    print(e.exit_code, e)\n")
    assert r.stdout.startswith("2 ") and "fgnav[lidar]" in r.stdout


def test_options_dump_round_trips_through_options_file(tmp_path, capsys):
    from fgnav.cli import main

    assert main(["options", "--dump"]) == 0
    text = capsys.readouterr().out
    (tmp_path / "o.yaml").write_text(text)
    assert load_options(tmp_path / "o.yaml") == RunOptions()
    # an edited file comes back as edited, and --options applies it
    d = yaml.safe_load(text)
    d["gnss"]["robust_threshold"] = 3.5
    d["online"]["lag_s"] = 2.0
    (tmp_path / "e.yaml").write_text(yaml.safe_dump(d))
    assert main(["options", "--dump", "--options", str(tmp_path / "e.yaml")]) == 0
    back = yaml.safe_load(capsys.readouterr().out)
    assert back["gnss"]["robust_threshold"] == 3.5 and back["online"]["lag_s"] == 2.0
    assert back == {**yaml.safe_load(text), "gnss": back["gnss"], "online": back["online"]}


def test_options_reference_is_current_and_complete():
    from fgnav.options_doc import option_rows, splice

    doc = (ROOT / "docs" / "api.md").read_text()
    assert splice(doc) == doc, "docs/api.md is out of date: run tools/gen_options_doc.py"
    rows = option_rows()
    defaults = RunOptions().model_dump(mode="json")
    leaves = []

    def walk(d, p=""):
        for k, v in d.items():
            if isinstance(v, dict) and v:
                walk(v, f"{p}{k}.")
            else:
                leaves.append(f"{p}{k}")
    walk(defaults)
    assert sorted(r["key"] for r in rows) == sorted(leaves)  # every field, once
    assert [r["key"] for r in rows if not r["effect"]] == []  # each with its effect (a #: comment in options.py)
    for r in rows:
        assert f"`{r['key']}`" in doc


def test_public_api_is_annotated():
    assert (ROOT / "fgnav" / "py.typed").is_file()
    missing = []
    for name in fgnav.__all__:
        if name == "__version__":
            continue
        obj = getattr(fgnav, name)
        if inspect.ismodule(obj):  # fgnav.evaluate.evaluate, fgnav.compare.compare, fgnav.export.export
            obj = vars(obj)[name]
        fns = [obj] if inspect.isfunction(obj) else [m for n, m in vars(obj).items() if inspect.isfunction(m)
                                                      and not n.startswith("_")]
        for fn in fns:
            sig = inspect.signature(fn)
            for p in sig.parameters.values():
                if p.name not in ("self", "cls") and p.annotation is inspect.Parameter.empty:
                    missing.append(f"{name}.{fn.__name__}({p.name})")
            if sig.return_annotation is inspect.Signature.empty and fn.__name__ != "__init__":
                missing.append(f"{name}.{fn.__name__} -> ?")
    assert missing == []


@pytest.mark.slow
def test_wheel_holds_the_demo_and_the_type_marker(tmp_path):
    """Build a wheel from a copy of the tree (no build files in the repository) and look inside."""
    pip = shutil.which("pip", path=str(Path(sys.executable).parent))
    if pip is None:
        pytest.skip("pip not available beside the interpreter")
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, symlinks=True,
                    ignore=shutil.ignore_patterns(".venv", ".git", "out", "__pycache__", "*.egg-info", "build", ".pytest_cache"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "w"), str(src)],
                       capture_output=True, text=True, timeout=900)
    if r.returncode != 0 and "No matching distribution" in r.stderr:
        pytest.skip("cannot fetch the build backend (offline)")
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = (tmp_path / "w").glob("fgnav-*.whl")
    names = set(zipfile.ZipFile(whl).namelist())
    demo = {p.name for p in (ROOT / "fgnav" / "data" / "car-s1-demo").iterdir()}
    assert {f"fgnav/data/car-s1-demo/{n}" for n in demo} <= names
    assert "fgnav/py.typed" in names
    meta = next(n for n in names if n.endswith(".dist-info/METADATA"))
    text = zipfile.ZipFile(whl).read(meta).decode()
    assert "Provides-Extra: lidar" in text and "Provides-Extra: camera" in text and "Provides-Extra: all" in text
    core = [ln for ln in text.splitlines() if ln.startswith("Requires-Dist:") and "extra ==" not in ln]
    assert not any("open3d" in ln or "opencv" in ln for ln in core)
