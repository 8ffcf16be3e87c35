"""The CasADi model of the Kron-reduced mixed GFL/GFM system (paper eqs. 10-20).

States ``x = [delta_L (n), delta_M (m), omega_L (n), omega_M (m)]`` (omega = per-unit
frequency deviation, delta' = omega_b * omega). Inputs of every Function:

* ``x``     the state,
* ``p``     the Table I parameters ``[gfl P, Q, KP, KI | gfm P, U, J, D | slack U]``, then,
            with current-limited GFM inverters their ``i_max`` (C20), with ride-through GFL
            inverters their ``i_max``, ``k_q``, ``v_th`` (C21), and last the mode flags of
            both (GFM limiters, then GFL ride-through),
* ``iref``  the GFL current references ``[I_d (n), I_q (n)]`` (fixed by the SEP, docs/method.md C3),
* ``net``   the reduced network matrices of eq. (11), flattened (``ReducedNetwork.vector``).

Everything is symbolic in all four, so one build serves every parameter value and every
network variant (pre-fault, fault-on, post-fault). The dynamics are written in phasor /
matrix form (O(n) trig calls, dense matrix products); the paper's expanded scalar terms
(eqs. 12, 14-19) are built separately for the energy analysis and for tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ..data.case import LIMIT_PARAMS, RIDE_THROUGH_PARAMS, Case, \
    parse_param_key
from ..errors import ParameterError
from .layout import Layout
from . import coi as coi_rule
from ..network.reduction import ReducedNetwork, network_shapes, network_vector_size, reduce


# --------------------------------------------------------------------------------------
# small complex helpers on (re, im) pairs of MX
# --------------------------------------------------------------------------------------
def _cmatvec(A, x):
    (Ar, Ai), (xr, xi) = A, x
    return (ca.mtimes(Ar, xr) - ca.mtimes(Ai, xi), ca.mtimes(Ar, xi) + ca.mtimes(Ai, xr))


def _cscale(A, s):
    """Complex column vector A times a real or complex scalar/vector s (elementwise)."""
    (Ar, Ai) = A
    if isinstance(s, tuple):
        sr, si = s
        return (Ar * sr - Ai * si, Ar * si + Ai * sr)
    return (Ar * s, Ai * s)


def _cadd(*terms):
    return (sum(t[0] for t in terms[1:]) + terms[0][0], sum(t[1] for t in terms[1:]) + terms[0][1])


def _cneg(a):
    return (-a[0], -a[1])


def unpack_network(net, n: int, m: int) -> dict[str, tuple]:
    """Split the flattened network vector into (re, im) pairs of matrices (column-major)."""
    out, k = {}, 0
    for name, r, c in network_shapes(n, m):
        pr = ca.reshape(net[k:k + r * c], r, c)
        k += r * c
        pi = ca.reshape(net[k:k + r * c], r, c)
        k += r * c
        out[name] = (pr, pi)
    return out


@dataclass(frozen=True)
class Symbols:
    """The symbolic inputs and central expressions, shared with the energy module."""

    x: ca.MX
    p: ca.MX
    iref: ca.MX
    net: ca.MX
    xdot: ca.MX
    u_d: ca.MX
    u_q: ca.MX
    P_M: ca.MX
    parts: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Model:
    """Immutable model of one case; its CasADi Functions are built once by :func:`build_model`."""

    case: Case
    n: int
    m: int
    omega_b: float
    state_names: tuple[str, ...]
    param_names: tuple[str, ...]
    p0: np.ndarray
    network: ReducedNetwork
    net0: np.ndarray
    sym: Symbols
    f: ca.Function            # (x, p, iref, net) -> xdot
    jac_x: ca.Function        # (x, p, iref, net) -> df/dx
    jac_p: ca.Function        # (x, p, iref, net) -> df/dp
    outputs: ca.Function      # (x, p, iref, net) -> u_d, u_q, |u_L|, P_M, i_M (re, im), u_L (re, im)
    expanded: ca.Function     # (x, p, iref, net) -> the paper's terms (12, 14-19)
    sep_residual: ca.Function  # (z, p, net) -> r, dr/dz with z = [delta, I_d, I_q]
    eq_residual: ca.Function   # (delta, p, iref, net) -> [u_q; P_ref - P_M], its Jacobian
    # memo of objects derived from the symbolic model (energy Functions, integrators); shared
    # by every with_params copy, since parameters are inputs and the structure is the same
    memo: dict = field(default_factory=dict, compare=False, repr=False)
    # current-limited GFM inverters (indices into the GFM list, docs/method.md C20, C22) and
    # ride-through GFL inverters (into the GFL list, C21): their settings and mode flags
    # close p; ``limiter`` gives (the margin of each mode flag, |i_M| of every GFM,
    # [i_d; i_q] of every GFL, the GFM limiters' fixed-point residual)
    limited: tuple[int, ...] = ()
    ride_through: tuple[int, ...] = ()
    limiter: ca.Function | None = None
    f_idle: ca.Function | None = None   # f with no limiter acting (the unlimited equations,
    #                                     a lighter graph): what the simulator integrates then
    layout: Layout | None = None        # every block of x, p, iref, z and [T, p, iref, net]

    @property
    def N(self) -> int:
        return self.n + self.m

    @property
    def nx(self) -> int:
        return 2 * (self.n + self.m)

    @property
    def coi(self) -> bool:
        """No infinite bus: angles in the centre-of-inertia frame (docs/method.md C19)."""
        return not self.case.slack.infinite

    @property
    def switching(self) -> bool:
        """Any current limiter (GFM, C20) or ride-through (GFL, C21): the model switches
        between modes, the flags of p (:attr:`sl_mode`)."""
        return bool(self.limited or self.ride_through)

    @property
    def n_modes(self) -> int:
        """Mode flags: one per limited GFM, then one per ride-through GFL."""
        return len(self.limited) + len(self.ride_through)

    def switch_names(self) -> list[str]:
        """The inverter of each mode flag, in flag order."""
        return [self.case.gfm[k].name for k in self.limited] + \
            [self.case.gfl[k].name for k in self.ride_through]

    def require_infinite_bus(self, what: str, hint: str | None = None) -> None:
        """:meth:`Case.require_infinite_bus` of the model's case."""
        self.case.require_infinite_bus(what, hint)

    def require_unlimited(self, what: str) -> None:
        """Refuse ``what`` (a derivative through the trajectory) with current limiters: their
        switches are not differentiated (docs/method.md C20)."""
        if self.switching:
            names = ", ".join(self.switch_names())
            raise ParameterError(f"{what} is not available with current limiters ({names} "
                                 f"have i_max): the limiter switches are not differentiated "
                                 f"(docs/method.md C20, C21)")

    # slices of x (:meth:`Layout.state`)
    @property
    def sl_dL(self):
        return self.layout.state("delta_L")

    @property
    def sl_dM(self):
        return self.layout.state("delta_M")

    @property
    def sl_wL(self):
        return self.layout.state("omega_L")

    @property
    def sl_wM(self):
        return self.layout.state("omega_M")

    def with_params(self, overrides: dict) -> "Model":
        """The same model (same CasADi Functions, no rebuild) with other nominal parameters."""
        case = self.case.with_params(overrides)
        self._same_limiters(case)
        return replace(self, case=case, p0=self.layout.values(case))

    def _same_limiters(self, case: Case) -> None:
        if limited_gfm(case) != self.limited or \
                _ride_through_structure(case) != _ride_through_structure(self.case):
            raise ParameterError(f"the current-limited inverters differ from the model's "
                                 f"({[g.name for g in case.gfm if g.limited]} and "
                                 f"{[g.name for g in case.gfl if g.ride_through]} against "
                                 f"{self.switch_names()}, or a GFL's priority or rating): "
                                 f"the limiter is part of the model's structure; build a new "
                                 f"model (docs/method.md C20, C21)")

    def f_mode(self, mode) -> ca.Function:
        """f in one fixed mode (a tuple of bools over the limited GFMs, then the ride-through
        GFLs): the same equations as f with those flags, a lighter graph (one fixed-point
        pass while one GFM limits, no masks), built once per mode and memoised."""
        key = tuple(bool(v) for v in mode)
        if not any(key):
            return self.f_idle

        def build():
            L = self.layout
            x = ca.MX.sym("x", L.n_x)
            p = ca.MX.sym("p", L.n_p)
            iref = ca.MX.sym("iref", L.n_iref)
            net = ca.MX.sym("net", self.net0.size)
            xd = _dynamics(self.case, L, x, p, iref, net, key)["xdot"]
            return ca.Function("f_mode", [x, p, iref, net], [xd], ["x", "p", "iref", "net"],
                               ["xdot"])
        return lru_memo(self.memo, "f_mode", key, build, 2 ** min(self.n_modes, 8))

    @property
    def sl_limit(self):
        """Slice of p holding the i_max of the limited GFM inverters."""
        return self.layout.param("gfm.i_max")

    def sl_rt(self, what: str):
        """Slice of p holding the ride-through GFLs' ``i_max``, ``k_q`` or ``v_th`` (C21)."""
        return self.layout.param(f"gfl.{what}")

    @property
    def sl_mode(self):
        """Slice of p holding the mode flags (GFM limiter: 0 voltage source, 1 current
        limited; GFL: 0 fixed references, 1 riding through); 0 in every p a model hands
        out, set only by the simulator (C20, C21)."""
        return self.layout.param("mode")

    def with_case(self, case: Case) -> "Model":
        """The same CasADi Functions for another case of the same structure (same numbers of
        GFL and GFM inverters): e.g. scaled loads or another network. No rebuild."""
        if (case.n, case.m, case.base.omega_b, case.slack.kind) != \
                (self.n, self.m, self.omega_b, self.case.slack.kind):
            raise ParameterError(f"with_case needs {self.n} GFL, {self.m} GFM, omega_b = "
                                 f"{self.omega_b} and a slack of kind {self.case.slack.kind}; "
                                 f"got {case.n}, {case.m}, {case.base.omega_b}, "
                                 f"{case.slack.kind}")
        self._same_limiters(case)
        network = reduce(case)
        return replace(self, case=case, p0=self.layout.values(case), network=network,
                       net0=network.vector())

    def param_index(self, key: str) -> list[int]:
        """Indices into ``p`` of a key such as ``gfm.D``, ``gfl2.KI`` or ``slack.U``."""
        out = []
        for kind, i, attr in parse_param_key(key, self.n, self.m):
            name = "slack.U" if kind == "slack" else f"{kind}{i + 1}.{attr}"
            if attr == "i_max_rated":
                raise ParameterError(f"{key!r}: the model's parameter is {kind}.i_max (p.u. "
                                     f"on S_base); i_max_rated is a case key (C20, C21)")
            if attr in LIMIT_PARAMS + RIDE_THROUGH_PARAMS and name not in self.param_names:
                dev = (self.case.gfl if kind == "gfl" else self.case.gfm)[i]
                if len(key.split(".")[0]) > 3:      # numbered: that inverter has no limiter
                    raise ParameterError(f"{key!r}: {dev.name} has no current limit in this "
                                         f"model; give i_max in the case (C20, C21)")
                continue
            out.append(self.param_names.index(name))
        if not out:
            raise ParameterError(f"{key!r}: no {key.split('.')[0][:3].upper()} inverter of "
                                 f"this model has a current limit")
        return out

    def params(self, overrides: dict | None = None) -> np.ndarray:
        """The nominal parameter vector, with optional ``{key: value or list}`` overrides."""
        p = self.p0.copy()
        for key, val in (overrides or {}).items():
            idx = self.param_index(key)
            vals = np.broadcast_to(np.asarray(val, dtype=float), (len(idx),)) \
                if np.ndim(val) == 0 else np.asarray(val, dtype=float)
            if vals.shape != (len(idx),):
                raise ParameterError(f"{key} expects {len(idx)} values, got {val!r}")
            p[idx] = vals
        return p

    def network_vector(self, fault=None) -> np.ndarray:
        """Flattened reduced network of the case with ``fault`` applied (None: pre-fault)."""
        return reduce(self.case, fault).vector()

    def many(self, fn: ca.Function, X, *consts, expand: bool | None = None
             ) -> list[np.ndarray]:
        """:func:`evaluate_many` of ``fn`` at every row of ``X``, SX-expanded while the model is
        small (``MAP_EXPAND_MAX_N``; ``expand=False`` for Functions that cannot be expanded),
        MX above (faster there, and cheap to build); maps of at most 16 points above 100
        inverters (a 64-point map took 4.3 s to build at 393)."""
        if expand is None:
            expand = self.N <= MAP_EXPAND_MAX_N
        return evaluate_many(self.memo, fn, X, *consts, expand=expand,
                             chunk=MAP_CHUNK if self.N <= 100 else 16)

    def eval_f(self, x, p=None, iref=None, net=None) -> np.ndarray:
        return np.asarray(self.f(x, self.p0 if p is None else p, iref,
                                 self.net0 if net is None else net)).ravel()


