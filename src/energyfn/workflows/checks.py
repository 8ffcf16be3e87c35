"""Generated Jacobian checks: an independent SymPy derivation of the model, V and V-dot,
compared with the CasADi Functions.

The SymPy side is built from the paper's **expanded scalar** formulas, term by term:
u_q (12a), i_M^d (12b), A, B (15a), a, b (15b), d_L, d_LL, d_LM (16b), D_L (19c), the
system (20) with du_q/dt by the chain rule, V (21)-(24) read as in docs/method.md C2, the
paper's V-dot (25)+(26) with Gamma in the product form (27)-(28), the neglected cross terms
of C5 in closed form, and M(delta) of (36). The transient energy function of C18 (``V tef``,
its gradient and exact V-dot) is evaluated from the SymPy f and df/dx by a 40-node
Gauss-Legendre rule along the ray (the CasADi build uses RAY_NODES nodes on its own f), the
gradient differentiated under the integral. Only numbers are shared with the CasADi build:
the reduced network matrices of the case (eq. 11), the GFL current references of the SEP
and the SEP angles. Derivatives (df/dx, df/dp, grad V, Hessian of V, exact V-dot) are taken
symbolically and turned into NumPy evaluators with ``sympy.cse`` + ``lambdify``.

SymPy is imported here only: ``import energyfn`` stays free of it.
"""

from __future__ import annotations

from types import SimpleNamespace

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..tolerances import CHECK_TOL, CHECK_TOL_TEF
from ..analysis.energy import energy_function
from ..analysis.equilibria import Equilibrium
from ..model.model import Model

QUANTITIES = ("f", "df/dx", "df/dp", "V", "grad V", "hess V", "Vdot exact", "Vdot paper",
              "Vdot exact - paper", "M(delta)", "V tef", "grad V tef", "Vdot tef")
REF_RAY_NODES = 40          # the SymPy side's quadrature of the ray integral (C18)
TOL_TEF = CHECK_TOL_TEF
TOL = CHECK_TOL


@dataclass(frozen=True)
class CheckRow:
    quantity: str
    points: int
    max_abs: float
    max_rel: float
    passed: bool
    tolerance_rel: float = TOL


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
                          "max_rel": r.max_rel, "passed": r.passed,
                          "tolerance_rel": r.tolerance_rel} for r in self.rows]}


# --------------------------------------------------------------------------------------
# the SymPy system
# --------------------------------------------------------------------------------------
def _sympy_data(model: Model, sep: Equilibrium):
    """Numbers of the reduced network and the SEP as SymPy floats, symbols x and p."""
    import sympy as sp

    n, m, N = model.n, model.m, model.N
    rn = model.network
    num = lambda v: sp.Float(float(v), 17)      # noqa: E731
    mat = lambda M, r, c, part: [[num(getattr(M[i, j], part)) for j in range(c)]  # noqa: E731
                                 for i in range(r)]
    vec = lambda v, k, part: [num(getattr(v[i], part)) for i in range(k)]  # noqa: E731
    S = SimpleNamespace(n=n, m=m, N=N, ob=sp.Float(model.omega_b, 30),
                        R=mat(rn.Z, n, n, "real"), X=mat(rn.Z, n, n, "imag"),  # omega_g L~
                        KLMr=mat(rn.K_LM, n, m, "real"), KLMi=mat(rn.K_LM, n, m, "imag"),
                        KLgr=vec(rn.K_Lg, n, "real"), KLgi=vec(rn.K_Lg, n, "imag"),
                        KMLr=mat(rn.K_ML, m, n, "real"), KMLi=mat(rn.K_ML, m, n, "imag"),
                        G=mat(rn.Y_Mt, m, m, "real"), B=mat(rn.Y_Mt, m, m, "imag"),
                        Gg=vec(rn.Y_Mgt, m, "real"), Bg=vec(rn.Y_Mgt, m, "imag"),
                        Id=[num(v) for v in sep.iref[:n]], Iq=[num(v) for v in sep.iref[n:]],
                        dsL=[num(v) for v in sep.delta[:n]], dsM=[num(v) for v in sep.delta[n:]])
    L = model.layout
    S.x = sp.symbols(f"x0:{L.n_x}", real=True)
    S.p = sp.symbols(f"p0:{L.n_p}", real=True)
    S.dL, S.dM, S.wL, S.wM = (S.x[L.state(k)] for k in ("delta_L", "delta_M", "omega_L",
                                                        "omega_M"))
    for name, v in L.split(S.p).items():
        setattr(S, name, v)
    S.Ug = S.U_g[0]
    R, X, Id, Iq, KMLr, KMLi = S.R, S.X, S.Id, S.Iq, S.KMLr, S.KMLi
    # (15a), (15b)
    S.A = [[R[i][j] * Iq[j] + X[i][j] * Id[j] for j in range(n)] for i in range(n)]
    S.Bc = [[R[i][j] * Id[j] - X[i][j] * Iq[j] for j in range(n)] for i in range(n)]
    S.a = [[KMLr[i][j] * Id[j] - KMLi[i][j] * Iq[j] for j in range(n)] for i in range(m)]
    S.b = [[KMLi[i][j] * Id[j] + KMLr[i][j] * Iq[j] for j in range(n)] for i in range(m)]
    return S


