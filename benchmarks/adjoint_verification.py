"""The coupled adjoint against finite differences (thesis Tables 7.1–7.2; issue 10 acceptance).

    python benchmarks/adjoint_verification.py [--quick]

Runs `tsaero.adjoint` with the FD check on (1) the Table 7.2 set-up on the medium mesh (Thomas section of Table 6.7,
0.1°, n = 3, 8 FFD points + AOA) at M = 0.80 — our medium-grid solver does not converge the point at the thesis's
M = 0.825 (see the issue notes) — and (2) the Isogai section on the coarse mesh at M = 0.70 and 0.80; prints, per
case, how many of the 9 V_f derivatives agree to ≤ 1e-5 and the worst relative error beside the thesis's range
(1e-6 … 1.6e-3), and the adjoint and primal wall times beside Table 7.1's. Results: results/bench_adjoint/<case>/.
--quick runs the coarse cases only (≈ 15 min on the 2-core machine; the medium case adds ≈ 20 min).
"""
import argparse
import json
from pathlib import Path

import tsaero
from tsaero.analyses.design import ADJOINT_REFERENCE

CASES = [("thomas_medium_M080", dict(case="thomas-lco", mach=0.80, mesh="medium", amplitude_deg=0.1)),
         ("isogai_coarse_M070", dict(case="isogai", mach=0.70, mesh="coarse", amplitude_deg=0.5)),
         ("isogai_coarse_M080", dict(case="isogai", mach=0.80, mesh="coarse", amplitude_deg=0.5))]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    rows = []
    for name, kw in CASES[1:] if a.quick else CASES:
        out = Path("results/bench_adjoint") / name
        r = tsaero.adjoint(**kw, ffd=8, functions=("vf", "cl_mean"), verify_fd=[1e-5, 1e-6, 1e-7], out=out)
        if "fd_check" not in r.summary:
            rows.append(dict(case=name, converged=False, message=r.message))
            continue
        errs = [row["relative_error"] for row in r["fd_check"]["rows"]["vf"]]
        rows.append(dict(case=name, vf=r["functions_values"]["vf"], vf_within_1e5=sum(e <= 1e-5 for e in errs),
                         vf_worst=max(errs), cl_worst=max(row["relative_error"] for row in r["fd_check"]["rows"]["cl_mean"]),
                         adjoint_iterations={n: r["adjoint"][n]["iterations"] for n in ("vf", "cl_mean")},
                         adjoint_time_s={n: r["adjoint"][n]["wall_time_s"] for n in ("vf", "cl_mean")},
                         primal_time_s=r["primal"]["wall_time_s"]))
    ref = ADJOINT_REFERENCE
    print(f"{'case':<22} {'V_f':>8} {'≤1e-5':>6} {'worst V_f':>10} {'worst C̄_l':>10} {'GMRES vf/cl':>12} "
          f"{'adjoint vf s':>12} {'primal s':>9}")
    for r in rows:
        if not r.get("vf"):
            print(f"{r['case']:<22} not converged: {r['message']}")
            continue
        print(f"{r['case']:<22} {r['vf']:8.5f} {r['vf_within_1e5']:>4}/9 {r['vf_worst']:10.2e} {r['cl_worst']:10.2e} "
              f"{r['adjoint_iterations']['vf']:>5}/{r['adjoint_iterations']['cl_mean']:<6} "
              f"{r['adjoint_time_s']['vf']:12.1f} {r['primal_time_s']:9.1f}")
    print(f"{'thesis (Tables 7.1-2)':<22} {'':>8} {'':>6} {ref['fd_relative_error_range'][1]:10.2e} {'':>10} "
          f"{ref['adjoint_iterations']['vf']:>5}/{ref['adjoint_iterations']['cl_mean']:<6} "
          f"{ref['adjoint_time_s']['vf']:12.1f} {ref['primal_time_s']:9.1f}")
    Path("results/bench_adjoint").mkdir(parents=True, exist_ok=True)
    Path("results/bench_adjoint/summary.json").write_text(json.dumps(dict(rows=rows, reference=ref), indent=2))


if __name__ == "__main__":
    main()
