"""The eig-derivs CLI module: run() writes tables, plots and summary.json."""
import argparse
import json

import pytest

from tsaero.eigen import cli


def parse(argv):
    parser = argparse.ArgumentParser(prog="tsaero")
    sub = parser.add_subparsers(dest="command")
    cli.add_parser(sub)
    return parser.parse_args(["eig-derivs", *argv])


def test_run_writes_results(tmp_path, capsys):
    out = tmp_path / "eig"
    args = parse(["--beam", "--modes", "6", "--seed", "eigvec:1", "--r-max", "8",
                  "--no-reference", "--out", str(out), "--json"])
    assert cli.run(args) == 0
    s = json.loads(capsys.readouterr().out)
    assert json.loads((out / "summary.json").read_text()) == s
    for name in s["files"].values():
        assert (out / name).stat().st_size > 0
    assert (out / "fig_5_4_error_vs_modes.png").read_bytes()[:4] == b"\x89PNG"
    assert max(s["dot_product_test_rel_diff"].values()) < 1e-10
    d = s["design_derivatives"]
    assert d["adjoint_vs_fad_rel"] < 1e-8
    assert d["directional"]["adjoint_vs_fd_rel"] < 1e-6
    assert s["fig_5_4"]["eigval_max_error_modal"] < 1e-9
    lines = (out / "table_5_2_dot_product.csv").read_text().splitlines()
    assert lines[0].startswith("method,") and len(lines) == 4


@pytest.mark.parametrize("argv,msg", [
    (["--modes", "4"], "pass --beam"),
    (["--beam", "--seed", "eigvec:x"], "seed must be"),
    (["--beam", "--modes", "0"], "modes must be"),
    (["--beam", "--modes", "3", "--seed", "eigvec:5"], "seed index"),
])
def test_bad_arguments_exit_2(tmp_path, capsys, argv, msg):
    args = parse([*argv, "--r-max", "3", "--no-reference", "--out", str(tmp_path / "o")])
    assert cli.run(args) == 2
    assert msg in capsys.readouterr().err
