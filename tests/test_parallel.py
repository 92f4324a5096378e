"""Sweeps on a Dask cluster: the same points as the serial run, the same checkpoints; the segment split."""
import json

import pytest

import tsaero
from tsaero.aeroelastic.parallel import split_segments

pytest.importorskip("dask.distributed")

MACHS = [0.50, 0.55]


def test_split_segments_contiguous_and_complete():
    keys = list(range(11))
    segs = split_segments(keys, 3)
    assert [k for s in segs for k in s] == keys and len(segs) == 3
    assert max(map(len, segs)) - min(map(len, segs)) <= 1
    assert split_segments([1, 2], 5) == [[1], [2]]  # never an empty segment
    with pytest.raises(ValueError, match="workers"):
        split_segments(keys, 0)


@pytest.mark.slow  # each worker process compiles the tiny-grid problem: 55 s with a warm XLA cache, ~4 min cold
def test_two_worker_local_cluster_gives_the_serial_points(tmp_path):
    kw = dict(mesh="tiny", amplitude_deg=0.5, vf=2.0, omega_ratio=1.5)
    serial = tsaero.flutter_boundary("isogai", MACHS, out=tmp_path / "serial", **kw)
    shown = []  # a progress callback (the CLI's holds a console): it must stay with the driver, not travel
    par = tsaero.flutter_boundary("isogai", MACHS, out=tmp_path / "par", workers=2, progress=shown.append, **kw)
    assert serial.converged and par.converged
    for a, b in zip(serial["points"], par["points"]):
        assert a["mach"] == b["mach"]
        # the parallel segments start cold, the serial second point warm: the same solution to the tolerance
        assert b["vf"] == pytest.approx(a["vf"], rel=1e-7) and b["omega_ratio"] == pytest.approx(a["omega_ratio"], rel=1e-7)
    ck = tmp_path / "par.checkpoint"
    rows = (ck / "points.csv").read_text().splitlines()
    assert len(rows) == 1 + len(MACHS) and rows[1].startswith("0.5000")
    assert {json.loads(p.read_text())["key"] for p in ck.glob("point_*.json")} == {f"{m:.4f}" for m in MACHS}
    assert all((ck / f"segment_{k}.log").read_text().count("Newton") > 0 for k in range(2))  # progress streamed
    assert any("2/2 points written" in m for m in shown)
    # a serial rerun on the parallel run's folder resumes every point (bit-identical: read back, not re-solved)
    again = tsaero.flutter_boundary("isogai", MACHS, out=tmp_path / "par", **kw)
    assert [p["vf"] for p in again["points"]] == [p["vf"] for p in par["points"]]