def _sympy_f(S) -> list:
    """f of (20): u_q (12a), P_M = U i_M^d (12b), the PLL (10) with du_q/dt by the chain rule."""
    import sympy as sp

    cos, sin = sp.cos, sp.sin
    n, m, N, ob, dL, dM, U, Ug = S.n, S.m, S.N, S.ob, S.dL, S.dM, S.U_M, S.Ug
    uq = []
    for i in range(n):
        e = S.X[i][i] * S.Id[i] + S.R[i][i] * S.Iq[i] - Ug * (S.KLgi[i] * cos(dL[i])
                                                              - S.KLgr[i] * sin(dL[i]))
        e += sum(S.A[i][j] * cos(dL[i] - dL[j]) - S.Bc[i][j] * sin(dL[i] - dL[j])
                 for j in range(n) if j != i)
        e -= sum(U[j] * (S.KLMi[i][j] * cos(dL[i] - dM[j]) - S.KLMr[i][j] * sin(dL[i] - dM[j]))
                 for j in range(m))
        uq.append(e)
    PMe = []
    for i in range(m):
        e = S.G[i][i] * U[i] + Ug * (S.Gg[i] * cos(dM[i]) + S.Bg[i] * sin(dM[i]))
        e += sum(S.a[i][j] * cos(dM[i] - dL[j]) + S.b[i][j] * sin(dM[i] - dL[j])
                 for j in range(n))
        e += sum(U[j] * (S.G[i][j] * cos(dM[i] - dM[j]) + S.B[i][j] * sin(dM[i] - dM[j]))
                 for j in range(m) if j != i)
        PMe.append(U[i] * e)
    dx = [ob * w for w in list(S.wL) + list(S.wM)]
    duq = [sum(sp.diff(uq[i], S.x[k]) * dx[k] for k in range(N)) for i in range(n)]
    f = [ob * w for w in S.wL] + [ob * w for w in S.wM]
    f += [S.KI[i] * uq[i] + S.KP[i] * duq[i] for i in range(n)]
    f += [(S.P_M[i] - PMe[i] - S.D[i] * S.wM[i]) / S.J[i] for i in range(m)]
    return f


def _sympy_V(S):
    """V (21)-(24), eq. (23) read with sin(delta_ML) - sin(delta_ML^s) (C2)."""
    import sympy as sp

    cos, sin = sp.cos, sp.sin
    n, m, ob, dL, dM, dsL, dsM = S.n, S.m, S.ob, S.dL, S.dM, S.dsL, S.dsM
    U, Ug, A, Bc, a, b = S.U_M, S.Ug, S.A, S.Bc, S.a, S.b
    V = sum(ob / (2 * S.KI[i]) * S.wL[i] ** 2 for i in range(n))
    V += sum(ob * S.J[i] / 2 * S.wM[i] ** 2 for i in range(m))
    for i in range(n):
        V += Ug * (S.KLgr[i] * (cos(dL[i]) - cos(dsL[i])) + S.KLgi[i] * (sin(dL[i]) - sin(dsL[i])))
        V -= (S.X[i][i] * S.Id[i] + S.R[i][i] * S.Iq[i]) * (dL[i] - dsL[i])
        for j in range(n):
            if j != i:
                st, ss = dL[i] - dsL[j], dsL[i] - dsL[j]
                V += -Bc[i][j] * (cos(st) - cos(ss)) - A[i][j] * (sin(st) - sin(ss))
        for j in range(m):
            t, ts = dL[i] - dM[j], dsL[i] - dsM[j]
            V += U[j] * (S.KLMr[i][j] * (cos(t) - cos(ts)) + S.KLMi[i][j] * (sin(t) - sin(ts)))
    for i in range(m):
        V += U[i] * Ug * (S.Gg[i] * (sin(dM[i]) - sin(dsM[i]))
                          - S.Bg[i] * (cos(dM[i]) - cos(dsM[i])))
        V += (U[i] ** 2 * S.G[i][i] - S.P_M[i]) * (dM[i] - dsM[i])
        for j in range(i + 1, m):
            t, ts = dM[i] - dM[j], dsM[i] - dsM[j]
            V -= U[i] * U[j] * (S.G[i][j] * (sin(t) - sin(ts)) + S.B[i][j] * (cos(t) - cos(ts)))
        for j in range(n):
            t, ts = dM[i] - dL[j], dsM[i] - dsL[j]
            V += U[i] * (-b[i][j] * (cos(t) - cos(ts)) + a[i][j] * (sin(t) - sin(ts)))
    return V