def limited_gfm(case: Case) -> tuple[int, ...]:
    """Indices of the GFM inverters with a finite current limit (docs/method.md C20)."""
    return tuple(k for k, g in enumerate(case.gfm) if g.limited)


def ride_through_gfl(case: Case) -> tuple[int, ...]:
    """Indices of the GFL inverters with a current limit, hence ride-through (C21)."""
    return tuple(k for k, g in enumerate(case.gfl) if g.ride_through)


def _ride_through_structure(case: Case) -> tuple:
    """What of the limiters is fixed in the expressions: the GFMs' limiting method and its
    constants; which GFLs ride through, their priorities and the rated current k_q is on."""
    return tuple((k, case.gfm[k].limiting, case.gfm[k].vi_threshold, case.gfm[k].vi_xr)
                 for k in limited_gfm(case)) + \
        tuple((k, case.gfl[k].priority, case.gfl[k].i_n(case.base.S_base))
              for k in ride_through_gfl(case))


def gfm_limiting(case: Case) -> str:
    """How the case's limited GFMs keep i_max: "saturation" (C20) or "virtual_impedance"
    (C22); one method per case."""
    return next((case.gfm[k].limiting for k in limited_gfm(case)), "saturation")


def _param_names(n: int, m: int, limited: tuple[int, ...] = (),
                 rt: tuple[int, ...] = ()) -> tuple[str, ...]:
    """The names of p's entries (:attr:`Layout.param_names`)."""
    return Layout.build(n, m, limited, rt).param_names


