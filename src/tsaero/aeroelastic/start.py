"""Starting points for the first point of a sweep (thesis §3.2 leaves it to the user; Thomas et al. use a linear
flutter solution).

`theodorsen_estimate` is a linear k-method (V–g) flutter estimate with Theodorsen's incompressible unsteady
aerodynamics, the circulatory part scaled by the Prandtl–Glauert factor 1/√(1−M²): for harmonic motion
u = û e^{iωt} the typical section (eq. 2.8) reads K û = V_f² [k² μ M + Â(k)/π] û with k = ω̄/(V_f √μ); each k gives a
complex eigenvalue λ = 1/V_f² (artificial damping g = Im λ/Re λ) and flutter is where g crosses zero. It costs
nothing and gives V_f, ω̄ and the complex plunge/pitch ratio of the flutter mode, from which the coupled solve
starts after one flow-only solve with that motion. It ignores shocks, so in the transonic range it can be far off;
there, start from a converged subsonic point (the warm start of §3.2) or give (V_f, ω̄) by hand.
"""
from __future__ import annotations

import numpy as np
from scipy.special import hankel2

from ..structure import TypicalSection


def theodorsen_C(k):
    return hankel2(1, k) / (hankel2(1, k) + 1j * hankel2(0, k))


def theodorsen_matrix(k: float, a: float, mach: float = 0.0) -> np.ndarray:
    """Â(k) with [−C_l·(½ρU²c); 2C_m·(½ρU²c²)] / (ρU²b, ρU²b²) for unit (h/b, α) amplitudes at reduced frequency k.

    i.e. the load vector of eq. (2.8) per unit V_f²/π... scaled as f̄ = [−C_l, 2C_m] = Â [h/b, α]."""
    C = theodorsen_C(k) / np.sqrt(1.0 - mach**2)
    ik, k2 = 1j * k, k * k
    # Lift (up) and moment (nose up, about the elastic axis), per ρU²b and ρU²b², b = 1, U = 1, ω = k, h down.
    # L = π[ḧ + α̇ − aα̈] + 2πC[ḣ + α + (½−a)α̇];  M = π[aḧ − (½−a)α̇ − (1/8 + a²)α̈] + 2π(a+½)C[ḣ + α + (½−a)α̇]
    w_h, w_a = ik, 1.0 + (0.5 - a) * ik  # downwash per unit h/b and α
    L_h = np.pi * (-k2) + 2 * np.pi * C * w_h
    L_a = np.pi * (ik + a * k2) + 2 * np.pi * C * w_a
    M_h = np.pi * a * (-k2) + 2 * np.pi * (a + 0.5) * C * w_h
    M_a = np.pi * (-(0.5 - a) * ik + (1 / 8 + a * a) * k2) + 2 * np.pi * (a + 0.5) * C * w_a
    # C_l = L/(ρU²b) (since ½ρU²c = ρU²b) and C_m = M/(2ρU²b²); f̄ = [−C_l, 2C_m]
    return np.array([[-L_h, -L_a], [M_h, M_a]])


def theodorsen_estimate(section: TypicalSection, mach: float, k_range=(0.02, 2.0), nk: int = 400) -> dict:
    """Lowest-speed flutter crossing of the k-method: dict(vf, omega_ratio, k, plunge_ratio), or a ValueError."""
    M, K = section.mass, section.stiffness
    ks = np.geomspace(k_range[1], k_range[0], nk)  # descending k = ascending speed
    prev = None
    best = None
    for k in ks:
        A = k * k * section.mu * M + theodorsen_matrix(k, section.a, mach) / np.pi
        lam, vec = np.linalg.eig(np.linalg.solve(K, A))
        order = np.argsort(lam.real)
        lam, vec = lam[order], vec[:, order]
        g = lam.imag / lam.real
        if prev is not None:
            for j in range(2):
                if lam.real[j] > 0 and prev[0][j] > 0 and np.sign(g[j]) != np.sign(prev[1][j]) and prev[1][j] != 0:
                    t = prev[1][j] / (prev[1][j] - g[j])
                    kf = prev[2] + t * (k - prev[2])
                    vf = 1.0 / np.sqrt(prev[0][j] + t * (lam.real[j] - prev[0][j]))
                    ratio = vec[0, j] / vec[1, j]
                    if best is None or vf < best["vf"]:
                        best = dict(vf=float(vf), k=float(kf), omega_ratio=float(kf * vf * np.sqrt(section.mu)),
                                    plunge_ratio=complex(ratio), method="theodorsen k-method (Prandtl–Glauert)")
        prev = (lam.real, g, k)
    if best is None:
        raise ValueError(f"{section.name}: the linear estimate found no flutter crossing for k in {k_range}; "
                         "give vf and omega_ratio (CLI: --vf, --omega-ratio)")
    return best
