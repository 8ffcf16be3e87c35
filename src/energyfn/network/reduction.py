"""Network: Y-bus, fault variants and Kron reduction (paper eqs. 1-3 and 11). NumPy/SciPy only.

Buses are ordered as in the MATPOWER file. The retained ("alpha") buses are the GFL buses in
file order, then the GFM buses, then the slack bus, so the reduced matrix partitions as in
eq. (3): ``[[Y_L, Y_LM, Y_Lg], [Y_ML, Y_M, Y_Mg], [Y_gL, Y_gM, Y_g]]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

from ..data.case import Case, TripError
from ..errors import NetworkError
from ..data.faults import BusFault, Fault, LineOutage, SlackVoltageSag


@dataclass(frozen=True)
class FullNetwork:
    """The full bus admittance matrix (loads and shunts included) on the case's S_base."""

    Y: sp.csc_matrix            # complex, n_bus x n_bus
    bus: np.ndarray             # bus numbers, row order of Y
    alpha: np.ndarray           # indices of retained buses: GFL..., GFM..., slack
    grounded: np.ndarray        # indices of buses held at zero voltage (bolted faults)
    n: int
    m: int

    @property
    def beta(self) -> np.ndarray:
        drop = set(self.alpha.tolist()) | set(self.grounded.tolist())
        return np.array([i for i in range(self.Y.shape[0]) if i not in drop], dtype=int)


@dataclass(frozen=True)
class ReducedNetwork:
    """Kron-reduced network and the derived matrices of eq. (11) (all complex)."""

    Y_new: np.ndarray           # (n+m+1) square
    n: int
    m: int
    Z: np.ndarray               # Y_L^{-1}                       n x n
    K_LM: np.ndarray            # Y_L^{-1} Y_LM                  n x m
    K_Lg: np.ndarray            # Y_L^{-1} Y_Lg                  n
    K_ML: np.ndarray            # Y_ML Y_L^{-1}                  m x n
    Y_Mt: np.ndarray            # Y_M - Y_ML Y_L^{-1} Y_LM       m x m
    Y_Mgt: np.ndarray           # Y_Mg - Y_ML Y_L^{-1} Y_Lg      m

    def blocks(self) -> dict[str, np.ndarray]:
        n, m = self.n, self.m
        Y = self.Y_new
        L, M, g = slice(0, n), slice(n, n + m), n + m
        return {"Y_L": Y[L, L], "Y_LM": Y[L, M], "Y_Lg": Y[L, g], "Y_ML": Y[M, L],
                "Y_M": Y[M, M], "Y_Mg": Y[M, g], "Y_gL": Y[g, L], "Y_gM": Y[g, M], "Y_g": Y[g, g]}

    def vector(self) -> np.ndarray:
        """Flattened real vector in the layout expected by :mod:`energyfn.model`."""
        return pack_network(self.Z, self.K_LM, self.K_Lg, self.K_ML, self.Y_Mt, self.Y_Mgt)


def network_shapes(n: int, m: int) -> tuple[tuple[str, int, int], ...]:
    """Name and shape of each block of the flattened network vector, in order (each stored
    real part then imaginary part, column-major)."""
    return (("Z", n, n), ("K_LM", n, m), ("K_Lg", n, 1), ("K_ML", m, n), ("Y_Mt", m, m),
            ("Y_Mgt", m, 1))


def network_vector_size(n: int, m: int) -> int:
    return 2 * sum(r * c for _, r, c in network_shapes(n, m))


def unpack_network_vector(v: np.ndarray, n: int, m: int) -> dict[str, np.ndarray]:
    """The complex blocks of a flattened network vector (inverse of :func:`pack_network`)."""
    out, k = {}, 0
    for name, r, c in network_shapes(n, m):
        re = v[k:k + r * c].reshape((r, c), order="F")
        im = v[k + r * c:k + 2 * r * c].reshape((r, c), order="F")
        out[name] = re + 1j * im
        k += 2 * r * c
    return out


def pack_network(Z, K_LM, K_Lg, K_ML, Y_Mt, Y_Mgt) -> np.ndarray:
    parts = []
    for A in (Z, K_LM, K_Lg, K_ML, Y_Mt, Y_Mgt):
        A = np.asarray(A, dtype=complex)
        parts.append(A.real.flatten(order="F"))
        parts.append(A.imag.flatten(order="F"))
    return np.concatenate(parts) if parts else np.zeros(0)


