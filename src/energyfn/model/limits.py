"""GFM current limiters and GFL ride-through as data along a trajectory, and where they
provably stay idle (docs/method.md C20, C21). NumPy on the model's ``limiter`` Function; no
integration here.

Each mode flag has a margin g (positive: it should act). A limited-capable GFM k engages
once its reference current r_k (the current its setpoint U e^{j delta_k} would draw with the
other limiting GFMs held at their currents; its actual current while idle) exceeds i_max,
g_k = |r_k| - i_max > 0, and releases once |r_k| < (1 - RELEASE_BAND) i_max (a virtual
impedance, C22: the same with i_th = vi_threshold i_max and r_k the current at every GFM's
setpoint). A ride-through GFL engages once v°, its terminal voltage with every GFL at its
fixed references, falls below v_th, g = v_th - v° > 0, and releases once
v° > (1 + RELEASE_BAND) v_th (its reactive boost is already 0 from v_th up: no jump). The
mode is found from the state, kept where it is consistent; :mod:`energyfn.switching`
integrates each mode and locates the switches.
"""

from __future__ import annotations

import numpy as np

from ..tolerances import MODE_TOL, RESIDUAL_TOL, SAME_INSTANT, SURFACE_TOL
from ..errors import NumericalError, ParameterError
from .model import Model
from ..network.reduction import unpack_network_vector

RELEASE_BAND = 1e-2         # a limiting GFM releases once |r| < (1 - RELEASE_BAND) i_max
#                             (hysteresis): r jumps when another GFM's limiter switches (by
#                             1e-6 to 1e-3 i_max on the 14-bus case), so without a band two
#                             limiters at once can have no consistent mode




def thresholds(model: Model, p: np.ndarray) -> np.ndarray:
    """Per limited GFM, the current at which it engages: i_max (saturation, C20), or
    vi_threshold i_max (virtual impedance, C22)."""
    f = np.array([model.case.gfm[k].vi_threshold
                  if model.case.gfm[k].limiting == "virtual_impedance" else 1.0
                  for k in model.limited])
    return np.asarray(p, float)[model.sl_limit] * f


def scales(model: Model, p: np.ndarray) -> np.ndarray:
    """Per mode flag, what its release band is a fraction of: a GFM's engaging current
    (:func:`thresholds`), a GFL's v_th."""
    return np.concatenate([thresholds(model, p), np.asarray(p, float)[model.sl_rt("v_th")]])


def reference_margin(model: Model, X: np.ndarray, p, iref, net, mode=None) -> np.ndarray:
    """g per row of X and mode flag, shape (len(X), n_modes), in ``mode`` (one mode for all
    rows, or one per row; None: all idle): |r| - i_max of a limited GFM (r its reference
    current, its actual current while not limiting, C20; |r| - i_th behind a virtual
    impedance, C22), v_th - v° of a ride-through GFL (C21)."""
    X = np.atleast_2d(X)
    M = np.zeros((X.shape[0], model.n_modes), bool) if mode is None else \
        np.broadcast_to(np.asarray(mode, bool), (X.shape[0], model.n_modes))
    return _grouped(model, model.limiter, X, p, iref, net, 0, M)[:, :, 0]


def modes_along(model: Model, X, p, iref, net, hint=None) -> np.ndarray:
    """The limiter mode per row of X, (len(X), len(limited)) bool: a self-consistent one (no
    limiter past its switch by more than SURFACE_TOL, :func:`wrong_side`), by iteration from
    ``hint`` (None: all idle), so a consistent hint is kept."""
    X = np.atleast_2d(X)
    M = np.zeros((X.shape[0], model.n_modes), bool) if hint is None else \
        np.array(np.broadcast_to(np.asarray(hint, bool), (X.shape[0], model.n_modes)))
    seen: list = []
    for _ in range(2 ** min(model.n_modes, 6) + 2):
        new = wrong_side(model, X, p, iref, net, M) <= SURFACE_TOL
        new = np.where(M, new, ~new)
        if np.array_equal(new, M):
            return M
        seen.append(M)
        M = new
        if any(np.array_equal(s_, M) for s_ in seen):
            break
    # the limiters switch each other (limiting one makes another's reference fall below
    # its release, idling it pushes the other over i_max): the quasi-static limiter model
    # has no solution here. Seen only far past the CCT (an angle several poles round
    # during the fault); the run ends "integration failed", never counted stable
    raise NumericalError("no consistent current-limiter mode: the limiters of several GFMs "
                         "switch each other here (docs/method.md C20-C22)")


