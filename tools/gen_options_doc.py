#!/usr/bin/env python
"""Regenerate the run-options reference in docs/api.md from fgnav.options.RunOptions.

    .venv/bin/python tools/gen_options_doc.py          # rewrite the generated section
    .venv/bin/python tools/gen_options_doc.py --check  # exit 1 when docs/api.md is out of date

The table is built by :func:`fgnav.options_doc.markdown` (types, defaults and bounds from the pydantic
model, effects from the ``#:`` comments in fgnav/options.py); tests/test_install.py checks the
committed file is current.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fgnav.options_doc import splice

DOC = ROOT / "docs" / "api.md"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only check; exit 1 when the doc is out of date")
    args = ap.parse_args()
    old = DOC.read_text() if DOC.is_file() else ""
    new = splice(old)
    if args.check:
        if new != old:
            print(f"{DOC} is out of date: run tools/gen_options_doc.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new)
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
