"""The local energy function (paper Sec. III, eqs. 21-38) and the damping region Omega, and
the transient energy function (``kind="tef"``, docs/method.md C18: the same kinetic terms,
the ray integral of every accelerating term as potential, zero and stationary at the SEP).

Every quantity is a CasADi Function of ``(x, ds, p, iref, net)`` with ``ds`` the SEP angles,
so parameter sensitivities can flow through the SEP. :func:`energy_function` binds them to
one SEP and offers NumPy-level helpers.

Conventions (docs/method.md): eq. (23) read with ``sin(delta_ML) - sin(delta_ML^s)`` (C2);
phi_ij = atan2(B_ij, A_ij) (C6); the exact derivative is ``grad V . f`` by AD, the
paper's (25)+(26) and (32) are provided beside it together with the neglected cross terms.
"""

from __future__ import annotations

from types import SimpleNamespace
from dataclasses import dataclass, replace
from functools import cached_property

import casadi as ca
import numpy as np

from ..conventions import ENERGY_KINDS, PAPER_HINT, check_kind  # noqa: F401 (re-exported)
from .equilibria import Equilibrium, coi_basis
from ..errors import NumericalError, ParameterError
from ..model import coi as coi_rule
from ..model.model import Model, expanded_terms, split_params, unpack_network

HESSIAN_MAX_N = 24          # symbolic Hessian of V(delta, 0) up to this many inverters
RAY_NODES = 8               # Gauss-Legendre nodes of the ray integral (error <= 1e-9 in a +-pi box, C18)
VDOT_NAMES = {"paper": ("exact", "paper", "paper32", "neglected", "G_term"),
              "tef": ("exact", "damping", "path")}


@dataclass(frozen=True)
class EnergyFunctions:
    """CasADi Functions of (x, ds, p, iref, net); build once per model."""

    V: ca.Function             # -> V, V_KL, V_PL, V_KM, V_PM
    Vdot: ca.Function          # -> exact grad V . f, paper (25)+(26), paper (32), neglected
    grad_V: ca.Function        # -> dV/dx
    omega: ca.Function         # -> M(delta) of (36), Gamma (27), Gamma bound (38), D_L, D_LM,
    #                               GFM damping term (45)
    V_delta: ca.Function       # (delta, ds, p, iref, net) -> V(delta, 0)
    M_delta: ca.Function       # (delta, ds, p, iref, net) -> M(delta)
    hess_V_delta: ca.Function | None  # (delta, ds, p, iref, net) -> d2V/ddelta2 at omega = 0
    #                                   (None above HESSIAN_MAX_N inverters)
    kind: str = "paper"        # one of ENERGY_KINDS
    damping: ca.Function | None = None  # (x, ds, p, iref, net) -> the velocity-dependent
    #                                     part of dW/dt (tef only; > 0: the damping injects
    #                                     energy at x, C18 item 2)


def build_energy(model: Model, kind: str | None = None) -> EnergyFunctions:
    """The energy Functions of ``model`` (``kind``: one of ENERGY_KINDS, None the default),
    built once per symbolic model and kind (memoised)."""
    kind = check_kind(kind)
    if model.coi and kind == "paper":
        model.require_infinite_bus("the paper's V (its terms are written against the "
                                   "infinite bus)", PAPER_HINT)
    key = f"energy:{kind}"
    if key not in model.memo:
        model.memo[key] = _build_energy(model) if kind == "paper" else _build_tef(model)
    return model.memo[key]


def _cdiff(x1, x2):
    """cos and sin of (x1_i - x2_j) as matrices, via outer products."""
    c1, s1, c2, s2 = ca.cos(x1), ca.sin(x1), ca.cos(x2), ca.sin(x2)
    return (ca.mtimes(c1, c2.T) + ca.mtimes(s1, s2.T), ca.mtimes(s1, c2.T) - ca.mtimes(c1, s2.T))


