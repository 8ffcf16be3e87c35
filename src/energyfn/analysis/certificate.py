"""A proved neighbourhood of the post-fault SEP that turns a post-fault simulation into a
proof (docs/method.md C11): the local certificate. The confirmation that runs that
simulation is :mod:`energyfn.verdict.confirm`.

The region is the ellipsoid {x : (x - x_s)' P (x - x_s) < c} of a quadratic Lyapunov
function W(y) = y'Py (y = x - x_s) of the linearisation A = df/dx(x_s), A'P + PA = -Q. Its
level c comes from a closed-form bound, not from an optimiser: every nonlinear term of the
model (10), (13) is ``Re`` or ``Im`` of ``C e^{j eta}`` (times a frequency difference w for
the PLL's du_q/dt), eta an angle difference, so the remainder g(y) = f(x_s + y) - f(x_s) - A y
is bounded row by row by polynomials in s = sqrt(W):

    |g_r(y)| <= beta_r(s) = R2_r s^2 + R3_r s^3   (or C2_r s^2, whichever is smaller)

using |eta| <= s ||e||_{P^-1} on the ellipsoid, 1 - cos eta <= eta^2/2 and
|eta - sin eta| <= |eta|^3/6. Then, on W(y) = s^2,

    dW/dt = -y'Qy + 2 y'P (f(x_s) + g(y)) <= -lam s^2 + 2 s || |f(x_s)| + beta(s) ||_|P|

(lam = lambda_min(Q, P), ||b||_|P|^2 = b'|P|b >= max over |g| <= b of g'Pg) and the right
side is checked negative on a fine geometric grid of s with interval end points (its terms
are monotone), so no point of the ellipsoid is left unchecked. ``assess`` and ``confirm``
use exactly the object :func:`local_certificate` returns. Nothing here simulates.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from ..tolerances import BOUND_INFLATION, K_ROUND, PLANE_TOL
from .energy import angle_weights
from .equilibria import Equilibrium, coi_basis, round_off
from ..errors import NumericalError
from ..model.limits import idle_level
from ..model import coi as coi_rule
from ..model.model import Model, lru_memo
from ..network.reduction import unpack_network_vector

# angle : frequency weights of Q tried; the one with the largest proved volume is kept
Q_RATIOS = (1.0, 1e1, 1e2, 1e3, 1e4)
CACHE_SIZE = 64             # certificates kept per model (least recently used dropped)


class CertificateStatus(StrEnum):
    """Whether a neighbourhood of the post-fault SEP is proved (C11); listed with the
    verdict's other statuses in :mod:`energyfn.verdict.status`."""

    proved = "proved"
    uncertified = "uncertified"


