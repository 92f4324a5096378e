"""Is an optimized LCO speed real? Issue 10 item 5: march the optimized section time-accurately just below and just
above its V_f and look for decay below, growth above.

For each factor f (default 0.95 and 1.05) this runs `tsaero simulate --design <optimize out> --start-from <state>
--vf f·V_f` (Newmark-β + BDF2 dual time on the optimized grid at the optimized angle, from the periodic motion of a
converged time-spectral state), or reads such runs already made (--time-accurate). A march below V_f passes if the
motion does not grow and ends below the design amplitude; above, if it grows or ends above it (`verdict`). The
default state is the optimizer's own (<out>/optimized_state.npz); --start-from takes another, e.g. an `lco
--design` point with more harmonics, and --vf the V_f to bracket (default: the optimizer's). --optimum may also be
a design.json alone (one kept under benchmarks/aeroelastic/designs/, which records its own V_f, amplitude and
instances): then --start-from is required and --baseline-vf gives the baseline's V_f for the ratio. The thesis never
checked its optimum this way, so no thesis number stands beside ours.

    .venv/bin/python benchmarks/aeroelastic/optimum_time_accurate_check.py --optimum <optimize out> \\
        [--start-from STATE.npz] [--vf V] [--factors 0.95,1.05] [--periods 10] [--time-accurate <sim>,<sim>] \\
        [--baseline-vf V0] [--out <out>]

Writes <out>/summary.json and check.csv; each march keeps its own results folder under <out>/.
"""
import argparse
import csv
import json
import sys
from pathlib import Path

from tsaero.analyses.design import design_reference
from tsaero.cli import main as tsaero_main


def verdict(side: str, state: str, alpha1_deg, amplitude_deg: float) -> bool:
    """Whether a march on `side` ("below" or "above" V_f) behaves as a real V_f demands: below, not growing and
    ending under the design amplitude; above, growing or ending over it (a march that grew from 1° to a larger
    LCO and is settling there reads "decaying" over its last cycles)."""
    if side == "below":
        return state != "growing" and (alpha1_deg is None or alpha1_deg < amplitude_deg)
    return state == "growing" or (alpha1_deg is not None and alpha1_deg > amplitude_deg)


def optimum_summary(optimum: Path, baseline_vf: float | None) -> dict:
    """What the check needs of the optimum (case, mach, mesh, amplitude_deg, instances, optimized V_f, baseline
    V_f): an optimize results folder's summary.json, or what a design.json records of its own point."""
    if optimum.is_dir():
        s = json.loads((optimum / "summary.json").read_text())
        if baseline_vf is not None:
            s["baseline"] = dict(s["baseline"], vf=baseline_vf)
        return s
    try:
        ref = design_reference(optimum)
    except ValueError as exc:
        raise SystemExit(f"--optimum: {exc}") from None
    if ref is None or ref["case"] is None:
        raise SystemExit(f"--optimum: {optimum} does not record its case, Mach number, grid, V_f, amplitude and "
                         "instances (a design.json written by optimize)")
    return dict(case=ref["case"], mach=ref["mach"], mesh=ref["mesh"], amplitude_deg=ref["amplitude_deg"],
                instances=ref["instances"], optimized=dict(vf=ref["vf"]), baseline=dict(vf=baseline_vf))