def _state_names(n: int, m: int) -> tuple[str, ...]:
    return Layout.build(n, m).state_names


def model_layout(case: Case) -> Layout:
    """The layout of the model of ``case`` (its limiters, C20, C21; its frame, C19)."""
    return Layout.build(case.n, case.m, limited_gfm(case), ride_through_gfl(case),
                        not case.slack.infinite)


def _p_from_case(case: Case) -> np.ndarray:
    return model_layout(case).values(case)


def split_params(p, n, m: int | None = None) -> dict:
    """The Table I blocks of p by their equation names (:meth:`Layout.split`); ``n`` a
    Layout, or the numbers of GFL and GFM of a model with no limiters."""
    layout = n if isinstance(n, Layout) else Layout.build(n, m)
    return layout.split(p)


def _phasor_equations(dL, dM, wL, wM, pp, Id, Iq, nt, omega_b, w_frame=None):
    """u_L, u_d, u_q, du_q/dt and the GFM current/power in phasor (matrix) form; the angles
    are measured in a frame turning at ``w_frame`` (None: nominal frequency)."""
    cL, sL = ca.cos(dL), ca.sin(dL)
    cM, sM = ca.cos(dM), ca.sin(dM)
    U, Ug = pp["U_M"], pp["U_g"]
    iL = (Id * cL - Iq * sL, Id * sL + Iq * cL)              # I e^{j delta_L}
    uM = (U * cM, U * sM)                                     # U e^{j delta_M}
    # u_L = Z i_L - K_LM u_M - K_Lg u_g                        (eq. 10 text / 11a)
    uL = _cadd(_cmatvec(nt["Z"], iL), _cneg(_cmatvec(nt["K_LM"], uM)),
               _cneg(_cscale(nt["K_Lg"], Ug)))
    u_d = cL * uL[0] + sL * uL[1]
    u_q = cL * uL[1] - sL * uL[0]
    # d/dt u_L with d/dt e^{j delta} = j delta' e^{j delta} (U_g piecewise constant)
    if w_frame is None:                  # an infinite bus fixes the frame (the paper's case)
        dL_dot, dM_dot = omega_b * wL, omega_b * wM
    else:
        dL_dot, dM_dot = omega_b * (wL - w_frame), omega_b * (wM - w_frame)
    jiL = (-iL[1] * dL_dot, iL[0] * dL_dot)
    juM = (-uM[1] * dM_dot, uM[0] * dM_dot)
    duL = _cadd(_cmatvec(nt["Z"], jiL), _cneg(_cmatvec(nt["K_LM"], juM)))
    du_q = -dL_dot * u_d + (cL * duL[1] - sL * duL[0])
    # i_M = K_ML i_L + Y_M~ u_M + Y_Mg~ u_g                    (eq. 11b)
    iM = _cadd(_cmatvec(nt["K_ML"], iL), _cmatvec(nt["Y_Mt"], uM), _cscale(nt["Y_Mgt"], Ug))
    i_Md = cM * iM[0] + sM * iM[1]
    i_Mq = cM * iM[1] - sM * iM[0]
    P_M = U * i_Md
    return dict(uL=uL, u_d=u_d, u_q=u_q, du_q=du_q, iM=iM, i_Md=i_Md, i_Mq=i_Mq, P_M=P_M,
                uM=uM, cs_L=(cL, sL))


