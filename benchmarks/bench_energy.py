"""Energy benchmark: energy build, UEP search (structured, exhaustive), dOmega NLP and the whole
V_cr on the 14-bus case (first call and cached); structured UEP search for n + m = 10 and
50; and on the bundled 39-bus case (9 inverters) the default search against a 20,000-start
multistart: does the default find every type-1 UEP inside Omega the multistart finds?
Prints one table."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import energyfn  # noqa: E402
from energyfn.analysis.critical import boundary_minimum, find_equilibria  # noqa: E402
from energyfn.analysis.energy import build_energy, energy_function  # noqa: E402
from synthetic import write_synthetic  # noqa: E402


def timed(fn, repeat=3):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def multistart_rows(name, starts):
    """Default UEP search vs a uniform multistart over the +-pi box around the SEP."""
    import numpy as np

    from energyfn.analysis.equilibria import search_equilibria

    m = energyfn.build_model(energyfn.load_case(name))
    s = energyfn.find_sep(m)
    E = energy_function(m, s)
    t0 = time.perf_counter()
    eqs = find_equilibria(m, s, energy=E)
    t_def = time.perf_counter() - t0
    rng = np.random.default_rng(1)
    seeds = list(s.delta + rng.uniform(-np.pi, np.pi, size=(starts, m.N)))
    t0 = time.perf_counter()
    ms = search_equilibria(m, s, seeds)
    t_ms = time.perf_counter() - t0

    def type1_in_omega(qs):
        return [q.delta for q in qs if q.type == 1 and E.lambda_min(q.delta) > 0]

    want = type1_in_omega(ms)
    have = type1_in_omega(eqs)
    from energyfn.analysis.equilibria import wrap
    missed = [d for d in want if not any(np.max(np.abs(wrap(d - h))) < 1e-6 for h in have)]
    Vs = sorted(E.V_delta(d) for d in want)
    return [(f"{name} UEP search, default", t_def,
             f"{len(eqs)} equilibria, {len(have)} type-1 in Omega"),
            (f"{name} multistart, {starts} starts", t_ms,
             f"{len(ms)} equilibria, {len(want)} type-1 in Omega (V = "
             f"{', '.join(f'{v:.2f}' for v in Vs)}); missed by default: {len(missed)}")]


def main():
    rows = []
    model = energyfn.build_model(energyfn.load_case("ieee14_mixed", "case1"))
    sep = energyfn.find_sep(model)
    t, fns = timed(lambda: build_energy(model))
    rows.append(("14-bus energy build", t, ""))
    E = energy_function(model, sep, fns)
    t, eqs = timed(lambda: find_equilibria(model, sep, energy=E))
    rows.append(("14-bus UEP search, structured", t, f"{len(eqs)} equilibria"))
    t, eqs = timed(lambda: find_equilibria(model, sep, energy=E, exhaustive=True), repeat=1)
    rows.append(("14-bus UEP search, exhaustive", t, f"{len(eqs)} equilibria"))
    t, bm = timed(lambda: boundary_minimum(model, sep, E))
    rows.append(("14-bus dOmega NLP (IPOPT)", t, f"V_b = {bm.value:.4f}, {bm.solved} solves"))
    t0 = time.perf_counter()
    ce = energyfn.critical_energy(model, sep)
    t = time.perf_counter() - t0
    rows.append(("14-bus V_cr total, first call", t, f"V_cr = {ce.value:.4f} (target < 1 s)"))
    t, ce = timed(lambda: energyfn.critical_energy(model, sep))
    rows.append(("14-bus V_cr, cached (same network, params)", t, "memo hit"))
    rows += multistart_rows("ieee39_inverters", 20000)
    with tempfile.TemporaryDirectory() as d:
        for N in (10, 50):
            m = energyfn.build_model(energyfn.load_case(write_synthetic(Path(d) / f"s{N}", N)))
            s = energyfn.find_sep(m)
            t, eqs = timed(lambda: find_equilibria(m, s), repeat=1)
            rows.append((f"synthetic N={N} UEP search, structured", t,
                         f"{len(eqs)} equilibria"))
    print(f"{'step':42s} {'time s':>9s}  note")
    for lab, t, note in rows:
        print(f"{lab:42s} {t:9.4f}  {note}")


if __name__ == "__main__":
    main()
