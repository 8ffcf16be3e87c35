"""The full-network DAE (formulation ``"network"``): every non-source bus voltage an
algebraic variable, the network equations sparse (no Kron reduction), the PLL written with its
integrator state xi (omega_L = xi + K_P u_q, xi' = K_I u_q). With ``pll="paper"`` (eq. 10)
omega_L is kept continuous at a switch (xi is re-initialised); with ``pll="pi"`` the PI
integrator state xi is continuous and omega_L jumps by K_P*du_q. Built and called by
:class:`energyfn.simulation.simulate.Simulator` (``sim`` below), whose options it uses.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy import sparse
from scipy.sparse import linalg as spla

from ..tolerances import SAME_INSTANT
from ..errors import NumericalError, ParameterError, in_words
from ..data.faults import Fault, SlackVoltageSag
from ..model import coi as coi_rule
from ..model.model import Model, lru_memo
from ..network.reduction import build_ybus, post_fault_fault
from .classify import has_slipped
from .options import EXPAND_MAX_N, RunStatus, chunks
from .scenario import Scenario
from .trajectory import finish, post_fault_loop


class NetworkDAE:
    """Full-network DAE: bus voltages algebraic, GFM/slack voltages imposed by the states.

    Differential states s = [delta_L, delta_M, xi_L, omega_M]; algebraic z = [Re u, Im u] at
    the free buses (all buses but the GFM and slack buses). The network equations are kept
    sparse (no Kron reduction): the segment's Y-bus enters as its nonzeros on a fixed
    pattern (the pre-fault Y-bus and its diagonal; a line trip zeroes entries, a fault
    changes the diagonal), so one integrator serves every network variant and IDAS's
    Jacobian has the network's sparsity. A grounded bus (bolted fault) keeps its equation
    slot with u = 0 (a mask parameter). (SX up to EXPAND_MAX_N devices, MX above.)
    """

    def __init__(self, model: Model):
        self.model = model
        full = build_ybus(model.case)
        nb = full.Y.shape[0]
        n, m = model.n, model.m
        self.nb = nb
        self.gfl_idx = full.alpha[:n]
        self.gfm_idx = full.alpha[n:n + m]
        self.sl_idx = int(full.alpha[-1])
        fixed = np.zeros(nb, bool)
        fixed[self.gfm_idx] = True
        fixed[self.sl_idx] = True
        self.free = _fill_reducing(full.Y, np.flatnonzero(~fixed))
        pos = np.full(nb, -1)
        pos[self.free] = np.arange(self.free.size)
        self.gfl_pos = pos[self.gfl_idx]
        pat = (abs(full.Y) + sparse.identity(nb, format="csc")).tocsc()
        pat.sort_indices()
        self.pattern = ca.Sparsity(nb, nb, pat.indptr.tolist(), pat.indices.tolist())
        coo = pat.tocoo()           # csc order: column-major, rows sorted
        order = np.lexsort((coo.row, coo.col))
        self._rows, self._cols = coo.row[order], coo.col[order]
        self._cache: dict = {}

    def network_params(self, fault: Fault | None) -> np.ndarray:
        """[Re Y nonzeros, Im Y nonzeros, grounded mask] of the network with ``fault``
        (built once per fault: a CCT bisection runs the same three networks every time)."""
        key = None if isinstance(fault, SlackVoltageSag) else fault
        return lru_memo(self._cache, "network_params", key, lambda: self._network_params(key),
                        16)

    def _network_params(self, fault: Fault | None) -> np.ndarray:
        full = build_ybus(self.model.case, fault)
        Y = full.Y.tocsr()
        vals = np.asarray(Y[self._rows, self._cols]).ravel()
        if not np.isclose(np.abs(vals).sum(), abs(Y).sum(), rtol=1e-12, atol=0):
            raise NumericalError(f"{in_words(fault)}: the network has a branch the pre-fault network "
                                 "has not; the full-network DAE keeps the pre-fault pattern")
        mask = np.zeros(self.nb)
        mask[full.grounded] = 1.0
        return np.concatenate([vals.real, vals.imag, mask])

    def _integrator(self, sim, K: int):
        if K in self._cache:
            return self._cache[K]
        m = self.model
        n, M, N, nb = m.n, m.m, m.N, self.nb
        nf, nz = self.free.size, self.pattern.nnz()

        # SX up to EXPAND_MAX_N devices; above, MX: a few sparse matrix-vector nodes whose
        # cost is the network's nonzeros (ACTIVSg2000 residual 0.38 ms as SX)
        X = ca.SX if N <= EXPAND_MAX_N else ca.MX
        s = X.sym("s", 2 * N)
        z = X.sym("z", 2 * nf)
        L = m.layout
        # [T, p, iref, net] with net = [the pattern's values (2 nz), the grounded mask (nb)]
        P = X.sym("P", L.n_packed(2 * nz + nb))
        T, p, iref, net = L.unpack(P)
        pp = L.split(p)
        Id, Iq = iref[L.iref("I_d")], iref[L.iref("I_q")]
        Yb_sp, src, sign = self._real_pattern()
        Yb = X(Yb_sp, ca.DM(sign) * net[src.tolist()])  # [[G, -B], [B, G]] per bus pair
        mask = net[2 * nz:]
        dL, dM, xi, wM = (s[L.state(k)] for k in ("delta_L", "delta_M", "omega_L",  # xi
                                                  "omega_M"))           # in omega_L's place
        U = pp["U_M"]
        # bus voltages w, interleaved (Re, Im) per bus: free buses from z (same layout), GFM
        # and slack from the states; currents Y u in the same layout
        k, fr, gm = np.arange(nf), self.free, self.gfm_idx
        w = ca.mtimes(_select(2 * nb, 2 * nf, np.r_[2 * fr, 2 * fr + 1], np.r_[2 * k, 2 * k + 1]),
                      z) \
            + ca.mtimes(_select(2 * nb, M, 2 * gm, np.arange(M)), U * ca.cos(dM)) \
            + ca.mtimes(_select(2 * nb, M, 2 * gm + 1, np.arange(M)), U * ca.sin(dM)) \
            + _select(2 * nb, 1, [2 * self.sl_idx], [0]) * pp["U_g"]
        iw = ca.mtimes(Yb, w)
        # the network equations at the free buses, in z's layout: Y u - (GFL current
        # I e^{j delta_L} at its bus), or u = 0 at a grounded bus
        q = self.gfl_pos
        inj = ca.mtimes(_select(2 * nf, n, 2 * q, np.arange(n)), Id * ca.cos(dL) - Iq * ca.sin(dL)) \
            + ca.mtimes(_select(2 * nf, n, 2 * q + 1, np.arange(n)),
                        Id * ca.sin(dL) + Iq * ca.cos(dL))
        mf = ca.mtimes(_select(2 * nf, nb, np.r_[2 * k, 2 * k + 1], np.r_[fr, fr]), mask)
        rows = np.empty(2 * nf, int)
        rows[0::2], rows[1::2] = 2 * fr, 2 * fr + 1
        alg = (1 - mf) * (iw[rows.tolist()] - inj) + mf * z
        u_q = ca.cos(dL) * z[(2 * q + 1).tolist()] - ca.sin(dL) * z[(2 * q).tolist()]
        P_M = U * (ca.cos(dM) * iw[(2 * gm).tolist()] + ca.sin(dM) * iw[(2 * gm + 1).tolist()])
        wL = xi + pp["KP"] * u_q
        ob = m.omega_b
        # angles from the centre of inertia with no infinite bus (C19): the network is
        # the same in any frame, only the angles' rates change
        wc = coi_rule.frequency(pp["J"], wM) if m.coi else 0
        ode = T * ca.vertcat(ob * (wL - wc), ob * (wM - wc), pp["KI"] * u_q,
                             (pp["P_M"] - P_M - pp["D"] * wM) / pp["J"])
        grid = np.linspace(0, 1, K + 1)[1:].tolist()
        F = ca.integrator(f"G{K}", "idas", {"x": s, "z": z, "p": P, "ode": ode, "alg": alg},
                          0.0, grid, {"abstol": sim.opt.atol, "reltol": sim.opt.rtol,
                                      "max_num_steps": sim.opt.max_num_steps,
                                      "linear_solver": sim.opt.linear_solver})
        alg_f = ca.Function("alg", [s, z, P], [alg])
        alg_jac = ca.Function("alg_jac", [s, z, P], [ca.jacobian(alg, z)])
        self._cache[K] = (F, alg_f, alg_jac)
        return self._cache[K]

    def _real_pattern(self):
        """The real form of the pattern, interleaved per bus: each complex nonzero G + jB at
        (r, c) becomes [[G, -B], [B, G]] at rows 2r, 2r+1 and columns 2c, 2c+1. Returns the
        sparsity, and per structural nonzero (CasADi's order) its source in [Re nz, Im nz]
        and its sign."""
        nz, r, c = self._rows.size, self._rows, self._cols
        k = np.arange(nz)
        rows = np.r_[2 * r, 2 * r, 2 * r + 1, 2 * r + 1]
        cols = np.r_[2 * c, 2 * c + 1, 2 * c, 2 * c + 1]
        src = np.r_[k, nz + k, nz + k, k]
        sign = np.r_[np.ones(nz), -np.ones(nz), np.ones(nz), np.ones(nz)]
        A = sparse.csc_matrix((np.arange(4 * nz) + 1.0, (rows, cols)),
                              shape=(2 * self.nb, 2 * self.nb))
        A.sort_indices()
        order = A.data.astype(int) - 1
        sp_ = ca.Sparsity(A.shape[0], A.shape[1], A.indptr.tolist(), A.indices.tolist())
        return sp_, src[order], sign[order]

    def _consistent_z(self, fns, s, P, z0):
        """The algebraic variables consistent with s. The network equations are linear in z:
        one sparse LU solve and at most two refinements, to a residual relative to the
        network's scale (|Y| max |u|: ACTIVSg2000's floor is ~5e-13 at |Y| ~ 3e3), else
        NumericalError."""
        _, alg_f, alg_jac = fns
        z = np.asarray(z0, float).copy()
        if z.size == 0:                     # no free bus (every bus a source)
            return z
        J = alg_jac(s, z, P).sparse().tocsc()
        lu = spla.splu(J)
        for _ in range(3):
            r = np.asarray(alg_f(s, z, P)).ravel()
            scale = 1.0 + np.abs(J.data).max() * (1.0 + np.abs(z).max())
            if np.all(np.isfinite(r)) and np.abs(r).max() <= 1e-14 * scale:
                return z
            z = z - lu.solve(r)
        r = np.asarray(alg_f(s, z, P)).ravel()
        if not (np.all(np.isfinite(r)) and np.abs(r).max() <= 1e-10 * scale):
            raise NumericalError(f"no consistent network voltages (residual "
                                 f"{np.abs(r).max():.2g})")
        return z

    def run(self, sim, sc: Scenario, t_clear, t_end, energy, with_energy):
        m, o = self.model, sim.opt
        n, N = m.n, m.N
        iref = sc.sep_pre.iref
        Ypre = self.network_params(None)
        Yfault = self.network_params(sc.fault)
        Ypost = self.network_params(post_fault_fault(sc.fault))
        nf = self.free.size
        KP = sc.p_post[m.layout.param("gfl.KP")]

        def pvec(T, p, Y):
            return m.layout.pack(T, p, iref, Y)

        fns_fault = self._integrator(sim, o.fault_points)
        # initial state: omega_L = 0 at the SEP so xi = -K_P u_q = 0 (u_q = 0)
        x = sc.sep_pre.x
        s = np.array(x, dtype=float)        # xi = omega_L = 0 at the SEP
        wl = m.layout.state("omega_L")      # xi's place in the DAE's states
        z = self._consistent_z(fns_fault, s, pvec(1.0, sc.p_post, Ypre), np.zeros(2 * nf))

        def u_q(sr, zr):
            return _u_q(self, sr, zr)

        def to_x(sr, zr):
            """The model's state x = [delta, omega_L = xi + K_P u_q, omega_M] of DAE states."""
            KPc = KP if sr.ndim == 1 else KP[:, None]
            out = np.array(sr, dtype=float)
            out[wl] = sr[wl] + KPc * u_q(sr, zr)
            return out.T

        def switch(s, z_old, P_new, fns):
            """At a switch: new consistent z; for the paper's PLL keep omega_L continuous."""
            w_before = s[wl] + KP * u_q(s, z_old)
            z_new = self._consistent_z(fns, s, P_new, z_old)
            if sim.pll == "paper" and n:
                s = s.copy()
                s[wl] = w_before - KP * u_q(s, z_new)
            return s, z_new

        ts, xs = [np.array([0.0])], [x[None, :]]
        status, msg, slipped, settled = RunStatus.success, "", False, False
        i_clear = 0
        x_minus = None
        try:
            if t_clear > 0:
                # the fault-on segment as the reduced ODE's: in chunks that stop once an
                # angle has slipped (one call for a fault shorter than a chunk)
                Pf = pvec(1.0, sc.p_fault, Yfault)
                s, z = switch(s, z, Pf, fns_fault)
                t0 = 0.0
                for T in ([t_clear] if t_clear <= o.chunk else chunks(t_clear, o)):
                    Pf = pvec(T, sc.p_fault, Yfault)
                    S, Z = _dae_call(fns_fault[0], s, z, Pf)
                    ts.append(t0 + np.linspace(0, T, o.fault_points + 1)[1:])
                    xs.append(to_x(S, Z))
                    s, z, t0 = S[:, -1], Z[:, -1], t0 + T
                    if o.stop_on_slip and t0 < t_clear - SAME_INSTANT and \
                            has_slipped(xs[-1], sc.sep_post, N, o):
                        return finish(sim, sc, np.concatenate(ts), np.vstack(xs), t_clear,
                                       sum(a.size for a in ts) - 1, status, "an angle slipped "
                                       "by more than the slip angle during the fault, before "
                                       f"t_c = {t_clear:g} s", True, energy, with_energy,
                                       "network")
            i_clear = sum(a.size for a in ts) - 1
            st = {"s": s, "z": z, "first": True}

            def step(T):
                K = o.points_per_chunk
                fns = self._integrator(sim, K)
                Pp = pvec(T, sc.p_post, Ypost)
                if st["first"]:
                    st["s"], st["z"] = switch(st["s"], st["z"], Pp, fns)
                    # the sample at t_c is the post-switch state (for the PI-form PLL omega_L
                    # jumps there; the pre-switch state is kept in extra["x_clear_minus"])
                    st["x_minus"] = xs[-1][-1].copy()
                    xs[-1] = xs[-1].copy()
                    xs[-1][-1] = to_x(st["s"], st["z"])
                    st["first"] = False
                S, Z = _dae_call(fns[0], st["s"], st["z"], Pp)
                st["s"], st["z"] = S[:, -1], Z[:, -1]
                return (np.linspace(0, T, K + 1)[1:],
                        to_x(S, Z))

            slipped, settled = post_fault_loop(step, ts, xs, t_clear, t_end, o, sc.sep_post, N)
            x_minus = st.get("x_minus")
        except NumericalError as exc:
            status, msg = RunStatus.failed, str(exc)
        t = np.concatenate(ts)
        X = np.vstack(xs)
        return finish(sim, sc, t, X, t_clear, i_clear, status, msg, slipped, energy,
                       with_energy, "network", extra={"x_clear_minus": x_minus if t_clear > 0
                                                      and status == RunStatus.success else None},
                       settled_early=settled, t_end=t_end)


