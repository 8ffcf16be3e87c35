"""Optimisation benchmark: IPOPT (exact sensitivities) vs the baseline a user would pick,
scipy's SLSQP on the same objective and constraint with finite-difference gradients of the
recomputed mu (new SEP, UEP and fault-on trajectory per evaluation), and vs a brute-force
grid reaching the same objective within 1 %, in the same run. Problem: minimise D1 + D2
subject to mu >= 0.4 for the U_g sag cleared at 0.07 s (an interior optimum on a curve).
Run: python benchmarks/bench_optimize.py"""

from __future__ import annotations

import time

import numpy as np

import energyfn
from energyfn.design.optimize import optimize

MU_MIN, TC = 0.4, 0.07


def mu_nested(model, D1, D2):
    """mu from scratch for one point (new SEP, new closest UEP, fault-on integration): the
    mu that optimize() constrains (criterion "uep", energy alone)."""
    m = model.with_params({"gfm.D": [D1, D2]})          # same CasADi model, new parameters
    ce = energyfn.critical_energy(m, energyfn.find_sep(m), boundary=False)
    return energyfn.assess(m, "ug_sag", TC, criterion="uep", confirm_mode="never",
                           critical=ce).mu


def main():
    model = energyfn.build_model(energyfn.load_case("ieee14_mixed", "case1"))
    lo, hi = 0.5, 20.0
    t0 = time.perf_counter()
    r = optimize(model, "min-damping", vary=["gfm.D"], bounds={"gfm.D": (lo, hi)},
                 faults=["ug_sag"], t_clear=TC, mu_min=MU_MIN, verify=False)
    t_opt = time.perf_counter() - t0
    target = r.objective * 1.01
    t_slsqp, sl, sl_evals = slsqp(model, lo, hi)
    t0 = time.perf_counter()
    evals, best, N = 0, np.inf, 4
    cache = {}
    while best > target and N <= 257:
        grid = np.linspace(lo, hi, N)
        for D1 in grid:
            for D2 in grid:
                if D1 + D2 >= best:
                    continue
                key = (round(D1, 12), round(D2, 12))
                if key not in cache:
                    cache[key] = mu_nested(model, D1, D2)
                    evals += 1
                if cache[key] >= MU_MIN:
                    best = min(best, D1 + D2)
        N = 2 * N - 1
    t_grid = time.perf_counter() - t0
    print(f"{'method':34s} {'time s':>9s} {'objective':>10s} {'evaluations':>12s}")
    print(f"{'IPOPT, exact sensitivities':34s} {t_opt:9.2f} {r.objective:10.4f} "
          f"{r.iterations:12d}  (iterations; D = {r.params['gfm1.D']:.3f}, {r.params['gfm2.D']:.3f})")
    print(f"{'scipy SLSQP, finite differences':34s} {t_slsqp:9.2f} {sl.fun:10.4f} "
          f"{sl_evals:12d}  (mu evaluations; D = {sl.x[0]:.3f}, {sl.x[1]:.3f}; {sl.message})")
    print(f"{'brute-force grid (refined)':34s} {t_grid:9.2f} {best:10.4f} {evals:12d}  "
          f"(last grid {(N + 1) // 2}x{(N + 1) // 2}, within 1 %: {best <= target})")
    print(f"speed-up vs SLSQP: {t_slsqp / t_opt:.2f}x; vs grid: {t_grid / t_opt:.1f}x")


def slsqp(model, lo, hi):
    """SLSQP from the nominal damping, mu by full recomputation, gradients by scipy's
    forward differences (the same start and bounds as the IPOPT run)."""
    from scipy.optimize import minimize

    count = {"n": 0}
    memo = {}

    def mu(D):
        key = tuple(np.round(D, 14))
        if key not in memo:
            count["n"] += 1
            memo[key] = mu_nested(model, *D)
        return memo[key]

    x0 = np.array(model.params()[model.param_index("gfm.D")])
    t0 = time.perf_counter()
    res = minimize(lambda D: float(np.sum(D)), x0, jac=lambda D: np.ones(2), method="SLSQP",
                   bounds=[(lo, hi)] * 2,
                   constraints=[{"type": "ineq", "fun": lambda D: mu(D) - MU_MIN}],
                   options={"ftol": 1e-8, "maxiter": 100})
    return time.perf_counter() - t0, res, count["n"]


if __name__ == "__main__":
    main()
