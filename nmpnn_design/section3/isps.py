"""ISPS certificate of the internal dynamics (Theorem 1, eqs. (10)–(14)), derived correctly.

With y_d(η) = kη + v(η) (5), v(η) = −κ gᵀP1η (9), κ = k_c / (‖g‖²(1 − β2 σ_min(P1))),
A = F + gk and z1 = y_d(η) − e, the closed loop (6) is
η̇ = Aη + g v(η) − g e + Δη(z1, η), and for L1 = ½ηᵀP1η (10), with w = P1η and
s = gᵀw (a scalar),

.. math::

    \\dot L_1 = -\\tfrac12 \\eta^T Q_1 \\eta - \\kappa s^2 - s e + w^T \\Delta_\\eta .

Corrected chain (docs/errata.md, erratum 4).  The sector bound (2) with
|z1| ≤ ‖k‖‖η‖ + |κ||s| + |e| gives wᵀΔη ≤ ‖w‖(c0 + β1‖η‖ + c1|κ||s| + c1|e|),
which is (8).  Young's inequality c1|s|‖w‖ ≤ θs² + c1²‖w‖²/(4θ), θ ∈ (0, 1), gives

.. math::

    \\dot L_1 \\le -\\eta^T M(\\kappa, \\theta) \\eta + D\\|\\eta\\| + L\\|\\eta\\||e|, \\quad
    M = \\tfrac12 Q_1 - \\beta_1\\bar\\sigma I + \\kappa h h^T
        - |\\kappa| (\\theta h h^T + \\tfrac{c_1^2}{4\\theta} P_1^2),

with h = P1 g, D = c0 σ̄(P1), L = ‖P1 g‖ + c1 σ̄(P1).  With m = λ_min(M) and
ε1, ε2 > 0 (completing squares) this is dL1/dt ≤ −a‖η‖² + b|e|² + d with
a = m − ε1 − ε2, b = L²/(4ε2), d = D²/(4ε1).  Differences to the printed proof:

* the quadratic term is −½Q1m‖η‖², not −Q1m‖η‖² (the paper's ½ of L1 is lost);
* g v(η) acts only along g: in dim η > 1, −κs² vanishes for η ⊥ P1g, so the
  printed step −k_c‖w‖²/σ_min(P1) and "k_c large enough" do not hold; here
  a large |κ| can even make M indefinite (the c1|κ||s|‖w‖ term);
* in the scalar case the choice θ = c1/(2|g|) is exact and gives
  m = (|a_cl| − β1)p + κ(1 − β2)g²p² for κ ≥ 0 (p = P1, a_cl = F + gk);
* the printed (12) uses ε1 = ε2 = 1 (the "−2") and (c1 + ‖g‖)σ̄ for L.

Every certificate is verified directly on the box with the *true* Δη: dense
sampling and :func:`nmpnn_design.proofs.prover.prove` of
−a‖η‖² + b e² + d − dL1/dt > 0.  The result is non-vacuous only when the
ultimate set {L1 ≤ ½σ̄(b E² + d)/a} lies inside the η-box; that is checked too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple, Optional

import casadi as ca
import numpy as np
import scipy.linalg

from ..core import format as _format
from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.progress import Progress, Reporter
from ..core.sets import Box
from ..core.verdict import Verdict

__all__ = ["E_FACTORS", "SEARCH_PROOFS", "chain_matrices", "chain_decay", "admissible_kappa", "complete_squares",
           "chain_decays", "ChainBound", "PaperChain", "ISPSCertificate", "closed_loop_expressions",
           "origin_jacobian", "isps_margin_function", "inner_error_range", "level_in_box",
           "certify_isps", "tolerable_error"]

#: Young parameters θ tried in the chain (the scalar-exact c1/(2‖g‖) is always added).
_THETA_GRID = tuple(np.concatenate([np.logspace(-4, -1, 25), np.linspace(0.1, 0.95, 35)]))
#: Inflations of d tried when proving the ISPS inequality (relative to the dL1/dt scale).
_D_INFLATIONS = (0.0, 1e-4, 1e-3, 1e-2, 5e-2)
#: Fractions of a_lin (the decay rate of L1 at the origin) of the fitted candidates (a, b, d).
_FIT_FRACTIONS = (0.9, 0.7, 0.5, 0.3, 0.1)
#: Fractions of the e-range tried when the certificate is vacuous on the full range.
E_FACTORS = (1.0, 0.5, 0.25, 0.125, 0.0625)
#: Budget of the whole search for the region of :func:`certify_isps`, in proofs' budgets (25 × 200 000 boxes by
#: default, a few seconds here; the search needs up to 151 proofs when nothing is proved).
SEARCH_PROOFS = 25


# -- chain algebra -------------------------------------------------------------------
def _thetas(c1: float, g_norm: float) -> tuple:
    if c1 == 0.0:
        return (0.0,)
    extra = c1 / (2.0 * g_norm)
    return tuple(sorted(set(_THETA_GRID) | ({extra} if 0.0 < extra < 1.0 else set())))


def chain_matrices(P1, Q1, g, beta1: float, c1: float, theta: float) -> tuple:
    """(M0, M_plus, M_minus) with M(κ, θ) = M0 + κ M_plus (κ ≥ 0) or M0 + |κ| M_minus (κ < 0).

    See the module docstring: M0 = ½Q1 − β1σ̄(P1)I, M_± = ±hhᵀ − θhhᵀ − c1²/(4θ)P1², h = P1g.
    """
    P1, Q1, g = np.asarray(P1, float), np.asarray(Q1, float), np.asarray(g, float).ravel()
    n = P1.shape[0]
    sig_max = float(np.linalg.eigvalsh(P1).max())
    h = P1 @ g
    hh = np.outer(h, h)
    young = 0.0 if c1 == 0.0 else (c1 / (2.0 * math.sqrt(theta))) ** 2
    m0 = 0.5 * Q1 - beta1 * sig_max * np.eye(n)
    m_plus = (1.0 - theta) * hh - young * P1 @ P1
    m_minus = -(1.0 + theta) * hh - young * P1 @ P1
    return m0, m_plus, m_minus


def chain_decay(P1, Q1, g, beta1: float, c1: float, kappa: float) -> tuple:
    """m(κ) = max over θ of λ_min(M(κ, θ)) and the maximising θ (corrected (11)).

    Returns
    -------
    (m, theta) : (float, float)
        dL1/dt ≤ −m‖η‖² + D‖η‖ + L‖η‖|e| wherever the sector bound (2) holds.
    """
    m, theta = chain_decays(P1, Q1, g, beta1, c1, [kappa])
    return float(m[0]), float(theta[0])


def chain_decays(P1, Q1, g, beta1: float, c1: float, kappas) -> tuple:
    """:func:`chain_decay` at every κ of ``kappas`` at once: (m, θ) as arrays of the shape of ``kappas``.

    Every θ of the grid and every κ in one stack of symmetric eigenvalue problems; the same arithmetic
    as :func:`chain_matrices`, element by element whatever the number of κ (the first maximising θ on ties).
    """
    P1, Q1, g = np.asarray(P1, float), np.asarray(Q1, float), np.asarray(g, float).ravel()
    kappas = np.asarray(kappas, float).ravel()
    thetas = np.array(_thetas(c1, float(np.linalg.norm(g))))
    n = P1.shape[0]
    sig_max = float(np.linalg.eigvalsh(P1).max())
    h = P1 @ g
    hh = np.outer(h, h)
    young = np.zeros_like(thetas) if c1 == 0.0 else (c1 / (2.0 * np.sqrt(thetas))) ** 2
    m0 = 0.5 * Q1 - beta1 * sig_max * np.eye(n)
    m, theta = np.empty(kappas.size), np.empty(kappas.size)
    for sign, rows in ((1.0, np.nonzero(kappas >= 0)[0]), (-1.0, np.nonzero(kappas < 0)[0])):
        if rows.size == 0:
            continue
        slope = (sign - thetas)[:, None, None] * hh - (young[:, None, None] * P1) @ P1
        mat = m0 + np.abs(kappas[rows])[:, None, None, None] * slope
        lam = np.linalg.eigvalsh(0.5 * (mat + np.swapaxes(mat, -1, -2))).min(axis=-1)
        best = np.argmax(lam, axis=1)
        m[rows], theta[rows] = lam[np.arange(rows.size), best], thetas[best]
    return m, theta


def _positive_interval(m0, m1) -> Optional[tuple]:
    """{t ≥ 0 : m0 + t m1 ≻ 0} (an open interval, possibly empty or unbounded).

    The boundary points are the real roots of det(m0 + t m1) = 0 (generalised
    eigenvalues of the pencil); the set is convex, so testing one point between
    consecutive roots decides it.
    """
    with np.errstate(all="ignore"):
        roots = scipy.linalg.eigvals(m0, -m1)
    real = sorted({float(r.real) for r in roots
                   if np.isfinite(r) and abs(r.imag) <= 1e-9 * (1 + abs(r.real)) and r.real > 0})
    edges = [0.0] + real + [math.inf]

    def pd(t):
        return float(np.linalg.eigvalsh(0.5 * ((m0 + t * m1) + (m0 + t * m1).T)).min()) > 0

    for lo, hi in zip(edges[:-1], edges[1:]):
        mid = 2.0 * lo + 1.0 if math.isinf(hi) else 0.5 * (lo + hi)
        if pd(mid):
            return lo, hi
    return None


def admissible_kappa(P1, Q1, g, beta1: float, c1: float) -> list:
    """Open κ-intervals on which m(κ) > 0 for some θ (the correct form of (13)).

    Returns a sorted list of merged ``(lo, hi)`` intervals (``±inf`` allowed).
    """
    g = np.asarray(g, float).ravel()
    pieces = []
    for theta in _thetas(c1, float(np.linalg.norm(g))):
        m0, mp, mm = chain_matrices(P1, Q1, g, beta1, c1, theta)
        plus = _positive_interval(m0, mp)
        if plus is not None:
            pieces.append(plus)
        minus = _positive_interval(m0, mm)
        if minus is not None:
            pieces.append((-minus[1], -minus[0]))
    pieces.sort()
    merged = []
    for lo, hi in pieces:
        if merged and lo <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], hi))
        else:
            merged.append((lo, hi))
    return merged


def complete_squares(m: float, D: float, L: float, E: float) -> Optional[tuple]:
    """(a, b, d, ε1, ε2) from dL1 ≤ −m‖η‖² + D‖η‖ + L‖η‖|e| by completing squares.

    D‖η‖ ≤ ε1‖η‖² + D²/(4ε1) and L‖η‖|e| ≤ ε2‖η‖² + L²|e|²/(4ε2).  The ε that
    minimise the ultimate radius² (bE² + d)/a for |e| ≤ E are, with
    x = LE/2 and y = D/2, ε1 = (m/2)·y/(x+y), ε2 = (m/2)·x/(x+y): then a = m/2
    and the radius is (D + LE)/m, the same as from the uncompleted inequality.
    (The printed (12) takes ε1 = ε2 = 1.)  Returns None when m ≤ 0.
    """
    if not m > 0:
        return None
    x, y = 0.5 * L * max(E, 0.0), 0.5 * D
    if x == 0.0:                      # no e-term needed on the range; keep one for e ≠ 0
        x = y if y > 0 else 1.0
    e1, e2 = 0.5 * m * y / (x + y), 0.5 * m * x / (x + y)
    a = m - e1 - e2
    b = L ** 2 / (4 * e2)
    d = D ** 2 / (4 * e1) if e1 > 0 else 0.0
    return a, b, d, e1, e2


# -- the certificate -----------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, repr=False)
class ChainBound(Verdict):
    """The corrected inequality chain of Theorem 1 for the chosen κ.

    ``holds`` is False when the chain does not apply (m ≤ 0, or
    the e-range lets z1 = y_d(η) − e leave the box on which the sector bound (2) was
    proved); ``method`` "numeric" (eigenvalues in floating point).
    """

    holds: bool
    m: float
    theta: float
    D: float
    L: float
    a: Optional[float]
    b: Optional[float]
    d: Optional[float]
    epsilon1: Optional[float]
    epsilon2: Optional[float]
    reason: str

    _key_numbers = ("m", "theta", "a", "b", "d")

    @property
    def method(self) -> str:
        return "numeric"

    @property
    def witness(self) -> None:
        return None

    def to_dict(self) -> dict:
        return dataclass_to_dict(self) | {"valid": self.holds} | self.protocol_dict()


@dataclass(frozen=True, kw_only=True, repr=False)
class PaperChain(Verdict):
    """The printed (12)–(13) evaluated for this design, and whether (12) is true.

    a = Q1m + σ_min(P1)(k_c − β1) − 2, b = ((c1 + ‖g‖)σ̄(P1))²/4, d = (c0σ̄(P1))²/4.
    ``condition13`` is the printed (13) (a > 0).  ``holds`` is the
    verdict on the printed (12) itself, checked on the box
    with the true Δη: False with a witness means the paper's chain claims more than
    is true; None when the printed (13) fails (the chain claims nothing) or the
    proof is undecided.
    """

    a: float
    b: float
    d: float
    condition13: bool
    holds: Optional[bool]
    method: str
    witness: Optional[dict]
    witness_value: Optional[float]
    reason: str

    _key_numbers = ("a", "b", "d", "witness_value")

    def to_dict(self) -> dict:
        return dataclass_to_dict(self) | {"claim_holds": self.holds} | self.protocol_dict()


@dataclass(frozen=True, kw_only=True, repr=False)
class ISPSCertificate(Verdict):
    """dL1/dt ≤ −a‖η‖² + b|e|² + d on η-box × e-range, L1 = ½ηᵀP1η (eqs. 10–14).

    Attributes
    ----------
    holds : bool or None
        True: the inequality is proved on the box with a > 0 *and* the ultimate
        set for sup|e| = E lies inside the η-box (so it is not vacuous).
        False: no such certificate (see ``reason``; e.g. the origin is unstable).
        None: not decided (proof undecided within its budget).
    a, b, d : float or None
        The certified constants (d includes ``d_inflation``).
    source : str
        ``"chain"`` (corrected Theorem 1) or ``"fitted"`` (LP on samples).
    method : str
        ``"proved"`` (branch and bound) or ``"sampled"`` (proof undecided).
    e_range : tuple
        The e-interval covered; ``e_range_source`` says where it came from:
        ``"z1-box"`` (largest symmetric interval keeping z1 = y_d − e in the z1 box
        for every η in the box) or ``"user"``.
    level_box : float
        Largest ℓ with {L1 ≤ ℓ} inside the η-box.
    level_ultimate : float or None
        ½σ̄(P1)(bE² + d)/a: every solution staying in the box ends in {L1 ≤ this}.
    tolerable_error : float or None
        Largest sup|e| (≤ E) for which the ultimate set lies inside the η-box.
    linearization_eigenvalues : ndarray
        Eigenvalues of ∂η̇/∂η at (η, e) = (0, 0) for the true closed loop.
    chain, paper_chain : ChainBound, PaperChain
    notes : tuple of str
        Where the paper's argument claims more than is true, said explicitly.
    search_boxes : int
        Boxes evaluated by all the proofs of the search (the work done; at most :data:`SEARCH_PROOFS` × the
        per-proof budget).
    witness : dict or None
        ``{"unstable_eigenvalue": λ}`` when the certificate fails because the
        linearisation at the origin is unstable, else None.
    """

    holds: Optional[bool]
    a: Optional[float]
    b: Optional[float]
    d: Optional[float]
    d_inflation: float
    source: Optional[str]
    method: str
    e_range: tuple
    e_range_source: str
    eta_box: dict
    sigma_min: float
    sigma_max: float
    level_box: float
    level_ultimate: Optional[float]
    tolerable_error: Optional[float]
    n_samples: int
    sampled_min_residual: Optional[float]
    proof: Optional[dict]
    linearization_eigenvalues: np.ndarray
    chain: ChainBound
    paper_chain: PaperChain
    notes: tuple
    search_boxes: int
    reason: str

    _key_numbers = ("a", "b", "d", "e_range", "tolerable_error")

    @property
    def witness(self) -> Optional[dict]:
        eigs = np.asarray(self.linearization_eigenvalues)
        if self.holds is False and eigs.size and float(np.max(eigs.real)) > 0:
            return {"unstable_eigenvalue": complex(eigs[int(np.argmax(eigs.real))])}
        return None

    def ultimate_bound(self, sup_e: float) -> Optional[float]:
        """Ultimate bound on ‖η‖ for sup|e| = ``sup_e`` (eq. 14), or None when not certified.

        ‖η‖ ≤ sqrt(σ̄/σ_min · (b sup_e² + d)/a), valid for solutions that stay in the
        box; returns None when sup_e exceeds ``tolerable_error`` (the ultimate set
        would leave the η-box, the local certificate then says nothing).
        """
        if not self.holds or sup_e < 0 or self.tolerable_error is None or sup_e > self.tolerable_error:
            return None
        return math.sqrt(self.sigma_max / self.sigma_min * (self.b * sup_e ** 2 + self.d) / self.a)

    def eq14(self, theta: float = 0.5) -> Optional[dict]:
        """Eq. (14): dL1/dt ≤ −α(‖η‖) for ‖η‖ ≥ χ(|e|) + c, α(r) = (1−θ)a r²,
        χ(s) = sqrt(b/(θa)) s, c = sqrt(d/(θa))."""
        if not self.holds or not 0 < theta < 1:
            return None
        return {"alpha_coefficient": (1 - theta) * self.a, "chi_slope": math.sqrt(self.b / (theta * self.a)),
                "c": math.sqrt(self.d / (theta * self.a)), "theta": theta}

    def small_gain_form(self) -> Optional[dict]:
        """Constants in the form of eq. (54): dV1 ≤ −k11‖x1‖² + γ11‖x2‖² + γ12‖δ‖² (+ offset).

        x1 = η, x2 = e (scalar; if x2 is the error-dynamics state ξ with e = cᵀξ,
        use γ11‖c‖²), δ absent (γ12 = 0) and the ISPS offset d kept separately
        (the paper's Remark: ISPS, not ISS, unless d = 0).
        """
        if not self.holds:
            return None
        return {"V1": "L1 = 1/2 eta^T P1 eta", "x1": "eta", "x2": "e", "k11": self.a,
                "gamma11": self.b, "gamma12": 0.0, "offset": self.d,
                "valid_for": {"eta": self.eta_box, "e": list(self.e_range)}}

    def to_dict(self) -> dict:
        d = dataclass_to_dict(self) | self.protocol_dict()
        d["eq14"] = self.eq14()
        d["small_gain_form"] = self.small_gain_form()
        d["ultimate_bound_at_tolerable_error"] = (None if self.tolerable_error is None
                                                  else self.ultimate_bound(self.tolerable_error))
        return d


def closed_loop_expressions(plant, k, P1, kappa: float) -> tuple:
    """(η, e, η̇, dL1/dt) as SX with the true Δη: η̇ = f_η(y_d(η) − e, η), (6)."""
    eta = plant.eta
    e = ca.SX.sym("e")
    k = np.asarray(k, float).ravel()
    P1 = np.asarray(P1, float)
    gain = k - kappa * (P1 @ plant.g)            # y_d(η) = (k − κ gᵀP1) η
    y_d = ca.mtimes(ca.DM(gain).T, eta)
    z1 = plant.z[0]
    eta_dot = ca.substitute(plant.f_eta, z1, y_d - e)
    dL1 = ca.mtimes(ca.mtimes(eta.T, ca.DM(P1)), eta_dot)
    return eta, e, eta_dot, dL1


def origin_jacobian(plant, k, P1, kappa: float) -> np.ndarray:
    """∂η̇/∂η at (η, e) = (0, 0) for the true closed loop (6); its eigenvalues decide local
    stability of the η-subsystem (Lyapunov's indirect method)."""
    eta, e, eta_dot, _ = closed_loop_expressions(plant, k, P1, kappa)
    jac = np.array(ca.Function("J", [eta, e], [ca.jacobian(eta_dot, eta)])(np.zeros(plant.n_eta), 0.0))
    return jac.reshape(plant.n_eta, plant.n_eta)


def isps_margin_function(plant, k, P1, kappa: float, a: float, b: float, d: float) -> ca.Function:
    """The statement the ISPS certificate proves: ``−a‖η‖² + b e² + d − dL1/dt(η, e) > 0``
    (eqs. 10–14 with the true Δη), as the Function the prover and the verifier both use."""
    eta, e, _, dL1 = closed_loop_expressions(plant, k, P1, kappa)
    r = -a * ca.sumsqr(eta) + b * e ** 2 + d - dL1
    return ca.Function("isps_margin", [eta, e], [r], ["eta", "e"], ["margin"])


def inner_error_range(gain, eta_box: Box, z1_range: tuple, corners: Optional[np.ndarray] = None) -> float:
    """Largest E with y_d(η) − e ∈ z1-range for all η in the box and |e| ≤ E (y_d = gain·η is linear);
    ``corners``: ``eta_box.corners()`` when the caller has them already."""
    values = (eta_box.corners() if corners is None else corners) @ np.asarray(gain, float).ravel()
    return float(min(z1_range[1] - values.max(), values.min() - z1_range[0]))


def level_in_box(P1, eta_box: Box) -> float:
    """Largest ℓ with the ellipsoid {½ηᵀP1η ≤ ℓ} inside the box: max |η_i| on it is sqrt(2ℓ(P1⁻¹)_ii)."""
    inv_diag = np.diag(np.linalg.inv(P1))
    room = np.minimum(eta_box.upper, -eta_box.lower)
    if np.any(room <= 0):
        return 0.0
    return float(np.min(room ** 2 / (2.0 * inv_diag)))


def certify_isps(plant, *, k, P1, Q1, kappa: float, k_c: float, c: tuple, beta1: float,
                 eta_box: Box, z1_range: tuple, e_range: Optional[tuple] = None,
                 max_boxes: Optional[int] = None, n_random: int = 20000, seed: int = 0,
                 progress: Progress = None) -> ISPSCertificate:
    """Build and verify an ISPS certificate (a, b, d) for the closed loop (6).

    The region is part of the choice: the e-range is the largest of ``E_FACTORS`` × the default
    (or user) e-range on which a candidate (a, b, d) is proved with its ultimate set inside the
    η-box (so the tolerable |e| is positive); the reason states it.

    Parameters
    ----------
    plant : NormalFormPlant
    k : array (n_eta,)
        Gain of (5).
    P1, Q1 : arrays (n_eta, n_eta)
        Eq. (7).
    kappa, k_c : float
        κ = k_c/(‖g‖²(1 − β2σ_min(P1))) of (9), and k_c itself (for the printed chain).
    c : (c0, c1, c2)
        Proved sector constants (2) on ``z1_range`` × ``eta_box``.
    beta1 : float
        β1 of (8).
    e_range : (lo, hi), optional
        e-interval to certify; default: the largest symmetric interval that keeps
        z1 = y_d(η) − e in ``z1_range`` (then the chain's sector bound applies).
    max_boxes : int, optional
        Budget of each proof, in box evaluations (default :data:`~nmpnn_design.proofs.prover.PROOF_BOXES`); the
        whole search for the region has :data:`SEARCH_PROOFS` times it: every call of
        :func:`~nmpnn_design.proofs.prover.prove` gets at most what is left, and no smaller e-range is tried once it
        is spent (the search then says so).  Counts, not seconds: the search, its outcome and its work done
        (``search_boxes``) are the same on every machine, and ``verify`` re-runs it for an undecided claim.
    progress : None, bool or callable, optional
        Told ``progress(stage, fraction of the search, 1)`` before each candidate's proof
        (:mod:`nmpnn_design.core.progress`).
    """
    from ..proofs.prover import PROOF_BOXES
    from ..proofs.prover import prove as prove_within

    budget = _ProofBudget(PROOF_BOXES if max_boxes is None else int(max_boxes), prove_within)
    search = _ISPSSearch(plant, k=k, P1=np.asarray(P1, float), Q1=np.asarray(Q1, float), kappa=kappa, c=c,
                         beta1=beta1, eta_box=eta_box, z1_range=z1_range, e_range=e_range, n_random=n_random,
                         seed=seed, progress=progress, budget=budget)
    paper = search.paper_chain(k_c)
    # With y_d(Ω_η) outside the z1 box no e-range keeps z1 in its operating set: the verdict is False
    # whatever is proved, so nothing is searched.
    no_room = search.source_e == "z1-box" and search.E_inner <= 0
    if no_room:
        found, factor = _Attempt(None, [], search.chain_at(0.0), (0.0, 0.0), 0), 1.0
    else:
        found, factor = search.search_region()
    search.report("ISPS certificate: done", 1.0)
    return search.certificate(found, factor, paper, no_room)


class _ProofBudget:
    """The budget of the whole search, :data:`SEARCH_PROOFS` proofs' worth of box evaluations."""

    def __init__(self, per_proof: int, prove_within: Callable):
        self.per_proof = per_proof
        self.total = SEARCH_PROOFS * per_proof
        self.spent = 0
        self._prove_within = prove_within

    def left(self) -> int:
        """Box evaluations still left to the search."""
        return self.total - self.spent

    def prove(self, *args):
        """:func:`~nmpnn_design.proofs.prover.prove` with at most one proof's budget and at most the rest of the
        search's, counting the boxes it evaluated."""
        result = self._prove_within(*args, max_boxes=max(min(self.per_proof, self.left()), 1))
        self.spent += result.n_boxes
        return result


class _Best(NamedTuple):
    """A candidate (a, b, d) that passed: its rank (proved, ultimate set inside the η-box, −level), its source,
    its constants before inflation, the result of :func:`_prove_with_inflation` and its ultimate level."""
    rank: tuple
    source: str
    a: float
    b: float
    d: float
    result: dict
    level: float

    @property
    def certified(self) -> bool:
        """Proved, with the ultimate set inside the η-box."""
        return bool(self.rank[0] and self.rank[1])


class _Attempt(NamedTuple):
    """What one e-range gave: the best candidate (or None), what was tried, the corrected chain, the e-range and
    the number of samples."""
    best: Optional[_Best]
    tried: list
    chain: ChainBound
    e_range: tuple
    n_samples: int

    @property
    def certified(self) -> bool:
        """A proved, non-vacuous certificate was found on this e-range."""
        return self.best is not None and self.best.certified


def _error_range(e_range: Optional[tuple], E_inner: float, z1_range: tuple) -> tuple:
    """The e-range to certify, ``(source, e_lo, e_hi, E = sup|e|, notes)``: by default the largest symmetric
    interval keeping z1 = y_d(η) − e in the z1 box, else the user's (a finite interval containing 0)."""
    if e_range is None:
        source_e = "z1-box"
        E = max(E_inner, 0.0)
        e_lo, e_hi = -E, E
    else:
        source_e = "user"
        e_lo, e_hi = (float(v) for v in e_range)
        if not (math.isfinite(e_lo) and math.isfinite(e_hi)) or e_lo > e_hi or e_lo > 0 or e_hi < 0:
            raise InputError(f"must be a finite interval containing 0, got {e_range!r}", "e_range")
        E = max(-e_lo, e_hi)
    notes = []
    if E > E_inner:
        notes.append(f"the e-range lets z1 = y_d(η) − e leave the z1 box {list(z1_range)}: the "
                     "inequality is verified with the model's Δη outside the operating set there")
    if E_inner <= 0:
        notes.append(f"y_d(η) leaves the z1 box {list(z1_range)} on the η-box (max margin {E_inner:.4g}): "
                     "z1 cannot stay in its operating set even with e = 0")
    return source_e, e_lo, e_hi, E, notes


class _ISPSSearch:
    """The steps of :func:`certify_isps` and the state they share: the closed loop (6), the corrected chain's
    constants, the e-range, the samples of each e-range tried (cached), the proof budget and the notes."""

    def __init__(self, plant, *, k, P1, Q1, kappa, c, beta1, eta_box, z1_range, e_range, n_random, seed,
                 progress, budget: _ProofBudget):
        self.plant, self.k, self.P1, self.Q1, self.kappa, self.beta1 = plant, k, P1, Q1, kappa, beta1
        self.eta_box, self.n_random, self.seed = eta_box, n_random, seed
        self.progress, self.budget = Reporter(progress), budget
        g = plant.g
        self.c0, self.c1, _ = (float(x) for x in c)
        eig_p = np.linalg.eigvalsh(P1)
        self.sig_min, self.sig_max = float(eig_p.min()), float(eig_p.max())
        gain = np.asarray(k, float).ravel() - kappa * (P1 @ g)
        self.E_inner = inner_error_range(gain, eta_box, z1_range)
        self.source_e, self.e_lo, self.e_hi, self.E, self.notes = _error_range(e_range, self.E_inner, z1_range)

        eta, e, _, dL1 = closed_loop_expressions(plant, k, P1, kappa)
        self.jac = origin_jacobian(plant, k, P1, kappa)
        self.lin_eigs = np.linalg.eigvals(self.jac)

        # corrected chain
        self.m, self.theta = chain_decay(P1, Q1, g, beta1, self.c1, kappa)
        self.D = self.c0 * self.sig_max
        self.L = float(np.linalg.norm(P1 @ g)) + self.c1 * self.sig_max
        self.level_box = level_in_box(P1, eta_box)
        self._dL1 = ca.Function("dL1", [ca.vertcat(eta, e)], [dL1])
        self._sampled = {}

    def report(self, stage: str, fraction: float) -> None:
        """Tell ``progress`` the stage and the fraction of the search done."""
        self.progress(stage, fraction, 1.0)

    def residual_fn(self, a: float, b: float, d: float) -> ca.Function:
        """The margin −a‖η‖² + b e² + d − dL1/dt the proofs show positive (:func:`isps_margin_function`)."""
        return isps_margin_function(self.plant, self.k, self.P1, self.kappa, a, b, d)

    def samples(self, lo: float, hi: float) -> tuple:
        """η-box × [lo, hi] with its samples (grid, corners, random): ``(box, points, dL1, ‖η‖², e²)``, cached."""
        if (lo, hi) not in self._sampled:
            box = self.eta_box.product(Box(("e",), np.array([lo]), np.array([hi])))
            points = np.vstack([box.grid(_per_axis(box.dim)), box.corners(), box.sample(self.n_random, self.seed)])
            dl1 = np.array(self._dL1.map(points.shape[0])(points.T)).ravel()
            self._sampled[(lo, hi)] = box, points, dl1, np.sum(points[:, :-1] ** 2, axis=1), points[:, -1] ** 2
        return self._sampled[(lo, hi)]

    def chain_at(self, E_cert: float) -> ChainBound:
        """The corrected chain (13) completed to (a, b, d) for sup|e| = ``E_cert`` (erratum 4)."""
        m, theta, D, L = self.m, self.theta, self.D, self.L
        sq = complete_squares(m, D, L, E_cert)
        none = dict(a=None, b=None, d=None, epsilon1=None, epsilon2=None)
        if not E_cert <= self.E_inner:
            return ChainBound(holds=False, m=m, theta=theta, D=D, L=L, **none,
                              reason=f"the e-range lets z1 = y_d − e leave the z1 box (needs |e| ≤ "
                                     f"{self.E_inner:.4g}): the sector bound (2) does not apply")
        if sq is None:
            return ChainBound(holds=False, m=m, theta=theta, D=D, L=L, **none,
                              reason=f"m = λ_min(M(κ, θ)) = {m:.4g} ≤ 0: the corrected (13) fails "
                                     "for this k_c")
        a, b, d, e1, e2 = sq
        return ChainBound(holds=True, m=m, theta=theta, D=D, L=L, a=a, b=b, d=d, epsilon1=e1,
                          epsilon2=e2, reason=f"m = {m:.6g} (θ = {theta:.4g}); a = m − ε1 − ε2, "
                                              f"ε chosen for sup|e| = {E_cert:.4g}")

    def paper_chain(self, k_c: float) -> PaperChain:
        """The printed chain (12)–(13), checked on the full e-range; notes where the printed proof claims more
        than is true (erratum 4)."""
        Q1m = float(np.linalg.eigvalsh(self.Q1).min())
        a_p = Q1m + self.sig_min * (k_c - self.beta1) - 2.0
        b_p = ((self.c1 + float(np.linalg.norm(self.plant.g))) * self.sig_max) ** 2 / 4.0
        d_p = (self.c0 * self.sig_max) ** 2 / 4.0
        paper = _check_paper_chain(self.budget.prove, self.residual_fn, *self.samples(self.e_lo, self.e_hi),
                                   a_p, b_p, d_p)
        if self.plant.n_eta > 1:
            self.notes.append("dim η > 1: g v(η) acts only along g, so the printed step "
                              "ηᵀP1 g v ≤ −k_c‖w‖²/σ_min(P1) of (11) does not hold and 'k_c large enough' "
                              "in (13) is not a valid conclusion; the chain here uses −κ(gᵀP1η)² only")
        if paper.holds is False:
            self.notes.append(f"the printed (12) with a = {a_p:.4g}, b = {b_p:.4g}, d = {d_p:.4g} is false on "
                              f"this box: {paper.reason}")
        self.notes.append("the printed (11) has −Q1m‖η‖²; for L1 = ½ηᵀP1η it is −½Q1m‖η‖² (erratum 4)")
        return paper

    def _candidates(self, chain: ChainBound, dl1, eta_sq, e_sq, E_cert: float):
        """Candidates ``(source, a, b, d)``: the chain first; the fitted LPs only when it does not suffice."""
        if chain.holds:
            yield "chain", chain.a, chain.b, chain.d
        yield from _fitted_candidates(dl1, eta_sq, e_sq, E_cert, self.jac, self.P1, self.sig_max)

    def attempt(self, index: int, factor: float) -> _Attempt:
        """Best certificate on η-box × factor·[e_lo, e_hi].

        d is inflated only while the ultimate set stays inside the η-box (d < d_max): a vacuous
        certificate is not worth a proof."""
        lo, hi, E_cert = factor * self.e_lo, factor * self.e_hi, factor * self.E
        box, points, dl1, eta_sq, e_sq = self.samples(lo, hi)
        scale = float(max(np.max(np.abs(dl1)), 1e-12))
        chain = self.chain_at(E_cert)
        best, tried = None, []
        for j, (source, a, b, d) in enumerate(self._candidates(chain, dl1, eta_sq, e_sq, E_cert)):
            self.report(f"ISPS certificate: |e| ≤ {factor:g}·E, candidate {j + 1} ({source})",
                        (index + j / (1 + len(_FIT_FRACTIONS))) / len(E_FACTORS))
            d_max = 2.0 * a * self.level_box / self.sig_max - b * E_cert ** 2
            result = _prove_with_inflation(self.budget.prove, self.residual_fn, box, points, dl1, eta_sq, e_sq,
                                           a, b, d, scale, d_max=d_max)
            tried.append(f"{source} (a={a:.3g}): {result['reason']}")
            if result["verdict"] not in ("proved", "sampled"):
                continue
            level = 0.5 * self.sig_max * (b * E_cert ** 2 + result["d"]) / a
            rank = (result["verdict"] == "proved", level < self.level_box, -level)
            if best is None or rank > best.rank:
                best = _Best(rank, source, a, b, d, result, level)
            if best.certified:
                break
        return _Attempt(best, tried, chain, (lo, hi), len(points))

    def search_region(self) -> tuple:
        """The region, ``(attempt, factor)``: the largest e-range (full, then shrunk by :data:`E_FACTORS`) with a
        proved, non-vacuous certificate; else (none found, or the budget spent) the full e-range's attempt."""
        first = None
        for index, factor in enumerate(E_FACTORS):
            if index and self.budget.left() <= 0:
                self.notes.append(f"the search budget ({self.budget.total} boxes) was spent before the e-range "
                                  f"{factor:g}·E could be tried")
                return first, E_FACTORS[0]
            found = self.attempt(index, factor)
            first = found if first is None else first
            if found.certified:
                if factor < 1.0:
                    lo, hi = found.e_range
                    self.notes.append(f"no non-vacuous certificate on the full e-range [{self.e_lo:.4g}, "
                                      f"{self.e_hi:.4g}]; certified on the reduced range [{lo:.4g}, {hi:.4g}]")
                return found, factor
        return first, E_FACTORS[0]

    def _failure_reason(self, no_room: bool, tried: list) -> str:
        """Why no candidate passed: an unstable origin, no room in the z1 box, or the failed candidates."""
        if bool(np.any(self.lin_eigs.real > 0)):
            why = ("the origin is unstable: the linearisation at (η, e) = (0, 0) has eigenvalues "
                   f"{_format.eigenvalues(self.lin_eigs)} (Lyapunov's indirect method), so no ISPS certificate "
                   "with a > 0 exists near η = 0")
        elif no_room:
            why = (f"y_d(η) leaves the z1 box on the η-box (needs margin > 0, has {self.E_inner:.4g}): no e-range "
                   "keeps z1 in its operating set, so ISPS with input e cannot be shown (nothing searched)")
        else:
            why = "no candidate (a, b, d) with a > 0 passed the sampled check"
        if tried:
            why += "; tried: " + "; ".join(tried)
        return why

    def _verdict(self, best: _Best, method: str, factor: float, e_range: tuple, tolerable) -> tuple:
        """``(holds, reason)`` of a passed candidate: vacuous (ultimate set not inside the η-box), no positive
        tolerable |e|, proved, or sampled only."""
        lo, hi = e_range
        E_cert = max(-lo, hi)
        if best.level >= self.level_box:
            return False, (f"dL1/dt ≤ −a‖η‖² + b e² + d {method} on the box, but the ultimate set "
                           f"{{L1 ≤ {best.level:.4g}}} for sup|e| = {E_cert:.4g} is not inside the η-box (largest "
                           f"level inside: {self.level_box:.4g}), also on the reduced e-ranges tried (notes): the "
                           "certificate is vacuous on this box")
        if not (tolerable is not None and tolerable > 0):
            return False, (f"dL1/dt ≤ −a‖η‖² + b e² + d {method} on η-box × e ∈ [{lo:.4g}, {hi:.4g}], but the "
                           "e-range has no positive |e|: ISPS with input e is not shown")
        if method == "proved":
            region = (f"region Ω_η × |e| ≤ {E_cert:.4g} ({factor:g} × the {self.source_e} e-range, the largest of "
                      f"{list(E_FACTORS)} × it with a proved, non-vacuous certificate)")
            return True, (f"proved on η-box × e ∈ [{lo:.4g}, {hi:.4g}] ({best.source} constants; "
                          f"{best.result['reason']}); ultimate set {{L1 ≤ {best.level:.4g}}} inside the η-box "
                          f"(largest level {self.level_box:.4g}); {region}")
        return None, (f"sampled only, proof undecided ({self.budget.spent} boxes evaluated by the search): "
                      f"{best.result['reason']}")

    def certificate(self, found: _Attempt, factor: float, paper: PaperChain, no_room: bool) -> ISPSCertificate:
        """The :class:`ISPSCertificate` of the region found (a failed one when no candidate passed)."""
        common = dict(e_range=found.e_range, e_range_source=self.source_e, eta_box=self.eta_box.to_dict(),
                      sigma_min=self.sig_min, sigma_max=self.sig_max, level_box=self.level_box,
                      n_samples=found.n_samples, linearization_eigenvalues=self.lin_eigs, chain=found.chain,
                      paper_chain=paper, notes=tuple(self.notes), search_boxes=self.budget.spent)
        best = found.best
        if best is None:
            return ISPSCertificate(holds=False, a=None, b=None, d=None, d_inflation=0.0, source=None,
                                   method="sampled", level_ultimate=None, tolerable_error=None,
                                   sampled_min_residual=None, proof=None,
                                   reason=self._failure_reason(no_room, found.tried), **common)
        d = best.result["d"]
        lo, hi = found.e_range
        tolerable = tolerable_error(best.a, best.b, d, self.sig_max, self.level_box, max(-lo, hi))
        method = "proved" if best.result["verdict"] == "proved" else "sampled"
        holds, reason = self._verdict(best, method, factor, found.e_range, tolerable)
        return ISPSCertificate(holds=holds, a=best.a, b=best.b, d=d, d_inflation=d - best.d, source=best.source,
                               method=method, level_ultimate=best.level, tolerable_error=tolerable,
                               sampled_min_residual=best.result["sampled_min"], proof=best.result["proof"],
                               reason=reason, **common)


def _per_axis(dim: int, budget: int = 40000) -> int:
    return max(3, min(61, int(budget ** (1.0 / dim))))


def tolerable_error(a, b, d, sig_max, level_box, E) -> Optional[float]:
    """Largest s ≤ E with ½σ̄(b s² + d)/a < level_box."""
    room = 2.0 * a * level_box / sig_max - d
    if room <= 0:
        return None
    s = math.inf if b == 0 else math.sqrt(room / b)
    return float(min(s, E))


def _check_paper_chain(prove, residual_fn, box, points, dl1, eta_sq, e_sq, a, b, d) -> PaperChain:
    """Is the printed (12) true on the box?  Only asked when the printed (13) holds (a > 0)."""
    if not a > 0:
        return PaperChain(a=a, b=b, d=d, condition13=False, holds=None, method="exact", witness=None,
                          witness_value=None,
                          reason=f"the printed (13) fails (a = {a:.4g} ≤ 0): the paper's chain claims "
                                 "nothing for this k_c")
    res = -a * eta_sq + b * e_sq + d - dl1
    i = int(np.argmin(res))
    if res[i] < 0:
        wit = dict(zip(box.names, map(float, points[i])))
        return PaperChain(a=a, b=b, d=d, condition13=True, holds=False, method="sampled", witness=wit,
                          witness_value=float(res[i]),
                          reason=f"−a‖η‖² + b e² + d − dL1/dt = {res[i]:.4g} < 0 at {_fmt(wit)}")
    proof = prove(residual_fn(a, b, d), box, ">=", 0.0)
    return PaperChain(a=a, b=b, d=d, condition13=True, holds=proof.holds,
                      method="proved" if proof.holds is not None else "sampled",
                      witness=proof.witness, witness_value=proof.witness_value, reason=proof.reason)


def _fmt(point: dict) -> str:
    return _format.point(point, digits=4)


def _fitted_candidates(dl1, eta_sq, e_sq, E, jac, P1, sig_max) -> list:
    """(a, b, d) fitted to the samples for a few values of a (weaker, true bounds).

    For each a = fraction × a_lin, with a_lin = λ_min(−sym(P1 J)) the decay rate of L1 at the origin
    (J the linearisation), the LP  min b E² + d  s.t.  b e_i² + d ≥ r_i = dL1_i + a‖η_i‖², b, d ≥ 0,
    solved in closed form: with e_i² ≤ E² every feasible line b s + d (s = e²) is non-decreasing, so the
    optimum is R = max(0, max r_i), reached by every b in [0, b_max] with d = R − bE²,
    b_max = min(R/E², min over e_i² < E² of (R − r_i)/(E² − e_i²)) when a sample with e_i² = E² attains
    R (else b_max = 0).  Of these optima the one with the smallest d (b = b_max: the tightest bound at
    e = 0) is taken — a stated rule where an interior-point solver returned an arbitrary point of the
    optimal face.  Candidates come sorted by their ultimate level.
    """
    sym = P1 @ jac
    a_lin = float(np.linalg.eigvalsh(-0.5 * (sym + sym.T)).min())
    if a_lin <= 0:
        return []
    E2 = max(E, 1e-6) ** 2
    at_edge = e_sq >= E2 * (1 - 1e-12)
    found = []
    for frac in _FIT_FRACTIONS:
        a = frac * a_lin
        r = dl1 + a * eta_sq
        R = max(0.0, float(r.max()))
        b = 0.0
        if at_edge.any() and float(r[at_edge].max()) >= R:
            inner = ~at_edge
            slopes = (R - r[inner]) / (E2 - e_sq[inner]) if inner.any() else np.array([math.inf])
            b = max(0.0, min(R / E2, float(slopes.min())))
        d = R - b * E2
        d += max(0.0, float(np.max(r - b * e_sq - d)))     # rounding: every sample satisfied exactly
        found.append((0.5 * sig_max * (b * E ** 2 + d) / a, ("fitted", a, b, d)))
    found.sort(key=lambda t: t[0])
    return [c for _, c in found]


def _prove_with_inflation(prove, residual_fn, box, points, dl1, eta_sq, e_sq, a, b, d, scale,
                          d_max: float = math.inf) -> dict:
    """Sampled check, then prove −a‖η‖² + b e² + d' − dL1 > 0 for d' = d + δ·scale, δ from
    :data:`_D_INFLATIONS` with d' < ``d_max`` (beyond it the certificate would be vacuous).

    The weakest statement (largest d') first: when it is not proved, the stronger ones are not tried
    (one proof instead of five for a candidate that fails); when it is, d' is tightened down the
    ladder until a proof fails, and the smallest proved d' is kept."""
    res = -a * eta_sq + b * e_sq + d - dl1
    sampled_min = float(res.min())
    if sampled_min < 0:
        i = int(np.argmin(res))
        return {"verdict": "refuted", "d": d, "sampled_min": sampled_min, "proof": None,
                "reason": f"sampled residual {sampled_min:.4g} < 0 at {_fmt(dict(zip(box.names, points[i])))}"}
    ladder = [d + rel * scale for rel in _D_INFLATIONS if d + rel * scale < d_max]
    if not ladder:
        return {"verdict": "sampled", "d": d, "sampled_min": sampled_min, "proof": None,
                "reason": "sampled only (its ultimate set leaves the η-box: not worth a proof)"}
    proved, failed = None, None
    for d_try in reversed(ladder):
        proof = prove(residual_fn(a, b, d_try), box, ">", 0.0)
        if not proof.holds:
            failed = proof
            break
        proved = (d_try, proof)
    if proved is not None:
        d_try, proof = proved
        return {"verdict": "proved", "d": d_try, "sampled_min": sampled_min,
                "proof": proof.to_dict(), "reason": proof.reason}
    return {"verdict": "sampled", "d": d, "sampled_min": sampled_min, "proof": failed.to_dict(),
            "reason": failed.reason}