def _sympy_damping(S):
    """(16b), (19c), D_LM and Lambda_L (29): D_L, D_LM, Lambda and M(delta) of (36)."""
    import sympy as sp

    cos, sin = sp.cos, sp.sin
    n, m, dL, dM, U, Ug, A, Bc = S.n, S.m, S.dL, S.dM, S.U_M, S.Ug, S.A, S.Bc
    dLs = [-Ug * (S.KLgi[i] * sin(dL[i]) + S.KLgr[i] * cos(dL[i])) for i in range(n)]
    dLL = [[A[i][j] * sin(dL[i] - dL[j]) + Bc[i][j] * cos(dL[i] - dL[j]) if j != i else 0
            for j in range(n)] for i in range(n)]
    dLM = [[-U[j] * (S.KLMi[i][j] * sin(dL[i] - dM[j]) + S.KLMr[i][j] * cos(dL[i] - dM[j]))
            for j in range(m)] for i in range(n)]
    DL = sp.Matrix(n, n, lambda i, j: dLs[i] + sum(dLL[i]) + sum(dLM[i]) if i == j
                   else -dLL[i][j])
    DLM = sp.Matrix(n, m, lambda i, j: dLM[i][j])
    Lam = sp.diag(*[S.ob * S.KP[i] / S.KI[i] for i in range(n)]) if n else sp.zeros(0, 0)
    if n:
        LD = Lam * DL
        Mm = LD + LD.T
        if m:
            LDLM = Lam * DLM
            Mm = Mm - LDLM * sp.diag(*[1 / S.D[i] for i in range(m)]) * LDLM.T / 2
    else:
        Mm = sp.zeros(0, 0)
    return DL, DLM, Lam, Mm


def _sympy_paper_vdot(S, DL, DLM, Lam):
    """Gamma (27)-(28), the paper's V-dot (25)+(26) and the neglected cross terms (C5)."""
    import sympy as sp

    cos, sin = sp.cos, sp.sin
    n, m, ob, dL, dM, dsL, U, A, Bc = S.n, S.m, S.ob, S.dL, S.dM, S.dsL, S.U_M, S.A, S.Bc
    wL, wM = S.wL, S.wM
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
            Vdot_paper -= 2 * ob * U[i] * U[j] * S.G[i][j] * cos(dM[i] - dM[j]) * wM[i]
        Vdot_paper -= ob * S.D[i] * wM[i] ** 2
    # closed form with g_LM (16a) and g_ML (18)
    gLM = [[U[j] * (S.KLMi[i][j] * cos(dL[i] - dM[j]) - S.KLMr[i][j] * sin(dL[i] - dM[j]))
            for j in range(m)] for i in range(n)]
    gML = [[U[i] * (S.a[i][j] * cos(dM[i] - dL[j]) + S.b[i][j] * sin(dM[i] - dL[j]))
            for j in range(n)] for i in range(m)]
    neglected = -ob * (sum(gLM[i][j] * wM[j] for i in range(n) for j in range(m))
                       + sum(gML[i][j] * wL[j] for i in range(m) for j in range(n)))
    return Vdot_paper, neglected