def _energy_symbols(model: Model) -> SimpleNamespace:
    """The symbols, parameters, network blocks and expanded terms every part of V uses."""
    n, m, N = model.n, model.m, model.N
    s = model.sym
    x, p, iref, net = s.x, s.p, s.iref, s.net
    # with no infinite bus (C19) ds also holds the SEP's frame frequency w_s
    ds = ca.MX.sym("ds", model.layout.n_angle)
    col = lambda v, k: ca.reshape(v, k, 1)  # noqa: E731
    L = model.layout
    pp = {k: col(v, v.shape[0] * v.shape[1]) for k, v in L.split(p).items()}
    Id, Iq = col(iref[L.iref("I_d")], n), col(iref[L.iref("I_q")], n)
    nt = unpack_network(net, n, m)
    xr = coi_project(x, pp, n, N) if model.coi else x     # COI-relative angles, frequencies
    dL, dM = col(xr[L.state("delta_L")], n), col(xr[L.state("delta_M")], m)
    ex = expanded_terms(dL, dM, pp, Id, Iq, nt)
    return SimpleNamespace(
        n=n, m=m, N=N, ob=model.omega_b, x=x, xr=xr, p=p, iref=iref, net=net, ds=ds,
        xdot=s.xdot, pp=pp, coi=model.coi, L=L,
        dL=dL, dM=dM, wL=col(xr[L.state("omega_L")], n),
        wM=col(xr[L.state("omega_M")], m),
        dLs=col(ds[L.angle("delta_L")], n), dMs=col(ds[L.angle("delta_M")], m), Id=Id,
        Iq=Iq, ex=ex,
        R=nt["Z"][0], X=nt["Z"][1], KLMr=nt["K_LM"][0], KLMi=nt["K_LM"][1],
        KLgr=nt["K_Lg"][0], KLgi=nt["K_Lg"][1], Gm=nt["Y_Mt"][0], Bm=nt["Y_Mt"][1],
        Gmg=nt["Y_Mgt"][0], Bmg=nt["Y_Mgt"][1], U=pp["U_M"], Ug=pp["U_g"], KI=pp["KI"],
        KP=pp["KP"], J=pp["J"], D=pp["D"], PM=pp["P_M"],
        offL=1 - ca.DM.eye(n), upM=ca.DM(np.triu(np.ones((m, m)), 1)) if m else ca.DM(0, 0))


def coi_project(x, pp, n: int, N: int):
    """Pi x for both halves of the state (:func:`energyfn.model.coi.project`): on the
    invariant hyperplane c'delta = 0 the angles are unchanged; the frequencies become
    omega - omega_COI (C19, C23)."""
    return coi_rule.project(x, coi_rule.weights_all(pp["J"], n), N)


def _potential_L(S) -> ca.MX:
    """V_PL, eq. (22)."""
    if not S.n:
        return ca.MX(0)
    dL, dLs = S.dL, S.dLs
    V = ca.sum1(S.Ug * (S.KLgr * (ca.cos(dL) - ca.cos(dLs)) + S.KLgi * (ca.sin(dL) - ca.sin(dLs)))
                - (ca.diag(S.X) * S.Id + ca.diag(S.R) * S.Iq) * (dL - dLs))
    cst, sst = _cdiff(dL, dLs)          # delta*_LLij = delta_Li - delta_Lj^s
    css, sss = _cdiff(dLs, dLs)
    A, B = S.ex["A"], S.ex["B"]
    V += ca.sum1(ca.sum2((-B * (cst - css) - A * (sst - sss)) * S.offL))
    if S.m:
        cLM, sLM = _cdiff(dL, S.dM)
        cLMs, sLMs = _cdiff(dLs, S.dMs)
        Urow = ca.repmat(S.U.T, S.n, 1)
        V += ca.sum1(ca.sum2(Urow * (S.KLMr * (cLM - cLMs) + S.KLMi * (sLM - sLMs))))
    return V


def _potential_M(S) -> ca.MX:
    """V_PM, eq. (23), read with sin(delta_ML) - sin(delta_ML^s) (docs/method.md C2)."""
    if not S.m:
        return ca.MX(0)
    dM, dMs, U = S.dM, S.dMs, S.U
    V = ca.sum1(U * S.Ug * (S.Gmg * (ca.sin(dM) - ca.sin(dMs)) - S.Bmg * (ca.cos(dM) - ca.cos(dMs)))
                + (U ** 2 * ca.diag(S.Gm) - S.PM) * (dM - dMs))
    cMM, sMM = _cdiff(dM, dM)
    cMMs, sMMs = _cdiff(dMs, dMs)
    UU = ca.mtimes(U, U.T)
    V -= ca.sum1(ca.sum2(UU * (S.Gm * (sMM - sMMs) + S.Bm * (cMM - cMMs)) * S.upM))
    if S.n:
        cML, sML = _cdiff(dM, S.dL)
        cMLs, sMLs = _cdiff(dMs, S.dLs)
        Ucol = ca.repmat(U, 1, S.n)
        V += ca.sum1(ca.sum2(Ucol * (-S.ex["b"] * (cML - cMLs) + S.ex["a"] * (sML - sMLs))))
    return V