def wrong_side(model: Model, X, p, iref, net, mode) -> np.ndarray:
    """Per row and mode flag, how far the state is past the switch out of ``mode``: g
    (idle: it should act once g > 0) or -g - band (acting: it releases once g < -band), g
    from :func:`reference_margin`, band = RELEASE_BAND :func:`scales`. Positive: the mode
    is wrong there."""
    X = np.atleast_2d(X)
    g = reference_margin(model, X, p, iref, net, mode)
    band = RELEASE_BAND * scales(model, p)
    return np.where(np.broadcast_to(np.asarray(mode, bool), g.shape), -g - band, g)


def mode_of(model: Model, x: np.ndarray, p, iref, net, hint=None) -> np.ndarray:
    """The limiter mode at state x (self-consistent, starting from ``hint``)."""
    return modes_along(model, x, p, iref, net, hint)[0]


def with_mode(model: Model, p, mode) -> np.ndarray:
    q = np.array(p, dtype=float, copy=True)
    q[model.sl_mode] = np.asarray(mode, dtype=float)
    return q


def _grouped(model: Model, fn, X, p, iref, net, out: int = 0, M=None) -> np.ndarray:
    """``fn`` per row of X with each row's own limiter mode (rows grouped by mode)."""
    X = np.atleast_2d(X)
    M = modes_along(model, X, p, iref, net) if M is None else M
    res = None
    for pat in {tuple(r) for r in M}:
        rows = np.flatnonzero(np.all(M == np.array(pat), axis=1))
        val = model.many(fn, X[rows], with_mode(model, p, pat), iref, net)[out]
        if res is None:
            res = np.empty((X.shape[0],) + val.shape[1:])
        res[rows] = val
    return res


def check_residual(model: Model, X, p, iref, net, M) -> None:
    """Raise NumericalError where the GFM limiters' fixed point (C20) left more than
    RESIDUAL_TOL at a sample of X in its mode M: never a silent, unconverged current."""
    res = float(np.max(_grouped(model, model.limiter, X, p, iref, net, 3, M)))
    if not res <= RESIDUAL_TOL:
        raise NumericalError(f"the current limiters' fixed point left a residual of "
                             f"{res:.3g} p.u. (tolerance {RESIDUAL_TOL:g}; docs/method.md C20)")


def rhs_along(model: Model, X, p, iref, net, M=None) -> np.ndarray:
    """f(x) per row with the limiters as they act there (in modes M; None: found from the
    states), (len(X), nx)."""
    if not model.switching:
        return model.many(model.f, np.atleast_2d(X), p, iref, net)[0][:, :, 0]
    return _grouped(model, model.f, X, p, iref, net, 0, M)[:, :, 0]