LIMIT_ITERATIONS = 10         # fixed-point passes for GFM limiters acting at once (C20)


def _driving_point(Yr, Yi, a):
    """S_k = Y_kk - Y_k,o Y_oo^-1 Y_o,k per limited-capable GFM k, o the other GFMs limiting
    (mode flags a): the admittance GFM k sees with those held at their currents. Masked so
    that it is one expression for every mode: B = D Y D + (I - D), D = diag(a, a_k = 0)."""
    nl = Yr.shape[0]
    sr, si = [], []
    for k in range(nl):
        e = ca.DM.ones(nl, 1)
        e[k] = 0
        D = ca.diag(a * e)
        Br = ca.mtimes([D, Yr, D]) + ca.DM.eye(nl) - D
        Bi = ca.mtimes([D, Yi, D])
        rhs = ca.vertcat(ca.mtimes(D, Yr[:, k]), ca.mtimes(D, Yi[:, k]))
        X = ca.solve(ca.blockcat([[Br, -Bi], [Bi, Br]]), rhs, "symbolicqr", {})
        Xr, Xi = X[:nl], X[nl:]
        rowr, rowi = ca.mtimes(Yr[k, :], D), ca.mtimes(Yi[k, :], D)
        sr.append(Yr[k, k] - (ca.mtimes(rowr, Xr) - ca.mtimes(rowi, Xi)))
        si.append(Yi[k, k] - (ca.mtimes(rowr, Xi) + ca.mtimes(rowi, Xr)))
    return ca.vertcat(*sr), ca.vertcat(*si)


def _with_gfm_deviation(ph: dict, dl, lim: tuple[int, ...], nt, m: int) -> dict:
    """The phasor quantities with the bus voltages of the GFMs ``lim`` moved from their
    setpoints by Delta = ``dl`` (re, im): i_M = i_set + Y~_:,A Delta, u_L less K_LM,:,A Delta,
    P_M = Re(u_M conj(i_M)) (eq. 11; a limiter, C20, or a virtual impedance, C22)."""
    A_ = list(lim)
    sel = ca.DM.zeros(m, len(lim))
    for j, k in enumerate(lim):
        sel[k, j] = 1.0
    Yr, Yi = nt["Y_Mt"]
    uM = _cadd(ph["uM"], (ca.mtimes(sel, dl[0]), ca.mtimes(sel, dl[1])))
    iM = _cadd(ph["iM"], _cmatvec((Yr[:, A_], Yi[:, A_]), dl))
    out = dict(ph, uM=uM, iM=iM, P_M=uM[0] * iM[0] + uM[1] * iM[1])
    if ph["uL"][0].shape[0]:
        KLM = nt["K_LM"]
        uL = _cadd(ph["uL"], _cneg(_cmatvec((KLM[0][:, A_], KLM[1][:, A_]), dl)))
        cL, sL = ph["cs_L"]
        out.update(uL=uL, u_d=cL * uL[0] + sL * uL[1], u_q=cL * uL[1] - sL * uL[0])
    return out


def _current_limit(ph: dict, imax, a, lim: tuple[int, ...], nt, m: int, fixed: bool):
    """The phasor quantities with the GFM inverters ``lim`` current-limited where their mode
    flag a is 1 (docs/method.md C20; ``fixed``: a is numbers, one fixed mode).

    A limited GFM k injects c_k = i_max r_k/|r_k|, r_k its reference current: the current its
    setpoint U e^{j delta_k} would draw with the other limiting GFMs held at their currents,
    r_k = i_k - S_k Delta_k (S_k: :func:`_driving_point`), so a limiter releases (|r_k| =
    i_max) with no jump in the currents. Its bus voltage deviates from the setpoint by Delta_k, with
    (1 - a_k) Delta_k + a_k [(Y~ Delta)_k - (c_k - i_set,k)] = 0 (i_set: every GFM at its
    setpoint, eq. 11b): linear in Delta for given c. For an unlimited GFM r_k is its actual
    current. c depends on Delta when several limit at once: LIMIT_ITERATIONS fixed-point
    passes (exact in one when one limits). a = 0 gives Delta = 0 exactly, the unlimited
    model. du_q/dt is left to the caller (:func:`_dynamics`, by AD)."""
    nl, A_ = len(lim), list(lim)
    iMr, iMi = ph["iM"]
    ir, ii = iMr[A_], iMi[A_]
    Yr, Yi = nt["Y_Mt"]
    YAr, YAi = Yr[A_, A_], Yi[A_, A_]
    da, db = ca.diag(a), ca.diag(1 - a)
    M = ca.blockcat([[db + ca.mtimes(da, YAr), -ca.mtimes(da, YAi)],
                     [ca.mtimes(da, YAi), db + ca.mtimes(da, YAr)]])

    sr, si = _driving_point(YAr, YAi, a)

    def reference(dr, di):          # r = i - S Delta, on the limited-capable GFMs
        rr = ir + ca.mtimes(YAr, dr) - ca.mtimes(YAi, di) - (sr * dr - si * di)
        ri = ii + ca.mtimes(YAr, di) + ca.mtimes(YAi, dr) - (sr * di + si * dr)
        return rr, ri, ca.sqrt(rr ** 2 + ri ** 2)

    dr = di = ca.DM.zeros(nl, 1)
    passes = 1 if nl == 1 or (fixed and float(ca.sum1(a)) <= 1) else LIMIT_ITERATIONS
    for _ in range(passes):
        rr, ri, mag = reference(dr, di)
        safe = ca.fmax(mag, 1e-300)
        d = ca.solve(M, ca.vertcat(a * (imax * rr / safe - ir), a * (imax * ri / safe - ii)),
                     "symbolicqr", {})
        dr, di = d[:nl], d[nl:]
    rr, ri, mag = reference(dr, di)
    out = _with_gfm_deviation(ph, (dr, di), lim, nt, m)
    iM = out["iM"]
    i_abs = ca.sqrt(iM[0] ** 2 + iM[1] ** 2)
    # fixed-point residual: how far the limited currents are from i_max r/|r| (0 when exact)
    ia = ca.sqrt((iM[0][A_] - a * imax * rr / ca.fmax(mag, 1e-300)) ** 2
                 + (iM[1][A_] - a * imax * ri / ca.fmax(mag, 1e-300)) ** 2)
    return out, [mag, i_abs, ca.mmax(a * ia)]