def _paper_vdot(S) -> dict:
    """Gamma (27) and the paper's V-dot (25)-(26), (32), with the neglected cross terms."""
    n, m, ob, wL, wM = S.n, S.m, S.ob, S.wL, S.wM
    if n:
        cst, sst = _cdiff(S.dL, S.dLs)
        cLL, sLL = _cdiff(S.dL, S.dL)
        Gamma = ca.sum2((S.ex["B"] * (sst - sLL) - S.ex["A"] * (cst - cLL)) * S.offL)
    else:
        Gamma = ca.MX(0, 1)
    LamL = ob * S.KP / S.KI                                               # (29), diagonal
    D_L, D_LM = S.ex["D_L"], S.ex["D_LM"]
    dV25 = ca.MX(0)
    if n:
        LD = ca.mtimes(ca.diag(LamL), D_L)
        dV25 = ob * (ca.dot(wL, Gamma) - ca.mtimes(wL.T, ca.mtimes(LD, wL)))
        if m:
            dV25 += ob * ca.mtimes(wL.T, ca.mtimes(ca.mtimes(ca.diag(LamL), D_LM), wM))
    dV26_G = dV26_D = ca.MX(0)
    if m:
        UU = ca.mtimes(S.U, S.U.T)
        cMM, _ = _cdiff(S.dM, S.dM)
        dV26_G = -2 * ob * ca.sum1(ca.sum2(UU * S.Gm * cMM * S.upM * ca.repmat(wM, 1, m)))
        dV26_D = -ob * ca.sum1(S.D * wM ** 2)
    neglected = ca.MX(0)
    if n and m:
        neglected = -ob * (ca.sum1(ca.mtimes(S.ex["g_LM"], wM))
                           + ca.sum1(ca.mtimes(S.ex["g_ML"], wL)))
    return dict(Gamma=Gamma, LamL=LamL, paper=dV25 + dV26_G + dV26_D, paper32=dV25 + dV26_D,
                neglected=neglected, G_term=dV26_G)


def _omega_terms(S, LamL) -> tuple:
    """The Omega matrix M (36), the Gamma bound (38) and the GFM damping term (45)."""
    n, m = S.n, S.m
    if not n:
        return ca.MX(0, 0), ca.MX(0), ca.MX(0, 0)
    D_L, D_LM = S.ex["D_L"], S.ex["D_LM"]
    LDL = ca.mtimes(ca.diag(LamL), D_L)
    Mmat = LDL + LDL.T
    if m:
        LDLM = ca.mtimes(ca.diag(LamL), D_LM)
        pen = ca.mtimes(ca.mtimes(LDLM, ca.diag(1 / S.D)), LDLM.T)
        Mmat = Mmat - pen / 2
        gfm_term = 2 * ca.mtimes(ca.diag(LamL), ca.diag(ca.sum2(D_LM))) - pen / 2
    else:
        gfm_term = ca.MX(n, n)
    Zabs = ca.sqrt(S.R ** 2 + S.X ** 2) * S.offL
    Iabs = ca.sqrt(S.Id ** 2 + S.Iq ** 2)
    Gb = ca.norm_2(ca.mtimes(Zabs, 2 * Iabs * ca.fabs(ca.sin((S.dL - S.dLs) / 2))))
    return Mmat, Gb, gfm_term


def _kinetic(S) -> tuple:
    """V_KL and V_KM, eq. (21): the kinetic terms of both energy functions."""
    V_KL = ca.sum1(S.ob / (2 * S.KI) * S.wL ** 2) if S.n else ca.MX(0)
    V_KM = ca.sum1(S.ob * S.J / 2 * S.wM ** 2) if S.m else ca.MX(0)
    return V_KL, V_KM