def dae_segment(dae: NetworkDAE, sim, sc: Scenario, phase: str, x0,
                 T: float, K: int):
    """Simulator.segment in the network formulation (the paper's PLL only: the model
    state x carries omega_L, the DAE xi = omega_L - K_P u_q)."""
    if sim.pll != "paper":
        raise ParameterError("Simulator.segment starts from the model state x: the paper's "
                             "PLL (10) only")
    m = dae.model
    fault = sc.fault if phase == "fault" else post_fault_fault(sc.fault)
    p = sc.p_fault if phase == "fault" else sc.p_post
    fns = dae._integrator(sim, K)
    P = m.layout.pack(T, p, sc.sep_pre.iref, dae.network_params(fault))
    s = np.array(x0, dtype=float)
    z = dae._consistent_z(fns, s, P, np.zeros(2 * dae.free.size))  # z needs delta only
    KP = p[m.layout.param("gfl.KP")]
    wl = m.layout.state("omega_L")          # xi = omega_L - K_P u_q in the DAE's states
    s[wl] -= KP * _u_q(dae, s, z)
    S, Z = _dae_call(fns[0], s, z, P)
    X = np.array(S, dtype=float)
    X[wl] = S[wl] + KP[:, None] * _u_q(dae, S, Z)
    X = X.T
    return np.linspace(0, T, K + 1)[1:], X


