"""`tsaero flutter | flutter-boundary | lco`: bad input names the field; cases and TOML files; checkpoints."""
import json

import numpy as np
import pytest

import tsaero  # noqa: F401
from tsaero.aeroelastic.sweeps import Checkpoint
from tsaero.aeroelastic.system import AeroelasticState
from tsaero.analyses.plots import curve_points
from tsaero.cases import get_case, load_case_file
from tsaero.cli import main, parse_range


@pytest.mark.parametrize("argv, field", [
    (["flutter", "--mach", "0.8", "--amplitude-deg", "0"], "--amplitude-deg"),
    (["flutter", "--mach", "0.8", "--amplitude-deg", "-0.5"], "--amplitude-deg"),
    (["flutter", "--mach", "0.8", "--instances", "4"], "--instances"),
    (["flutter", "--mach", "1.2"], "--mach"),
    (["flutter", "--mach", "0.8", "--precond", "ilu"], "--precond"),
    (["flutter", "--mach", "0.8", "--mesh", "huge"], "--mesh"),
    (["flutter", "--mach", "0.8", "--case", "ct6"], "case"),
    (["flutter", "--mach", "0.8", "--case", "nope"], "case"),
    (["flutter-boundary", "--mach", "0.90:0.70:0.01"], "--mach"),
    (["flutter-boundary", "--mach", "0.70:0.90:-0.01"], "--mach"),
    (["flutter-boundary", "--mach", "0.70:0.72:0.02", "--warm-start", "three-level"], "--warm-start"),
    (["lco", "--amplitude-deg", "0.0:1.0:0.5"], "--amplitude-deg"),
    (["lco", "--amplitude-deg", "0.1:1.0:0.5", "--harmonics", "0,1"], "--harmonics"),
    (["flutter-boundary", "--mach", "0.70:0.72:0.02", "--workers", "0"], "--workers"),
    (["lco", "--amplitude-deg", "0.1:1.0:0.5", "--workers", "0"], "--workers"),
    (["flutter", "--mach", "0.8", "--flow-precision", "half"], "--flow-precision"),
    (["flutter", "--mach", "0.8", "--flow-corrections", "-1"], "--flow-corrections"),
    (["lco", "--amplitude-deg", "0.1:1.0:0.5", "--flow-block", "block_jacobi"], "--flow-block"),
    (["flutter-boundary", "--mach", "0.70:0.72:0.02", "--arclength-step", "0.1"], "--arclength-step"),
    (["flutter-boundary", "--mach", "0.70:0.72:0.02", "--warm-start", "arclength", "--arclength-min-step", "0"],
     "--arclength-min-step"),
    (["flutter-boundary", "--mach", "0.70:0.72:0.02", "--warm-start", "arclength", "--arclength-step", "1",
      "--arclength-max-step", "0.5"], "--arclength-max-step"),
    (["flutter-boundary", "--mach", "0.70:0.72:0.02", "--warm-start", "arclength", "--arclength-points", "0"],
     "--arclength-points"),
])
def test_bad_input_exits_2_naming_the_field(argv, field, capsys, tmp_path):
    rc = main(argv + ["--out", str(tmp_path / "out")])
    assert rc == 2
    assert field in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_negative_mass_ratio_in_a_case_file(tmp_path, capsys):
    p = tmp_path / "neg.toml"
    p.write_text("[section]\na = -2.0\nx_alpha = 1.8\nr_alpha2 = 3.48\nomega_h_ratio = 1.0\nmu = -60\n")
    assert main(["flutter", "--mach", "0.8", "--case", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "mu" in capsys.readouterr().err


def test_toml_case_round_trip(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('[case]\nname = "mine"\nairfoil = "naca0012"\nalpha_mean_deg = 1\nmach = 0.75\n'
                 "[section]\na = -0.5\nx_alpha = 0.2\nr_alpha2 = 0.6\nomega_h_ratio = 0.4\nmu = 50\n")
    c = load_case_file(p)
    assert c.section.name == "mine" and c.section.mu == 50.0 and c.section.pivot_x == pytest.approx(0.25)
    assert c.mach == 0.75 and c.airfoil == "naca0012" and c.alpha_mean_deg == 1.0 and c.pivot == c.section.pivot_x
    assert get_case(str(p)).section == c.section
    p.write_text("[section]\na = -0.5\nx_alpha = 0.2\nr_alpha2 = 0.6\nomega_h_ratio = 0.4\nmu = 50\nstiffness = 3\n")
    with pytest.raises(ValueError, match="stiffness"):
        load_case_file(p)
    p.write_text("[section]\na = -0.5\nx_alpha = 0.2\n")
    with pytest.raises(ValueError, match="r_alpha2"):
        load_case_file(p)
    p.write_text('[case]\nairfoil = "naca9999"\n[section]\na = -0.5\nx_alpha = 0.2\nr_alpha2 = 0.6\n'
                 "omega_h_ratio = 0.4\nmu = 50\n")
    with pytest.raises(ValueError, match="airfoil"):
        load_case_file(p)


def test_builtin_cases_match_the_tables():
    iso, tho = get_case("isogai").section, get_case("thomas-lco").section
    assert (iso.a, iso.x_alpha, iso.r_alpha2, iso.omega_h_ratio, iso.mu) == (-2.0, 1.8, 3.48, 1.0, 60.0)
    assert (tho.a, tho.x_alpha, tho.r_alpha2, tho.omega_h_ratio, tho.mu) == (-0.6, 0.25, 0.75, 0.5, 75.0)
    assert iso.pivot_x == pytest.approx(-0.5) and tho.pivot_x == pytest.approx(0.2)


def test_parse_range():
    assert parse_range("0.70:0.90:0.05", "--mach") == [0.7, 0.75, 0.8, 0.85, 0.9]
    assert parse_range("0.8", "--mach") == [0.8]
    with pytest.raises(ValueError, match="wrong order"):
        parse_range("2:1:0.1", "--amplitude-deg")


def test_non_converged_points_are_recorded_but_never_plotted(tmp_path):
    recs = [dict(vf=1.0, amplitude_deg=0.1, converged=True), dict(vf=9.0, amplitude_deg=0.2, converged=False),
            dict(vf=1.1, amplitude_deg=0.3, converged=True)]
    x, y = curve_points(recs, "amplitude_deg")
    assert list(x) == [1.0, 1.1] and list(y) == [0.1, 0.3]
    ck = Checkpoint(tmp_path / "ck")
    q = AeroelasticState(np.asarray(1.2), np.asarray(0.9), np.zeros(3), np.ones(3), np.ones((3, 4, 2, 2)))
    ck.write("0.1000", dict(recs[0], mach=0.8), q)
    ck.write("0.2000", dict(recs[1], mach=0.8), q)
    assert ck.record("0.2000")["converged"] is False
    assert ck.state("0.2000") is None  # a failed point leaves no state to continue from
    back = ck.state("0.1000")
    assert float(back.vf) == 1.2 and back.flow.shape == (3, 4, 2, 2)
    lines = (tmp_path / "ck" / "points.csv").read_text().splitlines()
    assert len(lines) == 3 and "False" in lines[2]


@pytest.mark.slow
def test_flutter_and_boundary_cli_on_tiny_mesh(tmp_path):
    out = tmp_path / "fb"
    argv = ["flutter-boundary", "--case", "isogai", "--mesh", "tiny", "--mach", "0.70:0.72:0.02", "--amplitude-deg",
            "0.5", "--vf", "1.45", "--omega-ratio", "1.4", "--out", str(out)]
    assert main(argv) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["n_converged"] == 2 and s["min_vf"] > 0
    assert (out / "flutter_boundary.png").exists()
    # resuming: a rerun finds both points in the checkpoint and solves nothing
    assert main(argv) == 0
    s2 = json.loads((out / "summary.json").read_text())
    assert s2["points"][1]["vf"] == s["points"][1]["vf"]
    assert s2["wall_time_s"] < s["wall_time_s"]


def test_a_viscous_boundary_is_drawn_beside_the_thesis_viscous_values(monkeypatch, tmp_path):
    from tsaero.analyses import aeroelastic

    drawn = {}
    point = dict(omega_ratio=1.3, reduced_frequency=0.12, converged=True, newton_steps=1, gmres_total=1, wall_time_s=0.0)
    monkeypatch.setattr(aeroelastic, "_boundary", lambda system, machs, **kw: [dict(point, mach=m, vf=1.4) for m in machs])
    monkeypatch.setattr(aeroelastic.plots, "flutter_boundary",
                        lambda path, recs, reference, title: drawn.update(reference=reference, title=title))
    res = aeroelastic.flutter_boundary("isogai", (0.70, 0.72), "tiny", model="rans", out=tmp_path / "b")
    # the RANS-SA values of §6.1.4 (V_f 1.42 at M = 0.70), not the Euler ones (1.32)
    assert drawn["reference"]["vf"] == {"0.70": 1.42, "0.72": 1.30} and "rans" in drawn["title"]
    assert [c["thesis"] for c in res.summary["comparison"]] == [1.42, 1.30]