def expanded_terms(dL, dM, pp, Id, Iq, nt) -> dict:
    """The paper's expanded terms, eqs. (12)-(19), as matrices over (i, j).

    Built from the scalar formulas of the paper (vectorised with outer products), kept apart
    from the phasor model so that each checks the other.
    """
    n = dL.shape[0]
    m = dM.shape[0]
    R, X = nt["Z"]
    KLMr, KLMi = nt["K_LM"]
    KLgr, KLgi = nt["K_Lg"]
    KMLr, KMLi = nt["K_ML"]
    Gm, Bm = nt["Y_Mt"]
    Gmg, Bmg = nt["Y_Mgt"]
    U, Ug = pp["U_M"], pp["U_g"]
    cL, sL, cM, sM = ca.cos(dL), ca.sin(dL), ca.cos(dM), ca.sin(dM)
    # cos/sin of differences via outer products: cos(a_i - b_j) = c_i c_j + s_i s_j
    def cdiff(ca_, sa_, cb, sb):
        return ca.mtimes(ca_, cb.T) + ca.mtimes(sa_, sb.T), ca.mtimes(sa_, cb.T) - ca.mtimes(ca_, sb.T)
    cLL, sLL = cdiff(cL, sL, cL, sL)
    cLM, sLM = cdiff(cL, sL, cM, sM)
    cMM, sMM = cdiff(cM, sM, cM, sM)
    cML, sML = cdiff(cM, sM, cL, sL)
    offL = 1 - ca.DM.eye(n)
    offM = 1 - ca.DM.eye(m)
    IdR = ca.repmat(Id.T, n, 1)
    IqR = ca.repmat(Iq.T, n, 1)
    A = R * IqR + X * IdR                                        # (15a)
    B = R * IdR - X * IqR
    Um_row = ca.repmat(U.T, n, 1)
    gL = ca.diag(X) * Id + ca.diag(R) * Iq - Ug * (KLgi * cL - KLgr * sL)     # (16a)
    gLL = (B * sLL - A * cLL) * offL
    gLM = Um_row * (KLMi * cLM - KLMr * sLM)
    dLs = -Ug * (KLgi * sL + KLgr * cL)                          # (16b)
    dLL = (A * sLL + B * cLL) * offL
    dLM = -Um_row * (KLMi * sLM + KLMr * cLM)
    D_L = ca.diag(dLs + ca.sum2(dLL) + ca.sum2(dLM)) - dLL       # (19c)
    IdRm = ca.repmat(Id.T, m, 1)
    IqRm = ca.repmat(Iq.T, m, 1)
    a = KMLr * IdRm - KMLi * IqRm                                # (15b)
    b = KMLi * IdRm + KMLr * IqRm
    Ui_col_n = ca.repmat(U, 1, n)
    gM = pp["P_M"] - ca.diag(Gm) * U ** 2 - U * Ug * (Gmg * cM + Bmg * sM)   # (18)
    gMM = ca.mtimes(U, U.T) * (Gm * cMM + Bm * sMM) * offM
    gML = Ui_col_n * (a * cML + b * sML)
    return dict(g_L=gL, g_LL=gLL, g_LM=gLM, d_L=dLs, d_LL=dLL, d_LM=dLM, D_L=D_L, D_LM=dLM,
                g_M=gM, g_MM=gMM, g_ML=gML, A=A, B=B, a=a, b=b)


EXPANDED_NAMES = ("g_L", "g_LL", "g_LM", "d_L", "d_LL", "d_LM", "D_L", "D_LM", "g_M", "g_MM",
                  "g_ML", "A", "B", "a", "b")


def _xdot(ph, pp, wL, wM, w_frame, ob, coi):
    """The state derivative (20) from the phasor quantities: PLL (10), VSG (13)."""
    wL_dot = pp["KI"] * ph["u_q"] + pp["KP"] * ph["du_q"]                 # eq. (10)
    wM_dot = (pp["P_M"] - ph["P_M"] - pp["D"] * wM) / pp["J"]             # eq. (13)
    if coi:
        return ca.vertcat(ob * (wL - w_frame), ob * (wM - w_frame), wL_dot, wM_dot)
    return ca.vertcat(ob * wL, ob * wM, wL_dot, wM_dot)


RT_TINY = 1e-24             # floor under a square root: no infinite derivative at 0
RT_CORNER = 0.05            # q-priority: the active-current room sqrt(i_max^2 - i_q^2 + e^2) - e,
#                             e = RT_CORNER i_max: |i| <= i_max still, the active current at
#                             most e below the circle's, and its slope in i_q bounded by
#                             1/RT_CORNER (the circle's is infinite at i_q = -i_max, which
#                             makes the PLL's du_q/dt, hence the ODE, singular there)