def sympy_system(model: Model, sep: Equilibrium):
    """SymPy expressions of the expanded model around ``sep``: returns (x, p, exprs)."""
    import sympy as sp

    S = _sympy_data(model, sep)
    x, p = S.x, S.p
    fv = sp.Matrix(_sympy_f(S))
    V = _sympy_V(S)
    DL, DLM, Lam, Mm = _sympy_damping(S)
    Vdot_paper, neglected = _sympy_paper_vdot(S, DL, DLM, Lam)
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
    out.update(_tef_reference(model, sep, out["f"], out["df/dx"]))
    return out


def _tef_reference(model: Model, sep: Equilibrium, f, dfdx) -> dict:
    """W = sum mass w^2 omega_b / 2 - int_0^1 F(d_s + t e) . e dt (C18), F = mass * (the
    frequency rows of f at omega = 0), and its gradient -int_0^1 [F + t J_F^T e] dt, from
    the SymPy evaluators ``f`` and ``dfdx``."""
    from ..analysis.energy import masses

    N, ob = model.N, model.omega_b
    tq, wq = np.polynomial.legendre.leggauss(REF_RAY_NODES)
    tq, wq = (tq + 1) / 2, wq / 2
    ds = np.asarray(sep.delta, float)

    def parts(x, p):
        mass = masses(p, model.layout)
        e = x[:N] - ds
        U, gU = 0.0, np.zeros(N)
        for t, w in zip(tq, wq):
            xt = np.concatenate([ds + t * e, np.zeros(N)])
            F = mass * np.asarray(f(xt, p)).reshape(-1)[N:]
            JF = mass[:, None] * np.asarray(dfdx(xt, p))[N:, :N]
            U -= w * F @ e
            gU -= w * (F + t * JF.T @ e)
        kin = ob / 2 * np.sum(mass * x[N:] ** 2)
        return kin + U, np.concatenate([gU, ob * mass * x[N:]])

    def vdot(x, p):
        _, g = parts(x, p)
        return np.array([g @ np.asarray(f(x, p)).reshape(-1)])

    return {"V tef": lambda x, p: np.array([parts(x, p)[0]]),
            "grad V tef": lambda x, p: parts(x, p)[1], "Vdot tef": vdot}


# --------------------------------------------------------------------------------------
# the CasADi side
# --------------------------------------------------------------------------------------
def casadi_evaluators(model: Model, sep: Equilibrium, overrides: dict | None = None) -> dict:
    """The same quantities from the CasADi Functions (``overrides`` replaces any of them,
    e.g. a deliberately perturbed f, to test that the check catches it)."""
    E = energy_function(model, sep, kind="paper")
    b = E.bound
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
    T = energy_function(model, sep, kind="tef").fns
    ev.update({"V tef": lambda x, p: np.asarray(T.V(x, b[0], p, iref, net)[0]),
               "grad V tef": lambda x, p: np.asarray(T.grad_V(x, b[0], p, iref, net)),
               "Vdot tef": lambda x, p: np.asarray(T.Vdot(x, b[0], p, iref, net)[0])})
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
        lim = max(tol, TOL_TEF) if "tef" in q else tol
        ok = bool(np.isfinite(mabs) and (mrel <= lim or mabs <= 1e-13))
        rows.append(CheckRow(q, len(X), mabs, mrel, ok, lim))
    t2 = time.perf_counter()
    return CheckReport(rows, len(X), {"sympy build": t1 - t0, "evaluate": t2 - t1})


def check(model: Model, sep: Equilibrium | None = None, *, points: int = 100, seed: int = 0,
          fault=None, overrides: dict | None = None) -> CheckReport:
    """Compare SymPy and CasADi at the SEP, every UEP found, points of a faulted trajectory
    (``fault``: a case fault name or object) and random states."""
    from ..analysis.critical import find_equilibria
    from ..analysis.equilibria import find_sep

    sep = sep or find_sep(model)
    eqs = [q for q in find_equilibria(model, sep) if q.type >= 1]
    traj = None
    if fault is not None:
        from ..verdict.cct import resolve_fault
        from ..simulation.simulate import simulate

        traj = simulate(model, resolve_fault(model, fault), 0.05, 2.0, sep=sep,
                        with_energy=False).x
    return compare(model, sep, check_points(model, sep, points, seed, eqs, traj),
                   overrides=overrides)
