"""Generated Jacobian checks: an independent SymPy derivation of the model, V and V-dot,
compared with the CasADi Functions.

The SymPy side is built from the paper's **expanded scalar** formulas, term by term:
u_q (12a), i_M^d (12b), A, B (15a), a, b (15b), d_L, d_LL, d_LM (16b), D_L (19c), the
system (20) with du_q/dt by the chain rule, V (21)-(24) read as in docs/method.md C2, the
paper's V-dot (25)+(26) with Gamma in the product form (27)-(28), the neglected cross terms
of C5 in closed form, and M(delta) of (36). Only numbers are shared with the CasADi build:
the reduced network matrices of the case (eq. 11), the GFL current references of the SEP
and the SEP angles. Derivatives (df/dx, df/dp, grad V, Hessian of V, exact V-dot) are taken
symbolically and turned into NumPy evaluators with ``sympy.cse`` + ``lambdify``.

SymPy is imported here only: ``import energyfn`` stays free of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .energy import energy_function
from .equilibria import Equilibrium
from .model import Model

QUANTITIES = ("f", "df/dx", "df/dp", "V", "grad V", "hess V", "Vdot exact", "Vdot paper",
              "Vdot exact - paper", "M(delta)")
TOL = 1e-10


@dataclass(frozen=True)
class CheckRow:
    quantity: str
    points: int
    max_abs: float
    max_rel: float
    passed: bool


@dataclass(frozen=True)
class CheckReport:
    rows: list[CheckRow]
    points: int
    seconds: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.rows)

    def to_dict(self) -> dict:
        return {"passed": self.passed, "points": self.points, "tolerance_rel": TOL,
                "seconds": self.seconds,
                "rows": [{"quantity": r.quantity, "points": r.points, "max_abs": r.max_abs,
                          "max_rel": r.max_rel, "passed": r.passed} for r in self.rows]}


# --------------------------------------------------------------------------------------
# the SymPy system
# --------------------------------------------------------------------------------------
def sympy_system(model: Model, sep: Equilibrium):
    """SymPy expressions of the expanded model around ``sep``: returns (x, p, exprs)."""
    import sympy as sp

    n, m, N = model.n, model.m, model.N
    ob = sp.Float(model.omega_b, 30)
    rn = model.network
    num = lambda v: sp.Float(float(v), 17)      # noqa: E731
    R = [[num(rn.Z[i, j].real) for j in range(n)] for i in range(n)]
    X = [[num(rn.Z[i, j].imag) for j in range(n)] for i in range(n)]     # omega_g L~
    KLMr = [[num(rn.K_LM[i, j].real) for j in range(m)] for i in range(n)]
    KLMi = [[num(rn.K_LM[i, j].imag) for j in range(m)] for i in range(n)]
    KLgr = [num(rn.K_Lg[i].real) for i in range(n)]
    KLgi = [num(rn.K_Lg[i].imag) for i in range(n)]
    KMLr = [[num(rn.K_ML[i, j].real) for j in range(n)] for i in range(m)]
    KMLi = [[num(rn.K_ML[i, j].imag) for j in range(n)] for i in range(m)]
    G = [[num(rn.Y_Mt[i, j].real) for j in range(m)] for i in range(m)]
    B = [[num(rn.Y_Mt[i, j].imag) for j in range(m)] for i in range(m)]
    Gg = [num(rn.Y_Mgt[i].real) for i in range(m)]
    Bg = [num(rn.Y_Mgt[i].imag) for i in range(m)]
    Id = [num(v) for v in sep.iref[:n]]
    Iq = [num(v) for v in sep.iref[n:]]
    dsL = [num(v) for v in sep.delta[:n]]
    dsM = [num(v) for v in sep.delta[n:]]

    x = sp.symbols(f"x0:{2 * N}", real=True)
    p = sp.symbols(f"p0:{model.p0.size}", real=True)
    dL, dM = x[:n], x[n:N]
    wL, wM = x[N:N + n], x[N + n:]
    k = 0
    par = {}
    for name, cnt in (("P_L", n), ("Q_L", n), ("KP", n), ("KI", n), ("P_M", m), ("U_M", m),
                      ("J", m), ("D", m), ("U_g", 1)):
        par[name] = p[k:k + cnt]
        k += cnt
    KP, KI, PM, U, J, D = par["KP"], par["KI"], par["P_M"], par["U_M"], par["J"], par["D"]
    Ug = par["U_g"][0]
    # (15a), (15b)
    A = [[R[i][j] * Iq[j] + X[i][j] * Id[j] for j in range(n)] for i in range(n)]
    Bc = [[R[i][j] * Id[j] - X[i][j] * Iq[j] for j in range(n)] for i in range(n)]
    a = [[KMLr[i][j] * Id[j] - KMLi[i][j] * Iq[j] for j in range(n)] for i in range(m)]
    b = [[KMLi[i][j] * Id[j] + KMLr[i][j] * Iq[j] for j in range(n)] for i in range(m)]
    cos, sin = sp.cos, sp.sin
    # (12a) u_q of every GFL
    uq = []
    for i in range(n):
        e = X[i][i] * Id[i] + R[i][i] * Iq[i] - Ug * (KLgi[i] * cos(dL[i]) - KLgr[i] * sin(dL[i]))
        e += sum(A[i][j] * cos(dL[i] - dL[j]) - Bc[i][j] * sin(dL[i] - dL[j])
                 for j in range(n) if j != i)
        e -= sum(U[j] * (KLMi[i][j] * cos(dL[i] - dM[j]) - KLMr[i][j] * sin(dL[i] - dM[j]))
                 for j in range(m))
        uq.append(e)
    # (12b) i_M^d of every GFM, P_M = U i_M^d
    PMe = []
    for i in range(m):
        e = G[i][i] * U[i] + Ug * (Gg[i] * cos(dM[i]) + Bg[i] * sin(dM[i]))
        e += sum(a[i][j] * cos(dM[i] - dL[j]) + b[i][j] * sin(dM[i] - dL[j]) for j in range(n))
        e += sum(U[j] * (G[i][j] * cos(dM[i] - dM[j]) + B[i][j] * sin(dM[i] - dM[j]))
                 for j in range(m) if j != i)
        PMe.append(U[i] * e)
    # (20): PLL (10) with du_q/dt by the chain rule along delta' = omega_b omega
    dx = [ob * w for w in list(wL) + list(wM)]
    duq = [sum(sp.diff(uq[i], x[k]) * dx[k] for k in range(N)) for i in range(n)]
    f = [ob * w for w in wL] + [ob * w for w in wM]
    f += [KI[i] * uq[i] + KP[i] * duq[i] for i in range(n)]
    f += [(PM[i] - PMe[i] - D[i] * wM[i]) / J[i] for i in range(m)]

    # V (21)-(24), eq. (23) read with sin(delta_ML) - sin(delta_ML^s) (C2)
    V = sum(ob / (2 * KI[i]) * wL[i] ** 2 for i in range(n))
    V += sum(ob * J[i] / 2 * wM[i] ** 2 for i in range(m))
    for i in range(n):
        V += Ug * (KLgr[i] * (cos(dL[i]) - cos(dsL[i])) + KLgi[i] * (sin(dL[i]) - sin(dsL[i])))
        V -= (X[i][i] * Id[i] + R[i][i] * Iq[i]) * (dL[i] - dsL[i])
        for j in range(n):
            if j != i:
                st, ss = dL[i] - dsL[j], dsL[i] - dsL[j]
                V += -Bc[i][j] * (cos(st) - cos(ss)) - A[i][j] * (sin(st) - sin(ss))
        for j in range(m):
            t, ts = dL[i] - dM[j], dsL[i] - dsM[j]
            V += U[j] * (KLMr[i][j] * (cos(t) - cos(ts)) + KLMi[i][j] * (sin(t) - sin(ts)))
    for i in range(m):
        V += U[i] * Ug * (Gg[i] * (sin(dM[i]) - sin(dsM[i])) - Bg[i] * (cos(dM[i]) - cos(dsM[i])))
        V += (U[i] ** 2 * G[i][i] - PM[i]) * (dM[i] - dsM[i])
        for j in range(i + 1, m):
            t, ts = dM[i] - dM[j], dsM[i] - dsM[j]
            V -= U[i] * U[j] * (G[i][j] * (sin(t) - sin(ts)) + B[i][j] * (cos(t) - cos(ts)))
        for j in range(n):
            t, ts = dM[i] - dL[j], dsM[i] - dsL[j]
            V += U[i] * (-b[i][j] * (cos(t) - cos(ts)) + a[i][j] * (sin(t) - sin(ts)))

    # (16b), (19c), D_LM, Lambda_L (29), Gamma (27)-(28), the paper's V-dot (25)+(26)
    dLs = [-Ug * (KLgi[i] * sin(dL[i]) + KLgr[i] * cos(dL[i])) for i in range(n)]
    dLL = [[A[i][j] * sin(dL[i] - dL[j]) + Bc[i][j] * cos(dL[i] - dL[j]) if j != i else 0
            for j in range(n)] for i in range(n)]
    dLM = [[-U[j] * (KLMi[i][j] * sin(dL[i] - dM[j]) + KLMr[i][j] * cos(dL[i] - dM[j]))
            for j in range(m)] for i in range(n)]
    DL = sp.Matrix(n, n, lambda i, j: dLs[i] + sum(dLL[i]) + sum(dLM[i]) if i == j
                   else -dLL[i][j])
    DLM = sp.Matrix(n, m, lambda i, j: dLM[i][j])
    Lam = sp.diag(*[ob * KP[i] / KI[i] for i in range(n)]) if n else sp.zeros(0, 0)
    Gam = []
    for i in range(n):
        g = 0
        for j in range(n):
            if j != i:
                phi = sp.atan2(Bc[i][j], A[i][j])
                g += (2 * sp.sqrt(A[i][j] ** 2 + Bc[i][j] ** 2) * sin((dL[j] - dsL[j]) / 2)
                      * sin(dL[i] - (dsL[j] + dL[j]) / 2 + phi))
        Gam.append(g)
    wLv, wMv = sp.Matrix(wL), sp.Matrix(wM)
    Vdot_paper = 0
    if n:
        Vdot_paper += ob * ((wLv.T * sp.Matrix(Gam))[0] - (wLv.T * Lam * DL * wLv)[0])
        if m:
            Vdot_paper += ob * (wLv.T * Lam * DLM * wMv)[0]
    for i in range(m):
        for j in range(i + 1, m):
            Vdot_paper -= 2 * ob * U[i] * U[j] * G[i][j] * cos(dM[i] - dM[j]) * wM[i]
        Vdot_paper -= ob * D[i] * wM[i] ** 2
    # the neglected cross terms (C5), closed form with g_LM (16a) and g_ML (18)
    gLM = [[U[j] * (KLMi[i][j] * cos(dL[i] - dM[j]) - KLMr[i][j] * sin(dL[i] - dM[j]))
            for j in range(m)] for i in range(n)]
    gML = [[U[i] * (a[i][j] * cos(dM[i] - dL[j]) + b[i][j] * sin(dM[i] - dL[j]))
            for j in range(n)] for i in range(m)]
    neglected = -ob * (sum(gLM[i][j] * wM[j] for i in range(n) for j in range(m))
                       + sum(gML[i][j] * wL[j] for i in range(m) for j in range(n)))
    if n:
        LD = Lam * DL
        Mm = LD + LD.T
        if m:
            LDLM = Lam * DLM
            Mm = Mm - LDLM * sp.diag(*[1 / D[i] for i in range(m)]) * LDLM.T / 2
    else:
        Mm = sp.zeros(0, 0)
    fv = sp.Matrix(f)
    xv = sp.Matrix(x)
    gradV = sp.Matrix([sp.diff(V, xi) for xi in x])
    exprs = {"f": fv, "df/dx": fv.jacobian(xv), "df/dp": fv.jacobian(sp.Matrix(p)),
             "V": sp.Matrix([V]), "grad V": gradV, "hess V": gradV.jacobian(xv),
             "Vdot exact": sp.Matrix([(gradV.T * fv)[0]]), "Vdot paper": sp.Matrix([Vdot_paper]),
             "Vdot exact - paper": sp.Matrix([neglected]), "M(delta)": Mm}
    return x, p, exprs


def sympy_evaluators(model: Model, sep: Equilibrium) -> dict:
    """NumPy evaluators ``q(x, p) -> array`` of every quantity, generated with cse."""
    import sympy as sp

    x, p, exprs = sympy_system(model, sep)
    out = {}
    for q, e in exprs.items():
        if e.shape[0] == 0 or e.shape[1] == 0:
            shape = e.shape
            out[q] = (lambda shape: lambda xv, pv: np.zeros(shape))(shape)
            continue
        fn = sp.lambdify((x, p), e, modules="numpy", cse=True)
        out[q] = (lambda fn: lambda xv, pv: np.asarray(fn(xv, pv), dtype=float))(fn)
    return out


# --------------------------------------------------------------------------------------
# the CasADi side
# --------------------------------------------------------------------------------------
def casadi_evaluators(model: Model, sep: Equilibrium, overrides: dict | None = None) -> dict:
    """The same quantities from the CasADi Functions (``overrides`` replaces any of them,
    e.g. a deliberately perturbed f, to test that the check catches it)."""
    E = energy_function(model, sep)
    b = E._bound
    fns = E.fns
    xs = ca.MX.sym("x", model.nx)
    hess = ca.Function("hessV", [xs], [ca.hessian(fns.V(xs, *b)[0], xs)[0]])
    iref, net = sep.iref, sep.net
    N = model.N
    ev = {
        "f": lambda x, p: np.asarray(model.f(x, p, iref, net)),
        "df/dx": lambda x, p: np.asarray(model.jac_x(x, p, iref, net)),
        "df/dp": lambda x, p: np.asarray(model.jac_p(x, p, iref, net)),
        "V": lambda x, p: np.asarray(fns.V(x, b[0], p, iref, net)[0]),
        "grad V": lambda x, p: np.asarray(fns.grad_V(x, b[0], p, iref, net)),
        "hess V": lambda x, p: np.asarray(hess(x)),
        "Vdot exact": lambda x, p: np.asarray(fns.Vdot(x, b[0], p, iref, net)[0]),
        "Vdot paper": lambda x, p: np.asarray(fns.Vdot(x, b[0], p, iref, net)[1]),
        "Vdot exact - paper": lambda x, p: np.asarray(
            fns.Vdot(x, b[0], p, iref, net)[0] - fns.Vdot(x, b[0], p, iref, net)[1]),
        "M(delta)": lambda x, p: np.asarray(fns.M_delta(x[:N], b[0], p, iref, net)),
    }
    for k, fn in (overrides or {}).items():
        ev[k] = fn
    return ev


def check_points(model: Model, sep: Equilibrium, points: int = 100, seed: int = 0,
                 equilibria=None, trajectory: np.ndarray | None = None) -> np.ndarray:
    """Check points: the SEP, the given equilibria, trajectory samples and random states
    (angles within +-pi of the SEP, frequencies of +-0.02 p.u.)."""
    rng = np.random.default_rng(seed)
    X = [sep.x]
    X += [q.x if hasattr(q, "x") else q.eq.x for q in (equilibria or [])]
    if trajectory is not None:
        idx = np.linspace(0, trajectory.shape[0] - 1, min(20, trajectory.shape[0])).astype(int)
        X += list(trajectory[idx])
    N = model.N
    k = max(points - len(X), 0)
    R = np.concatenate([sep.delta + rng.uniform(-np.pi, np.pi, (k, N)),
                        rng.uniform(-0.02, 0.02, (k, N))], axis=1)
    return np.vstack([np.asarray(X), R]) if k else np.asarray(X)


def compare(model: Model, sep: Equilibrium, X: np.ndarray, *, overrides: dict | None = None,
            tol: float = TOL) -> CheckReport:
    """Max absolute and relative error of every quantity over the states X."""
    import time

    t0 = time.perf_counter()
    sym = sympy_evaluators(model, sep)
    t1 = time.perf_counter()
    cas = casadi_evaluators(model, sep, overrides)
    p = sep.p
    rows = []
    for q in QUANTITIES:
        if q == "M(delta)" and model.n == 0:
            continue
        errs, scale = [], 0.0
        for x in X:
            s = np.asarray(sym[q](x, p), dtype=float).reshape(-1)
            c = np.asarray(cas[q](x, p), dtype=float).reshape(-1)
            if s.size != c.size:
                errs.append(np.inf)
                continue
            errs.append(float(np.max(np.abs(s - c))) if s.size else 0.0)
            scale = max(scale, float(np.max(np.abs(s))) if s.size else 0.0)
        mabs = max(errs) if errs else 0.0
        mrel = mabs / scale if scale > 0 else mabs
        ok = bool(np.isfinite(mabs) and (mrel <= tol or mabs <= 1e-13))
        rows.append(CheckRow(q, len(X), mabs, mrel, ok))
    t2 = time.perf_counter()
    return CheckReport(rows, len(X), {"sympy build": t1 - t0, "evaluate": t2 - t1})


def check(model: Model, sep: Equilibrium | None = None, *, points: int = 100, seed: int = 0,
          fault=None, overrides: dict | None = None) -> CheckReport:
    """Compare SymPy and CasADi at the SEP, every UEP found, points of a faulted trajectory
    (``fault``: a case fault name or object) and random states."""
    from .critical import find_equilibria
    from .equilibria import find_sep

    sep = sep or find_sep(model)
    eqs = [q for q in find_equilibria(model, sep) if q.type >= 1]
    traj = None
    if fault is not None:
        from .cct import resolve_fault
        from .simulate import simulate

        traj = simulate(model, resolve_fault(model, fault), 0.05, 2.0, sep=sep,
                        with_energy=False).x
    return compare(model, sep, check_points(model, sep, points, seed, eqs, traj),
                   overrides=overrides)
