"""The `tsaero` command line: one subcommand per analysis.

Each analysis module exposes ``add_parser(subparsers)``; its parsers set ``func`` (or the module offers ``run``),
so a new analysis adds itself here by one line in COMMAND_MODULES.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys

COMMAND_MODULES = ["tsaero.flow.cli", "tsaero.eigen.cli", "tsaero.timeaccurate.cli", "tsaero.aeroelastic.cli"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tsaero", description="Time-spectral flutter and LCO analysis (tsaero).")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        mod = importlib.import_module(name)
        p = mod.add_parser(sub)
        if p.get_default("func") is None and hasattr(mod, "run"):
            p.set_defaults(func=mod.run)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:  # bad input: name the field, exit non-zero, write nothing
        print(f"tsaero {args.command}: error: {exc}", file=sys.stderr)
        return 2


def print_summary(summary: dict, as_json: bool, keys=()):
    if as_json:
        from .io.results import _jsonable

        json.dump(_jsonable(summary), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        for k in keys:
            if k in summary:
                print(f"{k:>22}: {summary[k]}")


if __name__ == "__main__":
    sys.exit(main())