# --------------------------------------------------------------------------------------
def build_ybus(case: Case, fault: Fault | None = None, *, loads: bool = True) -> FullNetwork:
    """Y-bus of the case with constant-impedance loads, optionally with a fault applied.

    Branch model as MATPOWER: series y_s, total charging b split b/2 at both ends, off-
    nominal tap and phase shift on the from side. Loads y = (P_d - jQ_d)/S_base at |V| = 1.
    """
    net = case.network
    nb = net.n_bus
    idx = {int(b): k for k, b in enumerate(net.bus)}
    scale = net.base_mva / case.base.S_base      # impedance data are on baseMVA
    on = net.in_service()
    grounded: list[int] = []
    extra_shunt = np.zeros(nb, dtype=complex)

    if isinstance(fault, LineOutage):
        try:
            match = net.trip_mask(fault.from_bus, fault.to_bus, fault.circuit)
        except TripError as exc:
            raise NetworkError(f"line outage: {exc}") from None
        on = on & ~match
    elif isinstance(fault, BusFault):
        if fault.bus not in idx:
            raise NetworkError(f"bus fault: unknown bus {fault.bus}")
        k = idx[fault.bus]
        if fault.z_f == 0:
            grounded.append(k)
        else:
            extra_shunt[k] += 1.0 / complex(fault.z_f)

    f = np.array([idx[int(b)] for b in net.f_bus[on]], dtype=int)
    t = np.array([idx[int(b)] for b in net.t_bus[on]], dtype=int)
    ys = 1.0 / (net.r[on] + 1j * net.x[on])
    bc = net.b[on]
    tap = np.where(net.tap[on] == 0, 1.0, net.tap[on]) * np.exp(1j * np.deg2rad(net.shift_deg[on]))
    Ytt = ys + 1j * bc / 2
    Yff = Ytt / (tap * np.conj(tap))
    if net.sh_f is not None:        # PSS/E branch shunts, on the bus side of the tap
        Yff = Yff + net.sh_f[on]
        Ytt = Ytt + net.sh_t[on]
    Yft = -ys / np.conj(tap)
    Ytf = -ys / tap
    rows = np.concatenate([f, f, t, t])
    cols = np.concatenate([f, t, f, t])
    vals = np.concatenate([Yff, Yft, Ytf, Ytt]) * scale
    Y = sp.coo_matrix((vals, (rows, cols)), shape=(nb, nb)).tocsc()
    # loads: constant impedance at |V| = 1, or at the power-flow magnitudes (load_Vm)
    vm2 = 1.0 if net.load_Vm is None else net.load_Vm ** 2
    shunt = (net.Gs + 1j * net.Bs) / case.base.S_base
    if loads:
        shunt = shunt + (net.Pd - 1j * net.Qd) / case.base.S_base / vm2
    Y = (Y + sp.diags(shunt + extra_shunt)).tocsc()
    g_index = idx[case.slack.bus]
    if not case.slack.infinite:
        # no infinite bus (docs/method.md C19): the model's source node g is a virtual,
        # unconnected node, so K_Lg = Y_Mg~ = 0 and U_g acts nowhere
        Y = sp.block_diag([Y, sp.identity(1, dtype=complex)], format="csc")
        g_index = nb
    alpha = np.array([idx[g.bus] for g in case.gfl] + [idx[g.bus] for g in case.gfm]
                     + [g_index], dtype=int)
    gr = np.array(grounded, dtype=int)
    if gr.size and np.isin(gr, alpha).any():
        which = int(net.bus[gr[0]])
        raise NetworkError(f"bolted fault (z_f = 0) at bus {which}, which holds an inverter or "
                           f"the slack: give a non-zero z_f, or use a slack-voltage fault")
    buses = net.bus.copy() if case.slack.infinite else np.append(net.bus, -1)
    full = FullNetwork(Y=Y, bus=buses, alpha=alpha, grounded=gr, n=case.n, m=case.m)
    _check_islands(full, on, f, t, case)
    return full


def _check_islands(full: FullNetwork, on, f, t, case: Case) -> None:
    nb = full.Y.shape[0]
    A = sp.coo_matrix((np.ones(f.size), (f, t)), shape=(nb, nb))
    ncomp, labels = csgraph.connected_components(A, directed=False)
    sources = set(full.alpha.tolist()) | set(full.grounded.tolist())
    slack = int(full.alpha[-1])
    if not case.slack.infinite:
        _check_one_grid(full, labels, slack, case)
        return
    for c in range(ncomp):
        members = np.flatnonzero(labels == c)
        buses = [int(full.bus[i]) for i in members]
        if not sources.intersection(members.tolist()):
            raise NetworkError(f"{case.network.source}: island without source (no inverter, "
                               f"slack or fault) at buses {_buses(buses)}: Y_beta would be singular")
        if slack not in members and not set(full.grounded.tolist()).intersection(members):
            devs = [d.name for d in (*case.gfl, *case.gfm) if d.bus in buses]
            raise NetworkError(f"{case.network.source}: buses {_buses(buses)} (with "
                               f"{', '.join(devs)}) "
                               f"form an island cut off from the infinite bus at bus "
                               f"{int(full.bus[slack])} (a radial branch tripped?)")