def _functions(S, V_PL, V_PM, vdot, kind: str) -> EnergyFunctions:
    """The Functions of V = V_KL + V_PL + V_KM + V_PM; ``vdot(gradV, pv)`` gives the V-dot
    outputs after the exact one (VDOT_NAMES[kind]); Omega (36) is the same for both kinds."""
    V_KL, V_KM = _kinetic(S)
    V = V_KL + V_PL + V_KM + V_PM
    gradV = ca.gradient(V, S.x)
    pv = _paper_vdot(S)
    Mmat, Gb, gfm_term = _omega_terms(S, pv["LamL"])
    ins = [S.x, S.ds, S.p, S.iref, S.net]
    nm = ["x", "ds", "p", "iref", "net"]
    Vf = ca.Function("V", ins, [V, V_KL, V_PL, V_KM, V_PM], nm,
                     ["V", "V_KL", "V_PL", "V_KM", "V_PM"])
    Vdotf = ca.Function("Vdot", ins, [ca.dot(gradV, S.xdot), *vdot(gradV, pv)], nm,
                        list(VDOT_NAMES[kind]))
    gradf = ca.Function("grad_V", ins, [gradV], nm, ["dVdx"])
    omegaf = ca.Function("omega", ins, [Mmat, pv["Gamma"], Gb, S.ex["D_L"], S.ex["D_LM"],
                                        gfm_term], nm,
                         ["M", "Gamma", "Gamma_bound", "D_L", "D_LM", "gfm_term"])
    return _angle_functions(S, Vf, ca.Function("M_x", ins, [Mmat], nm, ["M"]), gradf, Vdotf,
                            omegaf, kind)


def _build_energy(model: Model) -> EnergyFunctions:
    S = _energy_symbols(model)
    return _functions(S, _potential_L(S), _potential_M(S),
                      lambda gradV, pv: [pv["paper"], pv["paper32"], pv["neglected"],
                                         pv["G_term"]], "paper")


def _ray_potential(S, model: Model) -> tuple:
    """U(delta) = -int_0^1 F(delta^s + t e) . e dt, e = delta - delta^s, by Gauss-Legendre
    (RAY_NODES), split into the GFL rows and the GFM rows; F = mass * (the frequency rows
    of f at omega = 0), mass 1/K_I (GFL) and J (GFM), the masses of V_KL and V_KM."""
    n = S.n
    mass = ca.vertcat(1 / S.KI, S.J) if n and S.m else (1 / S.KI if n else S.J)
    e = S.xr[S.L.state("delta")] - S.ds[S.L.angle("delta")]
    t, w = np.polynomial.legendre.leggauss(RAY_NODES)
    U_L = U_M = ca.MX(0)
    for tk, wk in zip((t + 1) / 2, w / 2):
        F = _force(S, model, mass, S.ds[S.L.angle("delta")] + tk * e)
        if n:
            U_L -= wk * ca.dot(F[:n], e[:n])
        if S.m:
            U_M -= wk * ca.dot(F[n:], e[n:])
    return U_L, U_M, mass


def _build_tef(model: Model) -> EnergyFunctions:
    """The transient energy function (docs/method.md C18): V_KL + V_KM + U(delta) with U
    the ray integral of the accelerating terms; zero and stationary at the SEP."""
    S = _energy_symbols(model)
    N, ob = S.N, S.ob
    U_L, U_M, mass = _ray_potential(S, model)
    w = S.xr[S.L.state("omega")]
    F0 = _force(S, model, mass, S.xr[S.L.state("delta")])
    acc = _relative(S, S.xdot[N:])

    damping = ob * ca.dot(w, mass * acc - F0)               # the velocity-dependent terms

    def vdot(gradV, pv):
        path = ob * ca.dot(w, F0 + gradV[:N])                # F + grad U: the ray's error
        return [damping, path]

    fns = _functions(S, U_L, U_M, vdot, "tef")
    return replace(fns, damping=ca.Function("damping", [S.x, S.ds, S.p, S.iref, S.net],
                                            [damping], ["x", "ds", "p", "iref", "net"],
                                            ["damping"]))


def _relative(S, a):
    """Frequency derivatives relative to the centre of inertia's, a - (c'a) 1 (C23); as is
    with an infinite bus."""
    return coi_rule.relative(a, coi_rule.weights_all(S.pp["J"], S.n)) if S.coi else a


def _force(S, model: Model, mass, delta):
    """F(delta) = mass * (the frequency rows of f at rest): at omega = 0 with an infinite
    bus; with none (C23) at the SEP's frame frequency w_s (every device turning with the
    frame) and relative to the centre of inertia's acceleration, so F(delta^s) = 0."""
    N = S.N
    w0 = ca.DM.zeros(N) if not S.coi else ca.repmat(S.ds[model.layout.angle("w_s")], N, 1)
    return mass * _relative(S, model.f(ca.vertcat(delta, w0), S.p, S.iref, S.net)[N:])


