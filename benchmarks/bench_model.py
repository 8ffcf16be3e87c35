"""Model benchmark: build, f and Jacobian evaluation, SEP, for the 14-bus case and synthetic
grids of n + m = 10, 50, 200 inverters. Prints one table. Run: python benchmarks/bench_model.py"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent))
import energyfn  # noqa: E402
from synthetic import write_synthetic  # noqa: E402


def best(fn, repeat=5, number=1):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        ts.append((time.perf_counter() - t0) / number)
    return min(ts)


def row(label, case):
    t0 = time.perf_counter()
    model = energyfn.build_model(case)
    t_build = time.perf_counter() - t0
    sep = energyfn.find_sep(model)
    x, p, i, net = sep.x, model.p0, sep.iref, model.net0
    t_f = best(lambda: model.f(x, p, i, net), number=50)
    t_j = best(lambda: model.jac_x(x, p, i, net), number=10)
    t_sep = best(lambda: energyfn.find_sep(model), repeat=3)
    return (label, case.n, case.m, t_build, t_f, t_j, t_sep, sep.iterations)


def main():
    rows = [row("ieee14_mixed case1", energyfn.load_case("ieee14_mixed", "case1"))]
    with tempfile.TemporaryDirectory() as d:
        for N in (10, 50, 200):
            path = write_synthetic(Path(d) / f"s{N}", N)
            rows.append(row(f"synthetic N={N}", energyfn.load_case(path)))
    print(f"{'case':22s} {'n':>4s} {'m':>4s} {'build s':>9s} {'f us':>9s} {'jac_x us':>10s} "
          f"{'SEP ms':>9s} {'Newton it':>9s}")
    for lab, n, m, tb, tf, tj, ts, it in rows:
        print(f"{lab:22s} {n:4d} {m:4d} {tb:9.3f} {tf * 1e6:9.1f} {tj * 1e6:10.1f} "
              f"{ts * 1e3:9.2f} {it:9d}")
    print("targets: 14-bus build < 0.5 s, SEP < 5 ms; n+m = 200 build < 10 s")


if __name__ == "__main__":
    main()
