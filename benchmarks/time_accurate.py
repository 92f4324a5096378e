"""Time-accurate CT6 verification benchmark (thesis §6.1.1, Figs. 6.5, Tables 6.3 and 6.5).

For one mesh: BDF2 time-accurate runs at N steps per period (step-size study), time-spectral runs with h harmonics,
then max Cl / max Cm of the last period beside the thesis's numbers, wall time per period, and the ratio of the
time-accurate (largest N) to the TS1 wall time beside the thesis's (Table 6.5: medium 498.8 s / 22.3 s ≈ 22×).

    python benchmarks/time_accurate.py --mesh coarse --steps 64,128,256 --periods 4 --harmonics 1,3
    python benchmarks/time_accurate.py --mesh medium --steps 128,256 --periods 3 --start time-spectral

``--start steady`` releases the steady flow at α_m (the thesis's procedure; its start-up transient decays over
several periods: on the medium mesh max Cl still changed 1 % from period 3 to 4). ``--start time-spectral``
starts from the TS3 solution on the same mesh (BDF2 history from its interpolant), so the periodic state of the
time-accurate scheme is reached in one or two periods; the per-period change of max Cl is printed either way.

Writes benchmarks/out/time_accurate_<mesh>.json (updated after every run, so a partial study survives) and the
results folders of every run under benchmarks/out/.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import tsaero
from tsaero.cases import CT6
from tsaero.io.results import jsonable

OUT = Path(__file__).resolve().parent / "out"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="coarse")
    ap.add_argument("--steps", default="64,128,256")
    ap.add_argument("--periods", type=int, default=4)
    ap.add_argument("--harmonics", default="1,3")
    ap.add_argument("--step-rtol", type=float, default=1e-6)
    ap.add_argument("--start", default="steady", choices=("steady", "time-spectral"),
                    help="TA initial condition: steady flow at α_m, or the TS3 periodic solution (BDF2 history)")
    ap.add_argument("--skip-ts", action="store_true", help="reuse the TS results already in the JSON file")
    a = ap.parse_args(argv)
    steps = [int(s) for s in a.steps.split(",") if s]
    harms = [int(s) for s in a.harmonics.split(",") if s]
    OUT.mkdir(parents=True, exist_ok=True)
    res_path = OUT / f"time_accurate_{a.mesh}.json"
    res = json.loads(res_path.read_text()) if res_path.exists() else {}
    res.setdefault("mesh", a.mesh)
    res.setdefault("ta", {})
    res.setdefault("ts", {})

    def save():
        res_path.write_text(json.dumps(jsonable(res), indent=2))

    for h in harms:
        if a.skip_ts and str(h) in res["ts"]:
            continue
        t0 = time.perf_counter()
        s = tsaero.forced(CT6, a.mesh, h, out=OUT / f"ts{h}_{a.mesh}")
        res["ts"][str(h)] = dict(max_cl=s["max_cl"], max_cm=s["max_cm"], wall_time_s=time.perf_counter() - t0,
                                 converged=s["converged"])
        save()
        print(f"TS{h}: max Cl {s['max_cl']:.6f}  max Cm {s['max_cm']:.7f}  wall {res['ts'][str(h)]['wall_time_s']:.1f} s",
              flush=True)
    tag = "" if a.start == "steady" else "_tsstart"
    ta = res.setdefault("ta" + tag, {})
    for N in steps:
        s = tsaero.forced_time_accurate(CT6, a.mesh, N, a.periods, step_rtol=a.step_rtol, start=a.start,
                                        start_harmonics=3, out=OUT / f"ta{N}_{a.mesh}{tag}")
        ta[str(N)] = {k: s[k] for k in ("max_cl", "max_cm", "last_period_max_cl_change", "converged",
                                        "wall_time_s", "wall_time_per_period_s", "newton_per_step",
                                        "periods_done", "per_period", "start", "start_wall_time_s")}
        save()
        print(f"TA N={N}: max Cl {s['max_cl']:.6f}  max Cm {s['max_cm']:.7f}  last-period change "
              f"{s['last_period_max_cl_change']}  wall {s['wall_time_s']:.1f} s ({s['wall_time_per_period_s']:.1f} s/period)",
              flush=True)
    for key in ("ta", "ta_tsstart"):
        if res.get(key):
            report(res, a.mesh, key)
    save()


def report(res, mesh, key="ta"):
    ref = CT6.reference
    ta, ts = res[key], res["ts"]
    start = "steady start" if key == "ta" else "start from the TS3 periodic solution"
    print(f"\nCT6 {mesh} mesh, time accurate from the {start}        ours              thesis (Table 6.3/6.5)")
    for N, r in sorted(ta.items(), key=lambda kv: int(kv[0])):
        print(f"TA N={N:>4}  max Cl {r['max_cl']:.6f}  max Cm {r['max_cm']:.7f}  {r['wall_time_per_period_s']:.1f} s/period")
    print(f"thesis TA N=256   max Cl {ref['max_cl'].get(mesh, {}).get('TA')}  max Cm {ref['max_cm'].get(mesh, {}).get('TA')}")
    Ns = sorted(int(n) for n in ta)
    if len(Ns) >= 2:
        a, b = ta[str(Ns[-2])]["max_cl"], ta[str(Ns[-1])]["max_cl"]
        res["step_change_max_cl" + key[2:]] = abs(b - a) / abs(b)
        print(f"max Cl change N={Ns[-2]}→{Ns[-1]}: {100 * abs(b - a) / abs(b):.3f} %  (acceptance < 0.5 %)")
    if Ns:
        best = ta[str(Ns[-1])]
        for h, r in sorted(ts.items()):
            err = (r["max_cl"] - best["max_cl"]) / best["max_cl"]
            errm = (r["max_cm"] - best["max_cm"]) / best["max_cm"]
            res.setdefault("ts_vs_" + key, {})[h] = dict(max_cl_rel=err, max_cm_rel=errm)
            th = ref["max_cl"].get(mesh, {})
            th_err = (th[f"TS{h}"] - th["TA"]) / th["TA"] if f"TS{h}" in th else None
            print(f"TS{h} vs TA N={Ns[-1]}: max Cl {100 * err:+.3f} %, max Cm {100 * errm:+.2f} %   thesis: "
                  f"{'—' if th_err is None else f'{100 * th_err:+.3f} %'}")
        if "1" in ts and key == "ta":
            ratio = best["wall_time_s"] / ts["1"]["wall_time_s"]
            res["ta_over_ts1_wall"] = ratio
            wt = ref["wall_time_s"].get(mesh, {})
            th_ratio = wt["TA"] / wt["TS1"] if wt else None
            print(f"wall time TA(N={Ns[-1]}, {best['periods_done']} periods) / TS1: {ratio:.1f}×   thesis: "
                  f"{'—' if th_ratio is None else f'{th_ratio:.1f}×'}  (ours on this 2-core machine, shared)")


if __name__ == "__main__":
    sys.exit(main())