def masses(p, n, m: int | None = None) -> np.ndarray:
    """The masses of the kinetic terms (21), 1/K_I per GFL then J per GFM (C18); ``n`` the
    model's Layout (or, with no limiters, the numbers of GFL and GFM)."""
    pp = split_params(np.asarray(p, float), n, m)
    return np.concatenate([1 / pp["KI"], pp["J"]])


def _angle_functions(S, Vf, M_x, gradf, Vdotf, omegaf, kind: str) -> EnergyFunctions:
    """Functions of the angles alone (omega = 0), for equilibria and the dOmega NLP."""
    N, ds, p, iref, net = S.N, S.ds, S.p, S.iref, S.net
    dl = ca.MX.sym("delta", N)
    x0 = ca.vertcat(dl, ca.DM.zeros(N))
    names = ["delta", "ds", "p", "iref", "net"]
    Vd = Vf(x0, ds, p, iref, net)[0]
    V_delta = ca.Function("V_delta", [dl, ds, p, iref, net], [Vd], names, ["V"])
    # built now only while small: the symbolic Hessian took 5.6 s at 200 inverters; larger
    # models difference the gradient instead (EnergyFunction.hess_V_delta)
    hess_V_delta = (ca.Function("hess_V_delta", [dl, ds, p, iref, net],
                                [ca.hessian(Vd, dl)[0]], names, ["H"])
                    if N <= HESSIAN_MAX_N else None)
    # M from a single-output Function: differentiating omegaf would also differentiate the
    # Gamma bound, a 2-norm that is not differentiable at the SEP (NaN Hessians)
    M_delta = ca.Function("M_delta", [dl, ds, p, iref, net], [M_x(x0, ds, p, iref, net)],
                          names, ["M"])
    return EnergyFunctions(V=Vf, Vdot=Vdotf, grad_V=gradf, omega=omegaf, V_delta=V_delta,
                           M_delta=M_delta, hess_V_delta=hess_V_delta, kind=kind)