@dataclass(frozen=True)
class LocalCertificate:
    """Ellipsoid {x : (x - x_s)' P (x - x_s) < c} on which dW/dt < 0 wherever W >= eps:
    forward invariant, and every trajectory in it ends in {W <= eps} (a ball of radius
    sqrt(eps / lambda_min(P)) around x_s, ~1e-9 here; P restricted to the hyperplane when
    there is no infinite bus, C23). ``c = 0``: nothing is proved."""

    x_s: np.ndarray
    P: np.ndarray
    c: float
    eps: float                      # below this level the bound is not claimed (f(x_s) != 0)
    status: CertificateStatus
    message: str
    info: dict = field(default_factory=dict)
    # no infinite bus (C23): the proof holds on the invariant hyperplane normal' x = 0 (the
    # angles' centre of inertia); a point off it by more than PLANE_TOL is not inside
    normal: np.ndarray | None = None

    @property
    def proved(self) -> bool:
        return self.status is CertificateStatus.proved and self.c > 0

    def level(self, X: np.ndarray) -> np.ndarray:
        """W(x)/c per row of X (inf when nothing is proved)."""
        X = np.atleast_2d(X)
        off = None
        if self.normal is not None:
            # a point off the hyperplane by e = c'x moves as x - e 1 (angles) on it: f sees
            # angle differences only, so the level is that point's (and PLANE_TOL is a
            # sanity check: the integrators keep |e| ~ 1e-16)
            off = X @ self.normal
            N = X.shape[1] // 2
            X = X.copy()
            X[:, :N] -= off[:, None]
        Y = X - self.x_s
        w = np.einsum("ki,ij,kj->k", Y, self.P, Y)
        if off is not None:
            w = np.where(np.abs(off) <= PLANE_TOL, w, np.inf)
        return w / self.c if self.c > 0 else np.full(w.shape, np.inf)

    def reach(self) -> np.ndarray:
        """R with max (e'y)^2 = c e'Re over the region, for any direction e: P^-1, or on the
        hyperplane (C23) T (S P S')^-1 T' (P itself is singular there)."""
        if self.normal is None:
            return np.linalg.inv(self.P)
        k = int(np.argmax(self.normal))            # the reference angle (largest J)
        keep = np.flatnonzero(np.arange(self.P.shape[0]) != k)
        T = coi_rule.plane_basis(self.normal, k)[0]
        return T @ np.linalg.inv(self.P[np.ix_(keep, keep)]) @ T.T

    def contains(self, X: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """W(x) < (1 - margin)^2 c per row: inside, ``margin`` (relative, in sqrt(W)) to spare."""
        return self.level(X) < (1.0 - margin) ** 2


# --------------------------------------------------------------------------------------
# the model's nonlinear terms, exactly: Re / Im (C e^{j eta}) per omega row
# --------------------------------------------------------------------------------------
def nonlinear_terms(model: Model, x: np.ndarray, p: np.ndarray, iref: np.ndarray,
                    net: np.ndarray) -> dict[str, np.ndarray]:
    """Coefficients of the trigonometric terms of f, target by source (the last source is
    the slack, angle and frequency zero):

    * GFL row i: omega_L' = KI_i Im(sum_s CL_is e^{j eta_is})
      + KP_i omega_b Re(sum_s CL_is (omega_s - omega_i) e^{j eta_is});
    * GFM row k: omega_M' = (P_k - Re(sum_s CM_ks e^{j eta_ks}) - D_k omega_k) / J_k,

    eta_ts = delta_s - delta_t. :func:`terms_f` rebuilds f from them (a test checks it equals
    the CasADi model), so the bound below is a bound of the model's own remainder."""
    n, m, N = model.n, model.m, model.N
    nt = unpack_network_vector(np.asarray(net, float), n, m)
    L = model.layout
    pp = L.split(np.asarray(p, float))
    I = iref[L.iref("I_d")] + 1j * iref[L.iref("I_q")]
    Ug = float(pp["U_g"][0])
    CL = np.hstack([nt["Z"] * I[None, :], -nt["K_LM"] * pp["U_M"][None, :],
                    -nt["K_Lg"] * Ug]) if n else np.zeros((0, N + 1), complex)
    CM = pp["U_M"][:, None] * np.hstack([nt["K_ML"] * I[None, :],
                                         nt["Y_Mt"] * pp["U_M"][None, :], nt["Y_Mgt"] * Ug]) \
        if m else np.zeros((0, N + 1), complex)
    return dict(CL=CL, CM=CM, KI=pp["KI"], KP=pp["KP"], J=pp["J"], D=pp["D"], P_M=pp["P_M"])


def _eta(x: np.ndarray, N: int) -> np.ndarray:
    d = np.append(np.asarray(x, float)[:N], 0.0)          # slack angle 0
    return d[None, :] - d[:, None]                          # eta[t, s] = delta_s - delta_t


def terms_f(model: Model, x: np.ndarray, T: dict) -> np.ndarray:
    """f(x) rebuilt from :func:`nonlinear_terms` (independent of the CasADi phasor form)."""
    n, N, ob = model.n, model.N, model.omega_b
    x = np.asarray(x, float)
    E = np.exp(1j * _eta(x, N))
    w = np.append(x[N:], 0.0)
    wL = (w[None, :] - w[:n, None])
    dwL = T["KI"] * np.imag(np.sum(T["CL"] * E[:n], axis=1)) \
        + T["KP"] * ob * np.real(np.sum(T["CL"] * wL * E[:n], axis=1))
    PM = np.real(np.sum(T["CM"] * E[n:N], axis=1))
    wM = x[model.layout.state("omega_M")]
    dwM = (T["P_M"] - PM - T["D"] * wM) / T["J"]
    w_frame = coi_rule.centre(T["J"], wM) if model.coi else 0.0    # C19
    return np.concatenate([ob * (x[N:] - w_frame), dwL, dwM])


# --------------------------------------------------------------------------------------
# the remainder bound and the proved level
# --------------------------------------------------------------------------------------
def _directional(Pinv_blk: np.ndarray) -> np.ndarray:
    """rho[t, s] = max |e_ts' y| over y'Py <= 1, e_ts = e_s - e_t (s = N: the slack, -e_t)."""
    d = np.diag(Pinv_blk)
    cross = np.hstack([Pinv_blk, np.zeros((Pinv_blk.shape[0], 1))])
    r2 = np.append(d, 0.0)[None, :] + d[:, None] - 2 * cross
    return np.sqrt(np.maximum(r2, 0.0))


def _laplacian(Wt: np.ndarray) -> np.ndarray:
    """sum over (t, s) of Wt[t, s] e_ts e_ts' (N x N; column N is the slack, angle 0)."""
    N = Wt.shape[0]
    Wn = Wt[:, :N]
    K = -(Wn + Wn.T)
    K[np.diag_indices(N)] += Wt.sum(axis=1) + Wn.sum(axis=0)
    return K


class RemainderBound:
    """|2 y'P g(y)| <= 2 s y'K(s) y on W(y) = y'Py = s^2, with K(s) >= 0 non-decreasing in s.

    Per term (row r, target t, source s, C e^{j eta_s} = a + jb, |eta| <= s rho, |w| <= s rw):
    |Im remainder| <= min(|b|/2 + |a| s rho/6, |C|/2) eta^2, |Re| <= min(|a|/2 + |b| s rho/6,
    |C|/2) eta^2, |w Re(W(e^{j eta} - 1))| <= min(|b| + |a| s rho/2, |C|) |w||eta|, and
    |w||eta| <= (alpha w^2 + eta^2/alpha)/2; |(Py)_r| <= s sqrt(P_rr) joins them."""

    def __init__(self, model: Model, sep: Equilibrium, P: np.ndarray, Pinv: np.ndarray):
        n, N = model.n, model.N
        T = nonlinear_terms(model, sep.x, sep.p, sep.iref, sep.net)
        Wc = np.concatenate([T["CL"], T["CM"]]) * np.exp(1j * _eta(sep.x, N)[:N])
        self.a, self.b, self.C = np.abs(Wc.real), np.abs(Wc.imag), np.abs(Wc)
        self.rho = _directional(Pinv[:N, :N])
        rw = _directional(Pinv[N:, N:])
        self.alpha = np.where(rw > 0, self.rho / np.where(rw > 0, rw, 1.0), 0.0)
        sq = np.sqrt(np.maximum(np.diag(P)[N:], 0.0))[:, None]      # sqrt(P_rr), omega rows
        self.n, self.N = n, N
        self.w_im = sq[:n] * np.abs(T["KI"])[:, None]
        self.w_bil = sq[:n] * np.abs(T["KP"])[:, None] * model.omega_b
        self.w_re = sq[n:] / np.abs(T["J"])[:, None]

    def K(self, s: float) -> np.ndarray:
        n, N = self.n, self.N
        a, b, C, r = self.a, self.b, self.C, self.rho
        kd = np.zeros_like(a)
        kw = np.zeros_like(a)
        L, M = slice(0, n), slice(n, N)
        kd[L] = self.w_im * np.minimum(b[L] / 2 + a[L] * s * r[L] / 6, C[L] / 2)
        kb = self.w_bil * np.minimum(b[L] + a[L] * s * r[L] / 2, C[L])
        al = self.alpha[L]
        kd[L] += np.where(al > 0, kb / (2 * np.where(al > 0, al, 1.0)), 0.0)
        kw[L] = kb * al / 2
        kd[M] = self.w_re * np.minimum(a[M] / 2 + b[M] * s * r[M] / 6, C[M] / 2)
        K = np.zeros((2 * N, 2 * N))
        K[:N, :N] = _laplacian(kd)
        K[N:, N:] = _laplacian(kw)
        return K


def _positive_definite(M: np.ndarray, extra: float = 0.0) -> bool:
    """Cholesky of M - tau I succeeds, tau above Cholesky's backward error plus ``extra``
    (a bound of the rounding in forming M): the exact M > 0 then."""
    tau = M.shape[0] * 1e3 * np.finfo(float).eps * float(np.max(np.abs(M))) + extra
    try:
        np.linalg.cholesky(M - tau * np.eye(M.shape[0]))
        return True
    except np.linalg.LinAlgError:
        return False




def qc_rounding(A: np.ndarray, P: np.ndarray) -> float:
    """A bound of ||fl(-(A'P + PA)) - (-(A'P + PA))||_2: each entry of a product of n-term
    dot products is off by at most gamma_n (|A'||P| + |P||A|) (Higham, Thm 3.5), and the
    Frobenius norm bounds the spectral one."""
    n = A.shape[0]
    u = np.finfo(float).eps / 2
    gamma = (n + 1) * u / (1 - (n + 1) * u)
    E = np.abs(A.T) @ np.abs(P)
    return float(gamma * 2 * np.linalg.norm(E, "fro")) * (1 + BOUND_INFLATION)


def proved_level(Qc: np.ndarray, bound: RemainderBound, s_hi: float, *, steps: int = 40,
                 qc_error: float = 0.0) -> float:
    """Largest s (bisection in log s) with Q - 2 s K(s) > 0; 0 if none. Since K(s) grows
    with s, Q - 2 s' K(s') >= Q - 2 s K(s) > 0 for every s' <= s: one check proves the
    whole ellipsoid, and a bisection step that fails only lowers the level. ``qc_error``:
    the rounding bound of Qc (:func:`qc_rounding`), taken off its smallest eigenvalue."""
    ok = lambda s: _positive_definite(Qc - 2 * s * (1 + K_ROUND) * bound.K(s),  # noqa: E731
                                      qc_error)
    if ok(s_hi):
        return s_hi
    lo, hi = s_hi * 1e-12, s_hi
    if not ok(lo):
        return 0.0
    for _ in range(steps):
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
        if hi / lo < 1.01:
            break
    return float(lo)


def proved_rate(M: np.ndarray, P: np.ndarray, Li: np.ndarray, qc_error: float) -> float:
    """A decay rate mu > 0 with M - mu P > 0 for the exact M (M less its rounding bound
    ``qc_error``), proved by the Cholesky check of :func:`_positive_definite`, or 0: then
    y'My > mu y'Py. The estimate is the pencil's smallest eigenvalue (Li = L^-1, P = LL');
    halved until the check passes. (Taking the rounding off the estimate in the P metric,
    qc_error ||Li||^2, was 1e2-1e3 times the rate itself where P is ill-conditioned:
    lambda(P) from 7e-3 to 2e5 at 786 states, no rate proved.)"""
    Ms = Li @ M @ Li.T
    mu = float(np.linalg.eigvalsh((Ms + Ms.T) / 2)[0]) * (1 - 1e-3)
    if not mu > 0:
        return 0.0
    for _ in range(60):
        if _positive_definite(M - mu * P, qc_error):
            return mu
        mu *= 0.5
    return 0.0


class _OnPlane:
    """The bound in the coordinates z of the invariant hyperplane, y = T z (C23):
    y'K(s)y = z'(T'K(s)T)z, still >= 0 and non-decreasing in s."""

    def __init__(self, bound: RemainderBound, T: np.ndarray):
        self.bound, self.T = bound, T

    def K(self, s: float) -> np.ndarray:
        return self.T.T @ self.bound.K(s) @ self.T


def real_schur(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T, U, eigenvalues): the real Schur form A' = U T U' and the eigenvalues of A read
    off T's 1x1 and 2x2 diagonal blocks (no second O(n^3) eigenvalue solve)."""
    from scipy.linalg import schur

    T, U = schur(A.T, output="real")
    n, lam, k = T.shape[0], [], 0
    while k < n:
        if k + 1 < n and T[k + 1, k] != 0.0:
            lam += list(np.linalg.eigvals(T[k:k + 2, k:k + 2]))
            k += 2
        else:
            lam.append(T[k, k])
            k += 1
    return T, U, np.asarray(lam, complex)


def lyapunov_parts(schur_form, na: int) -> tuple[np.ndarray, np.ndarray]:
    """(P_a, P_f) with A'P + PA = -Q solved by P = P_a + r P_f for Q = diag(1 on the first
    ``na`` coordinates, r on the others): the equation is linear in Q, so two solves serve
    every ratio, on one real Schur form A' = U T U' (:func:`real_schur`; T X + X T' = -U'QU
    by LAPACK trsyl; at 786 states one Schur and two solves instead of five of each)."""
    from scipy.linalg.lapack import dtrsyl

    T, U = schur_form[:2]
    out = []
    for part in (np.arange(T.shape[0]) < na, np.arange(T.shape[0]) >= na):
        C = -(U[part].T @ U[part])                 # -U'QU for Q the 0/1 diagonal of part
        X, scale, info = dtrsyl(T, T, C, trana="N", tranb="T", isgn=1)
        if info < 0:
            raise NumericalError(f"trsyl argument {-info} illegal")
        Pp = U @ (X / scale) @ U.T
        out.append((Pp + Pp.T) / 2)
    return out[0], out[1]


def _candidate(model: Model, sep: Equilibrium, A: np.ndarray, f0: np.ndarray, ratio: float,
               plane: tuple[np.ndarray, np.ndarray] | None = None, parts=None):
    """(log volume, P, eps, c, mu) for Q = diag(1 on angles, ratio on frequencies).

    With no infinite bus (C23) ``A`` is df/dx restricted to the hyperplane sum(J delta_M) = 0,
    z = the state less the reference angle, y = T z: P solves the Lyapunov equation of A
    there, and the ellipsoid is {y on the hyperplane : z'Pz < c}, returned as the full
    matrix S'PS (S drops the reference angle; S T = I), so y'(S'PS)y = z'Pz."""
    N, nz = model.N, A.shape[0]
    na = nz - N                                   # angle coordinates (N, or N - 1)
    Pa, Pf_ = parts if parts is not None else lyapunov_parts(real_schur(A), na)
    P = Pa + ratio * Pf_
    Qc = -(A.T @ P + P @ A)                       # the Q this P really satisfies (to qe)
    qe = qc_rounding(A, P)
    try:
        L = np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return None
    Li = np.linalg.inv(L)
    if plane is None:
        Pf, bound = P, RemainderBound(model, sep, P, Li.T @ Li)
        Kz = bound
    else:
        T, S = plane
        Pf = S.T @ P @ S
        bound = RemainderBound(model, sep, Pf, T @ (Li.T @ Li) @ T.T)
        Kz = _OnPlane(bound, T)
    # beyond this s every angle difference may be pi: far past any useful level
    s_hi = np.pi / max(float(np.min(bound.rho[bound.rho > 0], initial=np.inf)), 1e-300)
    s = proved_level(Qc, Kz, s_hi, qc_error=qe)
    if s <= 0:
        return None
    mu = proved_rate(Qc - 2 * s * (1 + K_ROUND) * Kz.K(s), P, Li, qe)
    fP = float(np.sqrt(max(f0 @ Pf @ f0, 0.0)))
    eps = (2.0 * fP / mu * (1 + BOUND_INFLATION)) ** 2 if mu > 0 else np.inf
    c = s * s
    if not eps < c:
        return None
    logvol = 0.5 * nz * np.log(c) - float(np.sum(np.log(np.diag(L))))
    return logvol, Pf, eps, c, mu


def local_certificate(model: Model, sep: Equilibrium, *,
                      ratios: tuple[float, ...] = Q_RATIOS) -> LocalCertificate:
    """The proved ellipsoid of the SEP ``sep`` (docs/method.md C11), the largest in volume
    over the Q weights ``ratios``. Deterministic: no random numbers, no optimiser.
    Memoised per model on everything it depends on (x, p, iref, net, ratios), LRU-bounded."""
    key = (sep.x.tobytes(), sep.p.tobytes(), sep.iref.tobytes(), sep.net.tobytes(),
           tuple(ratios))
    return lru_memo(model.memo, "local_certificates", key,
                    lambda: _build_certificate(model, sep, ratios), CACHE_SIZE)


def _build_certificate(model: Model, sep: Equilibrium, ratios) -> LocalCertificate:
    A = np.asarray(model.jac_x(sep.x, sep.p, sep.iref, sep.net))
    f0 = model.eval_f(sep.x, sep.p, sep.iref, sep.net)
    xs, nx = sep.x.copy(), model.nx
    plane = None
    if model.coi and np.all(np.isfinite(A)):      # the structural zero removed (C19, C23)
        plane = coi_basis(model, sep.p)
        A = plane[1] @ A @ plane[0]
    sf = real_schur(A) if np.all(np.isfinite(A)) else None
    lam = sf[2] if sf is not None else np.array([np.nan])
    smax = float(np.max(lam.real))
    # a real part within round-off of 0 (D = 0: an undamped, marginal SEP, C17) is no decay
    # rate: no Lyapunov ellipsoid, whatever sign the round-off has
    if not np.all(np.isfinite(A)) or not smax < -round_off(lam):
        return LocalCertificate(xs, np.eye(nx), 0.0, 0.0, CertificateStatus.uncertified,
                                f"the post-fault SEP is not exponentially stable (max Re "
                                f"lambda = {smax:.3g}): no Lyapunov ellipsoid",
                                {"sigma": -smax})
    best = None
    parts = lyapunov_parts(sf, A.shape[0] - model.N)
    for r in ratios:
        cand = _candidate(model, sep, A, f0, r, plane, parts)
        if cand is not None and (best is None or cand[0] > best[0]):
            best = cand + (r,)
    if best is None:
        return LocalCertificate(xs, np.eye(nx), 0.0, 0.0, CertificateStatus.uncertified,
                                "the remainder bound leaves no level proved", {"sigma": -smax})
    logvol, P, eps, c, mu, r = best
    normal = None if plane is None else \
        np.concatenate([angle_weights(model, sep.p), np.zeros(model.N)])
    return LocalCertificate(xs, P, c, eps, CertificateStatus.proved,
                            f"dW/dt < 0 proved on {eps:.2e} <= W <= {c:.4g}",
                            {"sigma": -smax, "mu": mu, "q_ratio": r,
                             "log_volume": logvol, "residual": float(np.max(np.abs(f0)))},
                            normal)


def idle_certificate(model: Model, sep: Equilibrium, cert: LocalCertificate) -> LocalCertificate:
    """With current limiters, the proved ellipsoid cut to a level where no limiter can act
    (:func:`energyfn.model.limits.idle_level`, a bound): there the limited system is the unlimited
    one, for which dW/dt < 0 is proved, and every lower level set of W is forward invariant
    too (docs/method.md C20). Without limiters: ``cert`` itself."""
    if not model.switching or not cert.proved:
        return cert
    c = idle_level(model, sep, cert.reach(), cert.c)
    if c >= cert.c:
        return replace(cert, message=f"{cert.message}; no current limiter can act there")
    if c <= cert.eps:
        return replace(cert, c=0.0, status=CertificateStatus.uncertified,
                       message=f"{cert.message}, but a current limiter may act anywhere in it "
                               f"(bound of C20, C21): no proved region")
    return replace(cert, c=c, message=f"{cert.message}; cut to W <= {c:.4g}, where no current "
                                      f"limiter can act (bound of C20, C21)")
