"""Simulation benchmark, one table, one run: a 30 s post-fault simulation, a simulation-CCT
bisection and the energy CCT on the 14-bus case, each beside a scipy solve_ivp (LSODA, NumPy
right-hand side) baseline of the same model. Run: python benchmarks/bench_simulate.py"""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

import energyfn
from energyfn.verdict.cct import cct_energy, cct_simulation
from energyfn.analysis.critical import critical_energy
from energyfn.analysis.energy import energy_function
from energyfn.network.reduction import reduce
from energyfn.model.reference import numpy_rhs
from energyfn.simulation.classify import classify
from energyfn.simulation.options import SimOptions
from energyfn.simulation.scenario import scenario
from energyfn.simulation.simulate import Simulator

RTOL, ATOL = 1e-8, 1e-10


def best(fn, repeat=3):
    b, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        b = min(b, time.perf_counter() - t0)
    return b, out


class ScipyBaseline:
    """The same scenario integrated with solve_ivp(LSODA) on the NumPy right-hand side."""

    def __init__(self, model, sc):
        self.model, self.sc = model, sc
        ob = model.omega_b
        iref = sc.sep_pre.iref
        self.f_fault = numpy_rhs(reduce(model.case, sc.fault), sc.p_fault, iref, ob)
        self.f_post = numpy_rhs(reduce(model.case), sc.p_post, iref, ob)

    def run(self, tc, t_end=30.0, stop_on_slip=True, t_eval=None):
        x = solve_ivp(self.f_fault, (0, tc), self.sc.sep_pre.x, method="LSODA", rtol=RTOL,
                      atol=ATOL).y[:, -1]
        N = self.model.N
        ds = self.sc.sep_post.delta

        def slip(t, y):
            return np.pi - np.max(np.abs(y[:N] - ds))
        slip.terminal = stop_on_slip
        r = solve_ivp(self.f_post, (tc, t_end), x, method="LSODA", rtol=RTOL, atol=ATOL,
                      events=slip, t_eval=np.linspace(tc, t_end, 3001) if t_eval is None else t_eval)
        return r, bool(r.t_events[0].size)

    def stable(self, tc):
        r, slipped = self.run(tc)
        out = classify(self.model, self.sc.sep_post, r.t, r.y.T, "success", slipped, SimOptions())
        return out.value == "returned_to_sep"

    def cct(self, tol=1e-3):
        lo, hi = 0.0, 0.05
        while self.stable(hi):
            lo, hi = hi, 2 * hi
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.stable(mid) else (lo, mid)
        return lo

    def cct_energy(self, E, V_cr):
        f = self.f_fault

        def hit(t, y):
            return E.V(y) - V_cr
        hit.terminal = True
        r = solve_ivp(f, (0, 5.0), self.sc.sep_pre.x, method="LSODA", rtol=RTOL, atol=ATOL,
                      events=hit)
        return float(r.t_events[0][0])


def main():
    model = energyfn.build_model(energyfn.load_case("ieee14_mixed", "case1"))
    sep = energyfn.find_sep(model)
    fault = model.case.faults["ug_sag"]
    sc = scenario(model, fault, sep)
    E = energy_function(model, sep)
    V_cr = critical_energy(model, sep, energy=E).value
    # full 30 s post-fault runs: no early stop, same tolerances for both
    sim_full = Simulator(model, options=SimOptions(rtol=RTOL, atol=ATOL, stop_on_settle=False))
    base = ScipyBaseline(model, sc)
    t_idas, tr = best(lambda: sim_full.run(sc, 0.07, 30.0, with_energy=False))
    t_lsoda, _ = best(lambda: base.run(0.07, 30.0))
    post = tr.t >= 0.07
    r, _ = base.run(0.07, 30.0, t_eval=tr.t[post])
    dev = np.max(np.abs(tr.x[post] - r.y.T))
    sim = Simulator(model, options=SimOptions(rtol=RTOL, atol=ATOL))
    t_cct, (c_idas, nsim, _) = best(lambda: cct_simulation(sim, sc), repeat=1)
    t_cct_b, c_lsoda = best(lambda: base.cct(), repeat=1)
    t_en, c_en = best(lambda: cct_energy(sim, sc, E, V_cr))
    t_en_b, c_en_b = best(lambda: base.cct_energy(E, V_cr), repeat=1)

    def whole_energy_cct():
        """What a user waits for: V_cr of the fault (cold) + first exit + confirmation."""
        from energyfn.verdict.cct import critical_clearing_time

        m2 = energyfn.build_model(energyfn.load_case("ieee14_mixed", "case1"))
        return critical_clearing_time(m2, "ug_sag", "energy")

    t_all, r_all = best(whole_energy_cct, repeat=1)
    t_all_w, _ = best(lambda: critical_clearing_time_warm(model), repeat=3)
    rows = [
        ("30 s post-fault simulation (t_c = 0.07)", t_idas, t_lsoda, f"max |x_idas - x_lsoda| = {dev:.1e}"),
        ("simulation CCT (search to 1 ms)", t_cct, t_cct_b,
         f"CCT {c_idas:.4f} vs {c_lsoda:.4f} s, {nsim} runs"),
        ("energy CCT (V(x_fault(t)) = V_cr) alone", t_en, t_en_b, f"{c_en:.5f} vs {c_en_b:.5f} s"),
    ]
    print(f"{'task':42s} {'energyfn s':>11s} {'LSODA s':>9s} {'speed-up':>9s}  note")
    for lab, a, b, note in rows:
        print(f"{lab:42s} {a:11.4f} {b:9.4f} {b / a:8.1f}x  {note}")
    print(f"energy CCT alone vs simulation CCT (energyfn): {t_cct / t_en:.0f}x faster; "
          f"simulation vs LSODA target >= 10x")
    print(f"whole energy CCT of the default verdict (new model, V_cr of the fault, first exit, "
          f"confirmation): first call {t_all:.3f} s, warm {t_all_w:.3f} s, energy CCT "
          f"{r_all.cct_energy:.4f} s, confirmed {r_all.cct_confirmed:.4f} s; against the "
          f"simulation CCT ({t_cct:.3f} s): {t_cct / t_all:.2f}x cold, {t_cct / t_all_w:.2f}x "
          f"warm")


def critical_clearing_time_warm(model):
    from energyfn.verdict.cct import critical_clearing_time

    return critical_clearing_time(model, "ug_sag", "energy")


if __name__ == "__main__":
    main()