def check_operating_point(model: Model, sep, what: str) -> None:
    """Refuse an operating point at which a limiter binds or a GFL rides through: the
    unlimited SEP is not an equilibrium of the switched system there."""
    if not model.switching:
        return
    g = reference_margin(model, sep.x, sep.p, sep.iref, sep.net)[0]
    nl = len(model.limited)
    if nl and np.any(g[:nl] >= 0):
        k = int(np.argmax(g[:nl]))
        gfm = model.case.gfm[model.limited[k]]
        th = thresholds(model, sep.p)[k]
        what_lim = f"current limit i_max = {gfm.i_max:g}" if th == gfm.i_max else \
            f"virtual-impedance threshold {th:.4g} (vi_threshold x i_max)"
        raise ParameterError(f"{what}: {gfm.name} needs |i| = {g[k] + th:.4g} p.u. at "
                             f"the equilibrium, above its {what_lim}: the limiter would bind "
                             f"in steady state (docs/method.md C20, C22)")
    # the riding law at the SEP (v° above v_th: no boost) must give the fixed references,
    # else the law's saturation would bind in steady state and the switch would jump
    riding = np.r_[np.zeros(nl, bool), np.ones(len(model.ride_through), bool)]
    dq = _grouped(model, model.limiter, sep.x, sep.p, sep.iref, sep.net, 2,
                  riding[None, :])[0, :, 0]
    L = model.layout
    I = np.hypot(sep.iref[L.iref("I_d")], sep.iref[L.iref("I_q")])
    pv = np.asarray(sep.p, float)
    imax_L, vth_L = pv[model.sl_rt("i_max")], pv[model.sl_rt("v_th")]
    for j, k in enumerate(model.ride_through):
        gfl, imax, vth = model.case.gfl[k], imax_L[j], vth_L[j]
        if g[nl + j] >= 0:
            raise ParameterError(f"{what}: {gfl.name}'s voltage |u| = {vth - g[nl + j]:.4g}"
                                 f" p.u. at the equilibrium is below its ride-through "
                                 f"threshold v_th = {vth:g} (docs/method.md C21)")
        if max(abs(dq[k] - sep.iref[k]), abs(dq[model.n + k] - sep.iref[model.n + k])) > 1e-12:
            raise ParameterError(f"{what}: {gfl.name} needs |i| = {I[k]:.4g} p.u. (i_d = "
                                 f"{abs(sep.iref[k]):.4g}) at the equilibrium, above what its "
                                 f"current limit i_max = {imax:g} allows with "
                                 f"{gfl.priority}-priority (docs/method.md C21)")


def idle_level(model: Model, sep, R: np.ndarray, c: float) -> float:
    """The largest c' <= c such that no limiter can act and no GFL ride through anywhere in
    the region {(x-x_s)' P (x-x_s) <= c'} of reach R (``LocalCertificate.reach``: P^-1, or
    its inverse on the hyperplane with no infinite bus): every margin below minus its
    release band (a latched limiter releases there too).

    A bound, not a search. With every limiter idle, i_M = K_ML (I e^{j delta_L}) + Y_M~
    (U e^{j delta_M}) + Y_Mg~ u_g and u_L = Z (I e^{j delta_L}) - K_LM (U e^{j delta_M}) -
    K_Lg u_g, and |e^{ja} - e^{jb}| <= |a - b|: |i_M,k(x)| <= |i_M,k(x_s)| + sum_j L_kj |y_j|
    with L_kj = |K_ML,kj| |I_j| (GFL j) or |Y_M~,kj| U_j (GFM j), and |u_L,k(x)| >=
    |u_L,k(x_s)| - sum_j L'_kj |y_j| with |Z| and |K_LM| in their place; on the ellipsoid
    |y_j| <= sqrt(c' R_jj)."""
    if not model.switching:
        return c
    n, m = model.n, model.m
    nt = unpack_network_vector(np.asarray(sep.net), n, m)
    pp = np.asarray(sep.p, float)
    U = pp[model.layout.param("gfm.U")]
    I = np.hypot(sep.iref[model.layout.iref("I_d")], sep.iref[model.layout.iref("I_q")])
    r = np.sqrt(np.clip(np.diag(R)[:n + m], 0.0, None))
    LM = np.hstack([np.abs(nt["K_ML"]) * I[None, :], np.abs(nt["Y_Mt"]) * U[None, :]])
    LL = np.hstack([np.abs(nt["Z"]) * I[None, :], np.abs(nt["K_LM"]) * U[None, :]])
    S = np.concatenate([(LM @ r)[list(model.limited)], (LL @ r)[list(model.ride_through)]])
    # below the release level, not just the engaging one: a limiter latched on (a margin in
    # (-band, 0)) has released there too, so the mode inside is the idle one whatever the
    # path in
    g = reference_margin(model, sep.x, pp, sep.iref, sep.net)[0] + RELEASE_BAND * scales(model, pp)
    if np.any(g >= 0):
        return 0.0
    cap = np.where(S > 0, (-g / np.where(S > 0, S, 1.0)) ** 2, np.inf)
    return float(min(c, (1.0 - 1e-9) * float(np.min(cap))))