def _virtual_impedance(ph: dict, imax, a, lim: tuple[int, ...], nt, m: int, case: Case):
    """The phasor quantities with the GFMs ``lim`` behind a virtual impedance where their
    mode flag a is 1 (docs/method.md C22).

    Z_v,k = X_v,k (1/sigma_k + j) with X_v,k = k_pv,k max(0, |r_k| - i_th,k): r_k is the
    current GFM k draws with every GFM at its setpoint (i_set, eq. 11b; explicit in the
    state), i_th = vi_threshold i_max, and k_pv,k = 1 / (|Y~_kk| |1/sigma + j| i_max): as
    |r_k| grows (Y~_kk Z_v real and positive), |i_k| tends to i_max. Its bus voltage is U e^{j delta} + Delta_k with
    Delta_k = -Z_v,k i_k; in the reduced network i_M = i_set + Y~ Delta, so
    (I + Y~_AA Z) i_A = i_set,A, linear. Returns (phasors, [|r| - i_th, |i_M|, 0])."""
    nl, A_ = len(lim), list(lim)
    iMr, iMi = ph["iM"]
    ir, ii = iMr[A_], iMi[A_]
    Yr, Yi = nt["Y_Mt"]
    YAr, YAi = Yr[A_, A_], Yi[A_, A_]
    thr = ca.DM([case.gfm[k].vi_threshold for k in lim])
    xr = ca.DM([case.gfm[k].vi_xr for k in lim])
    ith = thr * imax
    ykk = ca.sqrt(ca.diag(YAr) ** 2 + ca.diag(YAi) ** 2)
    kpv = 1 / (ca.fmax(ykk, 1e-12) * ca.sqrt(1 + 1 / xr ** 2) * imax)   # no 0 * inf
    r_abs = ca.sqrt(ir ** 2 + ii ** 2)
    xv = a * kpv * ca.fmax(r_abs - ith, 0)
    zr, zi = xv / xr, xv
    Mr = ca.DM.eye(nl) + ca.mtimes(YAr, ca.diag(zr)) - ca.mtimes(YAi, ca.diag(zi))
    Mi = ca.mtimes(YAr, ca.diag(zi)) + ca.mtimes(YAi, ca.diag(zr))
    sol = ca.solve(ca.blockcat([[Mr, -Mi], [Mi, Mr]]), ca.vertcat(ir, ii), "symbolicqr", {})
    cr, ci = sol[:nl], sol[nl:]
    dl = (-(zr * cr - zi * ci), -(zr * ci + zi * cr))              # Delta = -Z i
    out = _with_gfm_deviation(ph, dl, lim, nt, m)
    iM = out["iM"]
    return out, [r_abs - ith, ca.sqrt(iM[0] ** 2 + iM[1] ** 2), ca.DM(0.0)]


def _rt_references(v, Id0, Iq0, imax, kq, vth, qprio):
    """The saturated current references of riding-through GFLs at terminal voltage
    magnitude v (C21): i_q* = I_q0 - k_q I_n max(0, v_th - v) (capacitive: Q = -|u| i_q),
    then |i| <= i_max with q-priority (i_q kept, i_d cut to a rounded circle: RT_CORNER)
    or d-priority (i_d kept, i_q cut to the circle)."""
    iq = Iq0 - kq * ca.fmax(vth - v, 0)
    iq_q = ca.fmin(ca.fmax(iq, -imax), imax)
    e = RT_CORNER * imax
    id_q = ca.sign(Id0) * ca.fmin(ca.fabs(Id0),
                                  ca.sqrt(ca.fmax(imax ** 2 - iq_q ** 2, 0) + e ** 2) - e)
    id_d = ca.fmin(ca.fmax(Id0, -imax), imax)
    room = ca.sqrt(ca.fmax(imax ** 2 - id_d ** 2, RT_TINY))
    iq_d = ca.fmin(ca.fmax(iq, -room), room)
    return qprio * id_q + (1 - qprio) * id_d, qprio * iq_q + (1 - qprio) * iq_d


def _switched_phasors(case, L: Layout, p, iref, base, mode):
    """The phasor quantities with the limiters and ride-through in their modes (flags in p,
    or the fixed ``mode``): ``base(Id, Iq)`` gives the phasors for given GFL currents.
    A riding GFL's references follow v°, its terminal voltage with every GFL at its fixed
    references (the GFM limiters acting): explicit in the state, no algebraic loop (C21);
    then the GFM limiter (C20) with the GFL currents so set. Returns (phasors, [margins,
    |i_M|, [i_d; i_q] of every GFL, fixed-point residual], GFL currents)."""
    n, m = case.n, case.m
    lim, rt = L.limited, L.ride_through
    nl, nr = len(lim), len(rt)
    imax_M = p[L.param("gfm.i_max")]
    rtp = [p[L.param(f"gfl.{a}")] for a in ("i_max", "k_q", "v_th")]
    flags = p[L.param("mode")]
    if mode is not None:            # a fixed mode: numbers, not flags (Model.f_mode)
        flags = ca.DM([float(v) for v in mode]) if len(mode) else ca.DM.zeros(0, 1)
    aM, aL = flags[:nl], flags[nl:]
    col = lambda v, k: ca.reshape(v, k, 1)  # noqa: E731
    Id, Iq = col(iref[L.iref("I_d")], n), col(iref[L.iref("I_q")], n)

    vi = gfm_limiting(case) == "virtual_impedance"

    def phasors(Id_, Iq_):
        ph = base(Id_, Iq_)
        if not lim:
            return ph, [None, None, ca.DM(0.0)]
        if vi:
            return _virtual_impedance(ph, imax_M, aM, lim, ph["nt"], m, case)
        ph, lo = _current_limit(ph, imax_M, aM, lim, ph["nt"], m, mode is not None)
        return ph, [lo[0] - imax_M, lo[1], lo[2]]

    ph, lo = phasors(Id, Iq)
    resid = lo[2]
    v0 = ca.sqrt(ph["uL"][0][list(rt)] ** 2 + ph["uL"][1][list(rt)] ** 2) if rt else None
    riding = [j for j in range(nr) if mode is None or mode[nl + j]]
    if riding:
        R, K = list(riding), [rt[j] for j in riding]
        kq = rtp[1][R] * ca.DM([case.gfl[k].i_n(case.base.S_base) for k in K])
        qprio = ca.DM([float(case.gfl[k].priority == "q") for k in K])
        ids, iqs = _rt_references(v0[R], Id[K], Iq[K], rtp[0][R], kq, rtp[2][R], qprio)
        sel = ca.DM.zeros(n, len(R))
        for c, k in enumerate(K):
            sel[k, c] = 1.0
        a = aL[R]
        Id = Id + ca.mtimes(sel, a * (ids - Id[K]))
        Iq = Iq + ca.mtimes(sel, a * (iqs - Iq[K]))
        ph, lo = phasors(Id, Iq)
        resid = ca.fmax(resid, lo[2])
    margins, i_abs = [], ca.sqrt(ph["iM"][0] ** 2 + ph["iM"][1] ** 2)
    if lim:
        margins.append(lo[0])
    if rt:
        margins.append(rtp[2] - v0)
    return ph, [ca.vertcat(*margins), i_abs, ca.vertcat(Id, Iq), resid]