@dataclass(frozen=True)
class EnergyFunction:
    """The energy function of one model bound to one SEP (post-fault network and parameters)."""

    model: Model
    sep: Equilibrium
    fns: EnergyFunctions

    # ----- bound evaluations ------------------------------------------------------------
    @cached_property
    def bound(self):
        """The trailing arguments (ds, p, iref, net) every Function of ``fns`` takes after the
        state, bound to this SEP: converted to casadi.DM once (large networks: big speed-up).
        Call ``E.fns.V(x, *E.bound)`` or ``model.many(E.fns.V, X, *E.bound)``."""
        return tuple(ca.DM(v) for v in (self.ds, self.sep.p, self.sep.iref, self.sep.net))

    @cached_property
    def ds(self) -> np.ndarray:
        """The Functions' ``ds``: the SEP's angles, and its frame frequency w_s when there is
        no infinite bus (C23)."""
        return energy_reference(self.model, self.sep)

    def _args(self, x):
        return (np.asarray(x, dtype=float), *self.bound)

    def V(self, x) -> float:
        return float(self.fns.V(*self._args(x))[0])

    def parts(self, x) -> dict[str, float]:
        out = self.fns.V(*self._args(x))
        return {k: float(v) for k, v in zip(("V", "V_KL", "V_PL", "V_KM", "V_PM"), out)}

    def V_delta(self, delta) -> float:
        return float(self.fns.V_delta(delta, *self.bound))

    def Vdot(self, x) -> dict[str, float]:
        out = self.fns.Vdot(*self._args(x))
        return {k: float(v) for k, v in zip(VDOT_NAMES[self.fns.kind], out)}

    def hess_V_delta(self, delta) -> np.ndarray:
        """d2V/ddelta2 at omega = 0: by AD up to HESSIAN_MAX_N inverters, above by central
        differences of the exact gradient (2N points, one batched call; error ~1e-8)."""
        if self.fns.hess_V_delta is not None:
            return np.asarray(self.fns.hess_V_delta(delta, *self.bound))
        if self.fns.kind == "tef" and not self.model.coi and \
                np.array_equal(np.asarray(delta, float), self.sep.delta):
            # at the SEP the tef's Hessian is the symmetrised stiffness (C18), one Jacobian
            # of f: the 2N gradients of the ray integral were 25 s at 393 devices
            return self._tef_stiffness()
        N = self.model.N
        h = 1e-5
        d = np.asarray(delta, float)
        X = np.zeros((2 * N, 2 * N))
        X[:, :N] = d
        X[:N, :N] += h * np.eye(N)
        X[N:, :N] -= h * np.eye(N)
        G = self.model.many(self.fns.grad_V, X, *self.bound)[0][:, :N, 0]
        H = (G[:N] - G[N:]) / (2 * h)
        return (H + H.T) / 2

    @cached_property
    def sep_min_curvature(self) -> float:
        """Smallest eigenvalue of d2V/ddelta2 at the SEP (> 0: a strict local minimum in the
        angles). For the tef that Hessian is -sym(dF/ddelta) (C18), read off one Jacobian
        of f; for the paper's V it is the Hessian of V(delta, 0)."""
        if self.fns.kind != "tef":
            return float(np.linalg.eigvalsh(self.hess_V_delta(self.sep.delta))[0])
        K = self._tef_stiffness()
        if self.model.coi:
            T = angle_plane_basis(self.model, self.sep.p)
            K = T.T @ K @ T
        return float(np.linalg.eigvalsh(K)[0])

    def _tef_stiffness(self) -> np.ndarray:
        """-sym(m o dF/ddelta) at the SEP: the tef's Hessian in the angles there (C18);
        with no infinite bus of the relative accelerations (C23)."""
        m, N, s = self.model, self.model.N, self.sep
        A = np.asarray(m.jac_x(s.x, s.p, s.iref, s.net))[N:, :N]
        if m.coi:                         # relative accelerations, on the hyperplane (C23)
            c = angle_weights(m, s.p)
            A = A - np.outer(np.ones(N), c @ A)
        K = -masses(s.p, m.layout)[:, None] * A
        return (K + K.T) / 2

    def M(self, delta) -> np.ndarray:
        return np.asarray(self.fns.M_delta(delta, *self.bound))

    def lambda_min(self, delta) -> float:
        """Smallest eigenvalue of M(delta); +inf when there is no GFL (Omega is everything)."""
        if self.model.n == 0:
            return float("inf")
        lam = np.linalg.eigvalsh(self.M(delta))
        if not np.all(np.isfinite(lam)):
            raise NumericalError("M(delta) has non-finite eigenvalues")
        return float(lam[0])

    # ----- batched evaluations (one mapped call per chunk of points) ---------------------
    def _many(self, name: str, deltas) -> np.ndarray:
        return self.model.many(getattr(self.fns, name), deltas, *self.bound)[0]

    def V_delta_many(self, deltas) -> np.ndarray:
        """V(delta_k, 0) for every row of ``deltas``."""
        return self._many("V_delta", deltas)[:, 0, 0]

    def lambda_min_many(self, deltas) -> np.ndarray:
        """lambda_min(M(delta_k)) for every row of ``deltas`` (+inf without GFL)."""
        deltas = np.atleast_2d(np.asarray(deltas, dtype=float))
        if self.model.n == 0:
            return np.full(deltas.shape[0], np.inf)
        lam = np.linalg.eigvalsh(self._many("M_delta", deltas))[:, 0]
        if not np.all(np.isfinite(lam)):
            raise NumericalError("M(delta) has non-finite eigenvalues")
        return lam

    def in_omega(self, delta) -> bool:
        return self.lambda_min(delta) > 0

    def omega_terms(self, x) -> dict[str, np.ndarray]:
        out = self.fns.omega(*self._args(x))
        d = {k: np.asarray(v) for k, v in zip(("M", "Gamma", "Gamma_bound", "D_L", "D_LM",
                                               "gfm_term"), out)}
        d["Gamma_bound"] = float(d["Gamma_bound"].item())
        return d

    def r_max(self, x) -> float:
        """r_max = 2 ||Gamma|| / lambda_min(M) (37); inf outside Omega."""
        t = self.omega_terms(x)
        if self.model.n == 0:
            return 0.0
        lam = float(np.linalg.eigvalsh(t["M"])[0])
        g = float(np.linalg.norm(t["Gamma"]))
        if g == 0.0:
            return 0.0
        return 2 * g / lam if lam > 0 else float("inf")

    def gfm_term_min_eig(self, x) -> float:
        """Smallest eigenvalue of the symmetric part of the GFM damping term (45)."""
        T = self.omega_terms(x)["gfm_term"]
        if T.size == 0:
            return float("inf")
        return float(np.linalg.eigvalsh((T + T.T) / 2)[0])

    def pll_ratio_bound(self, delta=None) -> float:
        """Upper bound on lambda = K_P/K_I from (49) at ``delta`` (default: the SEP).

        With Lambda_L = omega_b * lambda * I (eq. 29), (48) gives
        lambda < 2 / (omega_b * lambda_max((D_L + D_L^T)^{-1} D_LM D_M^{-1} D_LM^T)).
        """
        n, m = self.model.n, self.model.m
        if n == 0 or m == 0:
            return float("inf")
        d = self.sep.delta if delta is None else np.asarray(delta)
        x = np.concatenate([d, np.zeros(n + m)])
        t = self.omega_terms(x)
        DL, DLM = t["D_L"], t["D_LM"]
        Dm = self.sep.p[self.model.layout.param("gfm.D")]
        S = DL + DL.T
        P = DLM @ np.diag(1 / Dm) @ DLM.T
        import scipy.linalg as sla
        try:
            lam = sla.eigh(P, S, eigvals_only=True)
        except np.linalg.LinAlgError:
            return float("nan")     # D_L + D_L^T not positive definite: the bound does not apply
        lmax = float(lam[-1])
        return 2.0 / (self.model.omega_b * lmax) if lmax > 0 else float("inf")