# --------------------------------------------------------------------------------------
# what a run did: peak currents, limiter intervals
# --------------------------------------------------------------------------------------
def limiter_record(m: Model, sc, t, X, i_clear: int, M=None) -> dict:
    """Peak current per inverter and the intervals each GFM limiter and GFL ride-through was
    active (C20, C21): fault-on samples with the fault-on network, post-fault ones with the
    post-fault one; ``M``: the integration's mode per sample (None: found again from the
    states)."""
    segs = ((slice(0, i_clear + 1), sc.p_fault, sc.net_fault),
            (slice(i_clear, t.size), sc.p_post, sc.net_post))
    iref = sc.sep_pre.iref
    peak_M, peak_L = np.zeros(m.m), np.hypot(iref[m.layout.iref("I_d")], iref[m.layout.iref("I_q")])
    names = m.switch_names()
    active: dict[str, list] = {name: [] for name in names}
    for sl, p, net in segs:
        if sl.stop - sl.start <= 0:
            continue
        if M is None:
            Ms = modes_along(m, X[sl], p, iref, net)
        else:
            Ms = M[sl].copy()   # at 0+ and t_c+: found afresh on the new network, as the
            Ms[0] = mode_of(m, X[sl.start], p, iref, net)     # integration does
        out = [_grouped(m, m.limiter, X[sl], p, iref, net, k, Ms) for k in (1, 2)]
        peak_M = np.maximum(peak_M, out[0][:, :, 0].max(axis=0))
        peak_L = np.maximum(peak_L, np.hypot(out[1][:, :m.n, 0], out[1][:, m.n:, 0]).max(axis=0))
        for j, name in enumerate(names):
            active[name] += _intervals(t[sl], Ms[:, j])
    for name, spans in active.items():        # one interval across t_c when it goes on
        merged: list[list[float]] = []
        for a, b in spans:
            if merged and a <= merged[-1][1] + SAME_INSTANT:
                merged[-1][1] = max(merged[-1][1], b)
            else:
                merged.append([a, b])
        active[name] = merged
    i_max = {m.case.gfm[k].name: m.case.gfm[k].i_max for k in m.limited}
    i_max.update({m.case.gfl[k].name: m.case.gfl[k].i_max for k in m.ride_through})
    return {"peak_current": _peak_dict(m, peak_L, peak_M), "active": active, "i_max": i_max}


def peak_currents(m: Model, sc, tr) -> dict[str, float]:
    """Peak |i| per inverter over a run (p.u. on S_base): a GFL's is its fixed reference
    (C3) unless it rides through; a GFM's from the network, fault-on samples on the
    fault-on network."""
    if m.switching and "limiter" in tr.extra:
        return dict(tr.extra["limiter"]["peak_current"])
    iref = sc.sep_pre.iref
    peak = np.zeros(m.m)
    for sl, p, net in ((slice(0, tr.i_clear + 1), sc.p_fault, sc.net_fault),
                       (slice(tr.i_clear, tr.t.size), sc.p_post, sc.net_post)):
        if m.m and sl.stop - sl.start > 0:
            out = m.many(m.outputs, tr.x[sl], p, iref, net)
            peak = np.maximum(peak, np.hypot(out[4][:, :, 0], out[5][:, :, 0]).max(axis=0))
    return _peak_dict(m, np.hypot(iref[m.layout.iref("I_d")], iref[m.layout.iref("I_q")]), peak)


def _peak_dict(m: Model, peak_L, peak_M) -> dict[str, float]:
    """{inverter name: peak |i|}, GFLs then GFMs."""
    out = {g.name: float(peak_L[i]) for i, g in enumerate(m.case.gfl)}
    out.update({g.name: float(peak_M[k]) for k, g in enumerate(m.case.gfm)})
    return out


def _intervals(t, on) -> list[list[float]]:
    """Maximal runs of a limiter's mode ``on`` as [t_on, t_off]: a mode changes only at a
    located switch, whose sample carries the new mode, so t_off is the first sample after."""
    out = []
    k = 0
    while k < t.size:
        if not on[k]:
            k += 1
            continue
        a = k
        while k < t.size and on[k]:
            k += 1
        out.append([float(t[a]), float(t[k] if k < t.size else t[k - 1])])
    return out


__all__ = ["limiter_record", "peak_currents", "reference_margin", "mode_of", "with_mode",
           "modes_along", "wrong_side", "rhs_along",
           "check_operating_point", "idle_level", "scales", "thresholds", "check_residual"]