def march(optimum: Path, s: dict, state: Path, vf: float, periods: float, out: Path) -> dict:
    """`tsaero simulate` of the optimized section (results folder `optimum`, its summary `s`) at `vf` from
    `state`; the march's summary."""
    rc = tsaero_main(["simulate", "--case", s["case"], "--mach", str(s["mach"]), "--mesh", s["mesh"],
                      "--design", str(optimum), "--start-from", str(state), "--vf", repr(vf), "--periods",
                      str(periods), "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    summary["exit_status"] = rc
    return summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--optimum", required=True, help="a `tsaero optimize` results folder, or a design.json")
    ap.add_argument("--baseline-vf", type=float, default=None, help="the baseline's V_f (default: the optimize "
                    "run's; required with a design.json for the ratio)")
    ap.add_argument("--start-from", default=None, help="the time-spectral state to start from (default: "
                    "<optimum>/optimized_state.npz)")
    ap.add_argument("--vf", type=float, default=None, help="the V_f to bracket (default: the optimizer's)")
    ap.add_argument("--factors", default="0.95,1.05", help="multiples of V_f to march at (below and above 1)")
    ap.add_argument("--periods", type=float, default=10.0, help="pitch periods of each march")
    ap.add_argument("--time-accurate", default=None, help="comma-separated `tsaero simulate` results folders "
                    "already run (instead of marching)")
    ap.add_argument("--out", default="benchmarks/out/optimum_time_accurate_check")
    args = ap.parse_args(argv)
    optimum, out = Path(args.optimum), Path(args.out)
    opt = optimum_summary(optimum, args.baseline_vf)
    amplitude = float(opt["amplitude_deg"])
    vf = float(args.vf if args.vf is not None else opt["optimized"]["vf"])
    if args.start_from is None and not optimum.is_dir():
        raise SystemExit("--start-from: required with a design.json (it keeps no state)")
    state = Path(args.start_from) if args.start_from else optimum / "optimized_state.npz"
    out.mkdir(parents=True, exist_ok=True)
    if args.time_accurate:
        runs = [json.loads((Path(f) / "summary.json").read_text()) | dict(folder=f)
                for f in args.time_accurate.split(",") if f]
    else:
        factors = [float(f) for f in args.factors.split(",") if f]
        if any(f <= 0 or f == 1.0 for f in factors):
            raise SystemExit(f"--factors: positive multiples of V_f other than 1, got {args.factors}")
        runs = []
        for f in factors:
            folder = out / f"simulate_{f:g}"
            runs.append(march(optimum, opt, state, f * vf, args.periods, folder) | dict(folder=str(folder)))
    rows = []
    for r in runs:
        factor = float(r["vf"]) / vf
        side = "below" if factor < 1 else "above"
        ok = verdict(side, r["state"], r.get("alpha1_deg"), amplitude)
        rows.append(dict(folder=r["folder"], factor=factor, vf=float(r["vf"]), side=side, state=r["state"],
                         alpha1_deg=r.get("alpha1_deg"), growth_rate=r.get("growth_rate"),
                         frequency_ratio=r.get("frequency_ratio"), periods=r.get("periods"),
                         wall_time_s=r.get("march_wall_time_s", r.get("wall_time_s")), passes=ok))
        print(f"V_f {float(r['vf']):.6f} ({factor:.3f} × {vf:.6f}, {side}): {r['state']}, |α₁| {r.get('alpha1_deg')}°"
              f" (design {amplitude}°), growth rate {r.get('growth_rate')}, {rows[-1]['wall_time_s'] or 0:.0f} s → "
              f"{'as a real V_f demands' if ok else 'NOT as a real V_f demands'}")
    passed = bool(rows) and all(r["passes"] for r in rows) and {r["side"] for r in rows} == {"below", "above"}
    with open(out / "check.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "summary.json").write_text(json.dumps(dict(
        optimum=str(optimum), start_from=str(state), vf=vf, amplitude_deg=amplitude, instances=opt["instances"],
        optimizer_vf=opt["optimized"]["vf"], baseline_vf=opt["baseline"]["vf"], rows=rows, passed=passed), indent=1))
    base = opt["baseline"]["vf"]
    base_text = f"baseline {base:.6f}, × {vf / base:.3f}" if base else "baseline not given"
    print(f"item 5 {'passes' if passed else 'fails'}: V_f {vf:.6f} (the optimizer's {opt['optimized']['vf']:.6f} "
          f"with n = {opt['instances']}; {base_text}); the thesis never ran this check")
    print(f"results in {out}/")
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
