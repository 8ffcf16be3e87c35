"""Synthetic cases for benchmarks: a meshed grid of N inverter buses plus a slack, written as a
MATPOWER file and a TOML case (half GFL, half GFM), so the whole pipeline is exercised."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_synthetic(dirpath: Path, n_inv: int, seed: int = 0, gfl_share: float = 0.5) -> Path:
    rng = np.random.default_rng(seed)
    nb = n_inv + 1
    lines = ["function mpc = synthetic", "mpc.version = '2';", "mpc.baseMVA = 100;", "mpc.bus = ["]
    for b in range(1, nb + 1):
        typ = 3 if b == 1 else 1
        pd, qd = (0.0, 0.0) if b == 1 else (rng.uniform(5, 15), rng.uniform(1, 5))
        lines.append(f"\t{b}\t{typ}\t{pd:.3f}\t{qd:.3f}\t0\t0\t1\t1\t0\t0\t1\t1.1\t0.9;")
    lines += ["];", "mpc.gen = [", "\t1\t0\t0\t0\t0\t1\t100\t1\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0;",
              "];", "mpc.branch = ["]
    edges = {(b, b + 1) for b in range(1, nb)} | {(1, nb)}
    for _ in range(nb):                       # chords make it meshed
        a, c = sorted(rng.choice(np.arange(1, nb + 1), 2, replace=False))
        edges.add((int(a), int(c)))
    for a, c in sorted(edges):
        r, x = rng.uniform(0.005, 0.02), rng.uniform(0.03, 0.08)
        lines.append(f"\t{a}\t{c}\t{r:.5f}\t{x:.5f}\t0.01\t0\t0\t0\t0\t0\t1\t-360\t360;")
    lines += ["];"]
    dirpath.mkdir(parents=True, exist_ok=True)
    (dirpath / "synthetic.m").write_text("\n".join(lines) + "\n")
    n_gfl = int(round(gfl_share * n_inv))
    toml = ["[case]", f'name = "synthetic{n_inv}"', 'network = "synthetic.m"', "",
            "[slack]", "bus = 1", "U = 1.0", ""]
    buses = list(range(2, nb + 1))
    rng.shuffle(buses)
    for b in buses[:n_gfl]:
        toml += ["[[gfl]]", f"bus = {b}", "P = 0.1", "Q = 0.02", "KP = 0.2", "KI = 20.0", ""]
    for b in buses[n_gfl:]:
        toml += ["[[gfm]]", f"bus = {b}", "P = 0.1", "U = 1.02", "J = 1.0", "D = 3.0", ""]
    p = dirpath / "synthetic.toml"
    p.write_text("\n".join(toml))
    return p