def energy_function(model: Model, sep: Equilibrium, fns: EnergyFunctions | None = None,
                    kind: str | None = None) -> EnergyFunction:
    """Energy function ``kind`` (ENERGY_KINDS; None: the default) of ``model`` around
    ``sep`` (pass ``fns`` to reuse a build; its kind then wins)."""
    n, m = model.n, model.m
    kind = fns.kind if fns is not None else check_kind(kind)
    if model.coi and kind == "paper":
        model.require_infinite_bus("the paper's V (its terms are written against the "
                                   "infinite bus)", PAPER_HINT)
    if n and m:
        D = sep.p[model.layout.param("gfm.D")]
        if np.any(D <= 0):
            zero = ", ".join(f"{g.name} (D = {d:g})" for g, d in zip(model.case.gfm, D)
                             if d <= 0)
            raise ParameterError(f"the damping region Omega (36) needs D > 0 for every GFM "
                                 f"inverter and machine (D_M^-1 enters M); undamped: {zero}. "
                                 f"Give them a damping (--set sgN.D=... for machine N, "
                                 f"gfm.D for inverters; for PSS/E data 'energyfn case new "
                                 f"--damping dampers' takes it from the damper windings, "
                                 f"docs/method.md C24); energyfn simulate and the simulated "
                                 f"CCT work without it")
    return EnergyFunction(model=model, sep=sep, fns=fns or build_energy(model, kind))


def energy_reference(model: Model, sep: Equilibrium) -> np.ndarray:
    """The reference ``ds`` the energy Functions take: the SEP's angles, with the frame
    frequency w_s appended when there is no infinite bus (docs/method.md C23)."""
    if not model.coi:
        return sep.delta
    return np.append(sep.delta, sep.x[model.N])


def angle_weights(model: Model, p) -> np.ndarray:
    """c (N,): c'delta is the centre of inertia of the angles (0 on GFL, J / sum J)."""
    J = model.layout.split(np.asarray(p, float))["J"]
    return coi_rule.angle_weights(J, model.n)


def angle_plane_basis(model: Model, p) -> np.ndarray:
    """T (N x N-1) with range the angle hyperplane c'delta = 0 (C19): the angle block of
    :func:`energyfn.equilibria.coi_basis`."""
    N = model.N
    return coi_basis(model, np.asarray(p, float))[0][:N, :N - 1]


def stability_index(V_tc: float, V_cr: float) -> float:
    """mu = (V_cr - V_tc) / V_cr (41)."""
    if not np.isfinite(V_tc) or not np.isfinite(V_cr):
        raise NumericalError(f"stability index of non-finite energies V_tc={V_tc}, V_cr={V_cr}")
    if V_cr <= 0:
        raise NumericalError(f"V_cr = {V_cr} <= 0: no certificate")
    return (V_cr - V_tc) / V_cr