def _dynamics(case: Case, L: Layout, x, p, iref, net, mode: tuple | None = None) -> dict:
    """xdot (20) and the phasor quantities from the symbolic inputs; with current limiters
    or ride-through also the idle xdot and the limiter outputs, in the mode flags of p or,
    given ``mode``, in that fixed mode (a lighter graph: :meth:`Model.f_mode`)."""
    n, m = case.n, case.m
    N = n + m
    ob = float(case.base.omega_b)
    col = lambda v, k: ca.reshape(v, k, 1)  # noqa: E731
    dL, dM = col(x[L.state("delta_L")], n), col(x[L.state("delta_M")], m)
    wL, wM = col(x[L.state("omega_L")], n), col(x[L.state("omega_M")], m)
    pp = {k: col(v, v.shape[0] * v.shape[1]) for k, v in L.split(p).items()}
    Id, Iq = col(iref[L.iref("I_d")], n), col(iref[L.iref("I_q")], n)
    nt = unpack_network(net, n, m)
    coi = not case.slack.infinite
    w_frame = coi_rule.frequency(pp["J"], wM) if coi else None

    def base(Id_, Iq_):
        return dict(_phasor_equations(dL, dM, wL, wM, pp, Id_, Iq_, nt, ob, w_frame), nt=nt,
                    U_M=pp["U_M"])

    ph = base(Id, Iq)
    out = dict(pp=pp, nt=nt, ex_args=(dL, dM, Id, Iq))
    if limited_gfm(case) or ride_through_gfl(case):
        out["xdot_idle"] = _xdot(ph, pp, wL, wM, w_frame, ob, coi)
        wf = 0 if w_frame is None else w_frame
        rates = ca.vertcat(ob * (wL - wf), ob * (wM - wf), ca.DM.zeros(N))
        ph, out["lim_out"] = _switched_phasors(case, L, p, iref, base, mode)
        if n:               # d/dt u_q along the angle rates, through the limiters (AD)
            ph = dict(ph, du_q=ca.jtimes(ph["u_q"], x, rates))
    out.update(ph=ph, xdot=_xdot(ph, pp, wL, wM, w_frame, ob, coi))
    return out


def build_model(case: Case, layout: Layout | None = None) -> Model:
    """Build the CasADi model of ``case`` (any n >= 0 GFL and m >= 0 GFM, n + m >= 1);
    ``layout``: :func:`model_layout` of the case (another, e.g. with an added block, must
    hold the same blocks)."""
    n, m = case.n, case.m
    ob = float(case.base.omega_b)
    lim, rt = limited_gfm(case), ride_through_gfl(case)
    L = model_layout(case) if layout is None else layout
    x = ca.MX.sym("x", L.n_x)
    p = ca.MX.sym("p", L.n_p)
    iref = ca.MX.sym("iref", L.n_iref)
    net = ca.MX.sym("net", network_vector_size(n, m))
    if not case.slack.infinite and m == 0:
        raise ParameterError("with no infinite bus the grid needs a machine or a GFM to "
                             "define the frequency")
    d = _dynamics(case, L, x, p, iref, net)
    xdot, ph, pp, nt, ex_args = d["xdot"], d["ph"], d["pp"], d["nt"], d["ex_args"]
    dL, dM, Id, Iq = ex_args
    coi = not case.slack.infinite
    limiter = f_idle = None
    if lim or rt:
        f_idle = ca.Function("f_idle", [x, p, iref, net], [d["xdot_idle"]],
                             ["x", "p", "iref", "net"], ["xdot"])
        lim_out = d["lim_out"]
    ins = [x, p, iref, net]
    names = ["x", "p", "iref", "net"]
    f = ca.Function("f", ins, [xdot], names, ["xdot"])
    if lim or rt:
        limiter = ca.Function("limiter", ins, lim_out, names,
                              ["margin", "i_M_abs", "i_L_dq", "residual"])
    jac_x = ca.Function("jac_x", ins, [ca.jacobian(xdot, x)], names, ["dfdx"])
    jac_p = ca.Function("jac_p", ins, [ca.jacobian(xdot, p)], names, ["dfdp"])
    u_abs = ca.sqrt(ph["u_d"] ** 2 + ph["u_q"] ** 2)
    outputs = ca.Function("outputs", ins,
                          [ph["u_d"], ph["u_q"], u_abs, ph["P_M"], ph["iM"][0], ph["iM"][1],
                           ph["uL"][0], ph["uL"][1], ph["du_q"]], names,
                          ["u_d", "u_q", "u_abs", "P_M", "i_M_re", "i_M_im", "u_L_re",
                           "u_L_im", "du_q"])
    ex = expanded_terms(dL, dM, pp, Id, Iq, nt)
    expanded = ca.Function("expanded", ins, [ex[k] for k in EXPANDED_NAMES], names,
                           list(EXPANDED_NAMES))

    # SEP with the GFL current fixed point: z = [delta (N), I_d (n), I_q (n)]; with no
    # infinite bus also the common frequency w_s, and the angles' centre of inertia held at 0
    z = ca.MX.sym("z", L.n_z)
    w_s = z[L.sep("w_s")] if coi else None
    col = lambda v, k: ca.reshape(v, k, 1)  # noqa: E731  (empty slices keep a column shape)
    Idz, Iqz = col(z[L.sep("I_d")], n), col(z[L.sep("I_q")], n)
    dz = z[L.sep("delta")]
    ph_z = _phasor_equations(col(dz[L.state("delta_L")], n), col(dz[L.state("delta_M")], m),
                             ca.DM.zeros(n, 1), ca.DM.zeros(m, 1), pp, Idz, Iqz, nt, ob)
    uabs_z = ca.sqrt(ph_z["u_d"] ** 2 + ph_z["u_q"] ** 2)
    r_M = pp["P_M"] - ph_z["P_M"]
    if coi:
        r_M = r_M - coi_rule.equilibrium_weights(pp["J"], pp["D"]) * w_s
    r = ca.vertcat(ph_z["u_q"], r_M, Idz * uabs_z - pp["P_L"], Iqz * uabs_z + pp["Q_L"])
    if coi:
        r = ca.vertcat(r, ca.dot(pp["J"], col(dz[L.state("delta_M")], m)) / ca.sum1(pp["J"]))
    sep_residual = ca.Function("sep_residual", [z, p, net], [r, ca.jacobian(r, z)],
                               ["z", "p", "net"], ["r", "drdz"])

    # equilibria with fixed GFL currents (UEP search): r(delta) = [u_q; P_ref - P_M]
    # (with no infinite bus: delta = [angles, w_s], and the centre of inertia held at 0)
    dd = ca.MX.sym("delta", L.n_angle)
    ph_d = _phasor_equations(col(dd[L.angle("delta_L")], n), col(dd[L.angle("delta_M")], m),
                             ca.DM.zeros(n, 1), ca.DM.zeros(m, 1), pp, Id, Iq, nt, ob)
    r_dM = pp["P_M"] - ph_d["P_M"]
    k_eq = coi_rule.equilibrium_weights(pp["J"], pp["D"])
    r_d = ca.vertcat(ph_d["u_q"], r_dM - k_eq * dd[L.angle("w_s")] if coi else r_dM)
    if coi:
        r_d = ca.vertcat(r_d, ca.dot(pp["J"], col(dd[L.angle("delta_M")], m)) / ca.sum1(pp["J"]))
    eq_residual = ca.Function("eq_residual", [dd, p, iref, net], [r_d, ca.jacobian(r_d, dd)],
                              ["delta", "p", "iref", "net"], ["r", "drdd"])

    network = reduce(case)
    sym = Symbols(x=x, p=p, iref=iref, net=net, xdot=xdot, u_d=ph["u_d"], u_q=ph["u_q"],
                  P_M=ph["P_M"], parts=dict(nt=nt, pp=pp, expanded=ex, phasor=ph))
    return Model(case=case, n=n, m=m, omega_b=ob, state_names=L.state_names,
                 param_names=L.param_names, p0=L.values(case), network=network,
                 net0=network.vector(), sym=sym, f=f, jac_x=jac_x, jac_p=jac_p,
                 outputs=outputs, expanded=expanded, sep_residual=sep_residual,
                 eq_residual=eq_residual, limited=lim, ride_through=rt, limiter=limiter,
                 f_idle=f_idle, layout=L)