def _buses(buses, most: int = 12) -> str:
    """Bus numbers for a message: '8, 9, 10', the first ``most`` and a count past them."""
    more = f" and {len(buses) - most} more" if len(buses) > most else ""
    return ", ".join(str(b) for b in buses[:most]) + more


def _check_one_grid(full: FullNetwork, labels, virtual: int, case: Case) -> None:
    """Without an infinite bus every bus must stay in one grid with the machines: a part cut
    off would be a second, unsynchronised grid (not modelled)."""
    parts = {int(labels[i]) for i in range(labels.size) if i != virtual}
    if len(parts) > 1:
        # the rest of the grid is its largest part (the first device's may be the island)
        sizes = {q: int(np.sum(labels == q)) for q in parts}
        main = max(sorted(parts), key=sizes.get)
        cut = [int(full.bus[i]) for i in range(labels.size)
               if i != virtual and labels[i] != main]
        raise NetworkError(f"{case.network.source}: buses {_buses(cut)}"
                           f" are cut off from the rest of the grid (a radial branch tripped?); "
                           f"with no infinite bus an island is a second grid, not modelled")


def kron_reduce(full: FullNetwork) -> np.ndarray:
    """Y_new = Y_aa - Y_ab Y_bb^{-1} Y_ba (eq. 2), grounded buses eliminated at zero voltage."""
    a, b = full.alpha, full.beta
    Y = full.Y
    Yaa = Y[a][:, a].toarray()
    if b.size == 0:
        return Yaa
    Yab = Y[a][:, b].toarray()
    Yba = Y[b][:, a].toarray()
    Ybb = Y[b][:, b].tocsc()
    try:
        lu = spla.splu(Ybb)
        X = lu.solve(Yba)
    except RuntimeError as exc:
        raise NetworkError(f"Y_beta is singular ({exc}): check for an island without source "
                           f"or a zero-impedance loop") from None
    if not np.all(np.isfinite(X)):
        raise NetworkError("Y_beta is singular: the Kron reduction produced non-finite values")
    return Yaa - Yab @ X


def derived_matrices(Y_new: np.ndarray, n: int, m: int) -> ReducedNetwork:
    """The matrices of eq. (11) from the partitioned reduced admittance."""
    L, M, g = slice(0, n), slice(n, n + m), n + m
    Y_L, Y_LM, Y_Lg = Y_new[L, L], Y_new[L, M], Y_new[L, g]
    Y_ML, Y_M, Y_Mg = Y_new[M, L], Y_new[M, M], Y_new[M, g]
    if n:
        cond = np.linalg.cond(Y_L)
        if not np.isfinite(cond) or cond > 1e14:
            raise NetworkError(f"Y_L (GFL block of the reduced network) is singular "
                               f"(condition number {cond:.3g})")
        Z = np.linalg.inv(Y_L)
    else:
        Z = np.zeros((0, 0), dtype=complex)
    K_LM = Z @ Y_LM
    K_Lg = Z @ Y_Lg
    K_ML = Y_ML @ Z
    Y_Mt = Y_M - K_ML @ Y_LM
    Y_Mgt = Y_Mg - K_ML @ Y_Lg
    return ReducedNetwork(Y_new=Y_new, n=n, m=m, Z=Z, K_LM=K_LM, K_Lg=K_Lg, K_ML=K_ML,
                          Y_Mt=Y_Mt, Y_Mgt=Y_Mgt)


def reduce(case: Case, fault: Fault | None = None) -> ReducedNetwork:
    """Reduced network of the case; with ``fault``, the fault-on network.

    A slack-voltage sag does not change the network (it changes U_g), so it reduces as the
    pre-fault network.
    """
    if isinstance(fault, SlackVoltageSag):
        if not case.slack.infinite:
            raise NetworkError("a slack-voltage sag needs an infinite bus; this case's slack "
                               "is a machine (use a bus fault)")
        fault = None
    full = build_ybus(case, fault)
    return derived_matrices(kron_reduce(full), case.n, case.m)


def post_fault_fault(fault: Fault | None) -> Fault | None:
    """The network change that persists after clearing: a line outage stays out, and a
    fault-and-trip leaves its tripped branch out."""
    if isinstance(fault, BusFault) and fault.trip is not None:
        return LineOutage(*fault.trip, name=f"{fault.name}:trip", circuit=fault.circuit)
    return fault if isinstance(fault, LineOutage) else None
