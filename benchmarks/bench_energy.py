"""Energy benchmark: energy build, UEP search (structured, exhaustive), dOmega NLP and the whole
V_cr on the 14-bus case; structured UEP search for n + m = 10 and 50. Prints one table."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import energyfn  # noqa: E402
from energyfn.critical import boundary_minimum, find_equilibria  # noqa: E402
from energyfn.energy import build_energy, energy_function  # noqa: E402
from synthetic import write_synthetic  # noqa: E402


def timed(fn, repeat=3):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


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
    t, ce = timed(lambda: energyfn.critical_energy(model, sep))
    rows.append(("14-bus V_cr total (from SEP)", t, f"V_cr = {ce.value:.4f} (target < 1 s)"))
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
