"""The damping of a machine's damper windings, for the classical model (docs/method.md C24).

A classical machine (E' constant behind x'_d) has no damper circuits; the detailed models
of the PSS/E data (GENROU, GENSAL, GENTPF, GENTPJ) do, and at small speed deviations their
asynchronous power is a damping power P_D = D_d Δω (Machowski, Bialek & Bumby, *Power
System Dynamics: Stability and Control*, 2nd ed., section 5.2), with, in terms of the
open-circuit subtransient time constants of the data and the Thevenin source (V_s, x_s)
seen from the terminal,

    D_d = V_s² [ (x'_d − x''_d)/(x'_d + x_s)² T''_d0 sin²δ + (x'_q − x''_q)/(x'_q + x_s)² T''_q0 cos²δ ]

(p.u. power per electrical rad/s; δ the q axis against the Thevenin source). Written with
the short-circuit constants it reads (x'/x'') T'' where x_s = 0, since T''_d = T''_d0
x''_d/x'_d there; with x_s, T''_d = T''_d0 (x''_d + x_s)/(x'_d + x_s) gives the form above
(docs/method.md C24; tested against a linearised subtransient machine). In the model's
units (2H dω̄/dt = P_m − P_e − D ω̄, ω̄ the per-unit speed deviation, Δω = ω_b ω̄):
D = ω_b D_d.
"""

from __future__ import annotations

import math

import numpy as np


def damper_coefficient(V_s: float, x_s: float, delta: float, xd_p: float, xd_pp: float,
                       Td0pp: float, xq_p: float, xq_pp: float, Tq0pp: float) -> float:
    """D_d of the module text: p.u. power per electrical rad/s, every reactance and V_s in
    p.u. of one base, the time constants in s, δ in rad."""
    d = (xd_p - xd_pp) / (xd_p + x_s) ** 2 * Td0pp * math.sin(delta) ** 2
    q = (xq_p - xq_pp) / (xq_p + x_s) ** 2 * Tq0pp * math.cos(delta) ** 2
    return V_s * V_s * (d + q)


def thevenin(case, terminals: list[int], own_y: list[complex]) -> np.ndarray:
    """Z_th seen from each terminal bus, its own machine removed: the Y-bus of ``case``
    (machines' internal nodes, loads as impedances) with every voltage source grounded (the
    infinite bus, every machine's internal node, every GFM inverter's bus), less the own
    machine's branch admittance ``own_y[k]`` (1/(j x'_d), system base) at its terminal."""
    import scipy.sparse.linalg as spla

    from .reduction import build_ybus

    net = case.network
    idx = {int(b): k for k, b in enumerate(net.bus)}
    Y = build_ybus(case, loads=True).Y[:net.n_bus, :net.n_bus].tocsc()
    src = {idx[g.bus] for g in case.gfm}
    if case.slack.infinite:
        src.add(idx[case.slack.bus])
    keep = np.array([k for k in range(net.n_bus) if k not in src], dtype=int)
    pos = {int(k): j for j, k in enumerate(keep)}
    import warnings

    from ..errors import NetworkError

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            lu = spla.splu(Y[keep][:, keep].tocsc())
        except (RuntimeError, Warning):
            raise NetworkError("no Thevenin impedance for the damper damping (docs/method.md "
                               "C24): part of the network has neither a source nor a shunt; "
                               "use --damping data or D=value") from None
    out = np.empty(len(terminals), dtype=complex)
    for j, (tb, y) in enumerate(zip(terminals, own_y)):
        e = np.zeros(keep.size, dtype=complex)
        e[pos[idx[tb]]] = 1.0
        z = lu.solve(e)[pos[idx[tb]]]
        out[j] = z / (1.0 - y * z)        # Sherman-Morrison: the own branch taken out
    return out