def _u_q(dae: NetworkDAE, sr, zr):
    """u_q of every GFL from DAE states (columns of sr, zr: many samples at once)."""
    n, q = dae.model.n, dae.gfl_pos
    return np.cos(sr[:n]) * zr[2 * q + 1] - np.sin(sr[:n]) * zr[2 * q]


def _dae_call(F, s, z, P) -> tuple[np.ndarray, np.ndarray]:
    """One call of a network-DAE integrator: the differential and algebraic outputs, or
    NumericalError (IDAS failed, or returned non-finite values)."""
    try:
        r = F(x0=s, z0=z, p=P)
    except RuntimeError as exc:
        raise NumericalError(f"IDAS failed: {str(exc).splitlines()[-1]}") from None
    S, Z = np.asarray(r["xf"]), np.asarray(r["zf"])
    if not (np.all(np.isfinite(S)) and np.all(np.isfinite(Z))):
        raise NumericalError("IDAS returned non-finite states")
    return S, Z


def _select(rows: int, cols: int, r, c) -> ca.DM:
    """A sparse 0/1 matrix with ones at (r[k], c[k])."""
    r, c = np.asarray(r, int), np.asarray(c, int)
    return ca.DM(ca.Sparsity.triplet(rows, cols, r.tolist(), c.tolist()), np.ones(r.size))


def _fill_reducing(Y, buses: np.ndarray) -> np.ndarray:
    """``buses`` in a fill-reducing order of the network graph among them (SuperLU's
    minimum degree on the pattern of Y + Y'; structure only, so deterministic). IDAS's
    sparse LU keeps the order it is given: on ACTIVSg2000 the DAE Jacobian's LU fill is
    5.9e6 in file order and 1.1e5 in this one."""
    G = abs(Y[buses][:, buses])
    G = (G + G.T).tocsc()
    G.data[:] = 1.0
    G = (G + sparse.identity(buses.size, format="csc") * (buses.size + 1.0)).tocsc()
    return buses[np.argsort(spla.splu(G, permc_spec="MMD_AT_PLUS_A").perm_c)]