def lru_memo(memo: dict, name: str, key, build, size: int = 64):
    """``memo[name][key]``, built by ``build()`` on a miss; at most ``size`` entries per
    name, the least recently used dropped (value-keyed entries must not grow without bound
    in sweeps and long-lived workers)."""
    from collections import OrderedDict

    cache = memo.setdefault(name, OrderedDict())
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = build()
    cache[key] = value
    while len(cache) > size:
        cache.popitem(last=False)
    return value


# --------------------------------------------------------------------------------------
# batched evaluation: one mapped CasADi call instead of one Python call per point
# --------------------------------------------------------------------------------------
MAP_CHUNK = 64              # points per mapped call (the last chunk is padded); building a
#                             map costs ~5 ms per point of K at 200 inverters, so K stays small
MAP_SIZES = (1, 4, 16, 64)  # few distinct map sizes: each costs a build
MAP_EXPAND_MAX_N = 12       # Model.many expands to SX up to this many inverters


def evaluate_many(memo: dict, fn: ca.Function, X: np.ndarray, *consts, expand: bool = False,
                  chunk: int = MAP_CHUNK) -> list[np.ndarray]:
    """``fn(x_k, *consts)`` for every row ``x_k`` of ``X`` through ``fn.map(K)``.

    Returns, per output, an array of shape ``(len(X), rows, cols)`` (a column output gives
    ``(len(X), rows, 1)``). Mapped Functions are memoised in ``memo`` by name and K (the
    largest of ``MAP_SIZES`` that fits, so few maps are ever built). The constant inputs
    are passed once, not repeated K times (a broadcast input would be copied per point:
    40 kB of network data each at 50 inverters).
    Measured at 50 inverters, the MX map (dense matrix operations) is 2-3x faster per point
    than the SX expansion, so ``expand`` is off by default.
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    P = X.shape[0]
    if P == 0:
        return [np.zeros((0, fn.size1_out(i), fn.size2_out(i))) for i in range(fn.n_out())]
    K = max([k for k in MAP_SIZES if k <= min(P, chunk)], default=MAP_SIZES[0])
    key = ("map", fn.name(), id(fn), K, expand)
    if key not in memo:
        memo[key] = (fn.expand() if expand else fn).map(
            f"map{K}_{fn.name()}", "serial", K, list(range(1, 1 + len(consts))), [])
    F = memo[key]
    dm = [ca.DM(c) if not isinstance(c, ca.DM) else c for c in consts]
    outs = [[] for _ in range(fn.n_out())]
    for a in range(0, P, K):
        blk = X[a:a + K]
        q = blk.shape[0]
        if q < K:
            blk = np.vstack([blk, np.repeat(blk[-1:], K - q, axis=0)])
        res = F(blk.T, *dm)
        res = res if isinstance(res, (list, tuple)) else [res]
        for i, r in enumerate(res):
            r = np.asarray(r)
            rows, cols = fn.size1_out(i), fn.size2_out(i)
            outs[i].append(r.reshape(rows, K, cols).transpose(1, 0, 2)[:q])
    return [np.concatenate(o, axis=0) for o in outs]
