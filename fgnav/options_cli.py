"""``fgnav options``: the run options, their defaults and their meaning (docs/api.md).

- ``fgnav options --dump`` prints every option with its default as YAML, which ``fgnav run --options``
  reads back unchanged; ``--options FILE`` first applies a file (the effective options are printed);
- ``fgnav options`` prints the table of options (key, default, unit, effect).
"""
from __future__ import annotations


def cmd_options(args) -> int:
    from .options import RunOptions, load_options
    from .options_doc import dump_yaml, option_rows

    opt = load_options(args.options) if args.options else RunOptions()
    if args.dump:
        print(dump_yaml(opt), end="")
        return 0
    for r in option_rows():
        unit = f" [{r['unit']}]" if r["unit"] else ""
        print(f"{r['key']} = {r['default']}{unit}\n    {r['effect']}")
    print("\nfgnav options --dump > options.yaml  writes them all as YAML for fgnav run --options options.yaml")
    return 0


def add_parsers(sub) -> None:
    """Add ``options`` to ``fgnav``'s subparsers."""
    o = sub.add_parser("options", help="the run options: defaults, units and effect; --dump writes them as YAML")
    o.add_argument("--dump", action="store_true", help="print every option as YAML (loadable by fgnav run --options)")
    o.add_argument("--options", metavar="FILE", help="apply this options file first and print the result")
    o.set_defaults(func=cmd_options)
