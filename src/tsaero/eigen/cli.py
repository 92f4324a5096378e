"""``tsaero eig-derivs``: the eigen-derivative verification study of thesis §5.5.

Registered by `tsaero.cli` (``add_parser``; ``run`` is the command).
"""
from __future__ import annotations

import argparse
import json
import sys

COMMAND = "eig-derivs"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``eig-derivs`` subcommand on an argparse subparsers object."""
    p = subparsers.add_parser(
        COMMAND,
        help="verify eigenvalue/eigenvector reverse derivatives (thesis ch. 5) on a beam",
        description="Dot-product test (Table 5.2), error vs a reference (Table 5.3), error vs "
                    "number of modes (Fig. 5.4) and design derivatives dJ/dh for the "
                    "cantilever beam of Table 5.1.",
    )
    p.add_argument("--beam", action="store_true",
                   help="use the cantilever beam of Table 5.1 (the only built-in problem)")
    p.add_argument("--modes", type=int, default=10, help="number of modes r (default 10)")
    p.add_argument("--seed", default="eigvec:1",
                   help="reverse seed: 'eigval:i', 'eigvec:i' (1-based) or 'random' (default eigvec:1)")
    p.add_argument("--r-max", type=int, default=20, dest="r_max",
                   help="largest r of the Fig. 5.4 sweep (default 20)")
    p.add_argument("--rng-seed", type=int, default=0, dest="rng_seed", help="random seed (default 0)")
    p.add_argument("--no-reference", action="store_true", dest="no_reference",
                   help="skip the JAX reverse-mode reference (Table 5.3)")
    p.add_argument("--out", default="results/eig-derivs", help="output folder")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run the study; returns the exit status (0 ok, 2 bad arguments)."""
    from .study import run_beam_study

    if not getattr(args, "beam", False):
        print("eig-derivs: no problem selected; pass --beam (the only built-in problem)",
              file=sys.stderr)
        return 2
    try:
        summary = run_beam_study(
            args.out, modes=args.modes, seed=args.seed,
            rng_seed=getattr(args, "rng_seed", 0), r_max=getattr(args, "r_max", 20),
            with_jax=not getattr(args, "no_reference", False),
        )
    except ValueError as exc:
        print(f"eig-derivs: {exc}", file=sys.stderr)
        return 2
    if getattr(args, "json", False):
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        _print_summary(summary, args.out)
    return 0


def _print_summary(s, out) -> None:
    from rich.console import Console
    from rich.table import Table

    c = Console()
    t = Table(title="Dot-product test (Table 5.2), full basis")
    t.add_column("method")
    t.add_column("relative difference")
    for m, v in s["dot_product_test_rel_diff"].items():
        t.add_row(m, f"{v:.2e}")
    c.print(t)
    f = s["fig_5_4"]
    c.print(f"Fig. 5.4 (reference {f['reference']}): eigenvalue seed max error modal "
            f"{f['eigval_max_error_modal']:.2e}, improved {f['eigval_max_error_improved']:.2e}; "
            f"eigenvector seed improved < 1e-6 from r = {f['eigvec_improved_first_r_below_1e-6']}")
    d = s["design_derivatives"]
    c.print("dJ/dh vs central FD (rel.): " + ", ".join(
        f"{m} {d[f'{m}_vs_fd_rel']:.2e}" for m in ("adjoint", "modal", "improved_modal", "fad_direct")))
    c.print(f"results written to {out}/ (summary.json, CSV, PNG)")
