"""Visual-servo control laws: each returns the camera twist V = (v m/s, w rad/s).

All three share one call, ``twist(f_px, f_ref_px, fdot_ref_px_s, J_hat, dt_s)``:
the current features, the reference the law regulates to (the plan f(t) for the
tracking SMC; the fixed desired features for IBVS and PD-SMC), the reference's
rate (px/s), the estimated image Jacobian of eq. 3 (8, 6) in px, and the sample
time. The error is e = f - f_ref, current minus reference (docs/paper.md erratum to eq. 1).

In the per-iteration reading of the experiments (docs/paper.md), dt = 1 iteration and
the gains are per iteration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: |e| (px) below which sgn(e) of eq. 11 is taken as 0. The projection's rounding (about 1e-13 px)
#: must not switch the sliding term where the error is exactly zero (a plan starting on the
#: measured features), or two equal computations written differently part by Ks dt.
SGN_DEADBAND_PX = 1e-9


def sgn(e: np.ndarray) -> np.ndarray:
    """sgn(e) of eq. 11, zero within SGN_DEADBAND_PX of zero."""
    return np.where(np.abs(e) > SGN_DEADBAND_PX, np.sign(e), 0.0)


@dataclass(frozen=True)
class AdaptiveGain:
    """A gain that grows as the error shrinks (after ViSP's vpAdaptiveGain).

    lambda(x) = (l0 - linf) exp(-slope x / (l0 - linf)) + linf: l0 at x = 0, linf as x
    grows, slope the derivative's magnitude at 0. Equal l0 and linf give a constant.
    """

    l0: float
    linf: float
    slope: float

    def __post_init__(self):
        if not (self.l0 > 0 and self.linf > 0 and self.slope >= 0):
            raise ValueError(
                f"adaptive gain needs L0 > 0, LINF > 0, SLOPE >= 0, got {self.l0:g},{self.linf:g},{self.slope:g}"
            )
        if self.l0 < self.linf:  # the exponent's sign flips: lambda would fall below zero and without bound
            raise ValueError(
                f"adaptive gain needs L0 (the gain at zero error) >= LINF, got {self.l0:g} < {self.linf:g}"
            )

    def __call__(self, x):
        """lambda(x): a number for a number, an array (each case's) for an array."""
        a = self.l0 - self.linf
        x = np.asarray(x, dtype=float)
        lam = np.full(x.shape, self.linf) if a == 0.0 else a * np.exp(-self.slope * x / a) + self.linf
        return float(lam) if lam.ndim == 0 else lam


#: Relative size of R's smallest diagonal entry below which a stacked case's least squares falls
#: back to the SVD solver (a near-singular J: coincident or collinear features).
QR_RANK_TOL = 1e-9


def pinv_apply(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """pinv(J) @ r: the Moore-Penrose solution of eq. 5 and eq. 11; J (8, 6) and r (8,), or a stack of
    cases, J (B, 8, 6) and r (B, 8).

    One case goes by SVD (``lstsq``): well defined for a singular J too (coincident or
    collinear features, the camera on a singular pose): singular values below numpy's default
    cutoff are dropped, so the twist stays the minimum-norm least-squares one instead of
    blowing up. (The normal equations J^T J x = J^T r are about 6 us cheaper per step but
    square the condition number and return garbage, not an error, near a singular J.)
    A stack goes by Householder QR, all cases in one call, and by SVD only for a case whose R
    has a diagonal entry below QR_RANK_TOL of its largest: for a full-rank J the same solution
    to rounding (about 1e-12 of the twist), at a fraction of a per-case SVD's cost.
    """
    if J.ndim == 2:
        return np.linalg.lstsq(J, r, rcond=None)[0]
    Q, R = np.linalg.qr(J)
    d = np.abs(np.diagonal(R, axis1=1, axis2=2))
    ok = d.min(axis=1) > QR_RANK_TOL * d.max(axis=1)
    x = np.empty((J.shape[0], J.shape[2]))
    if ok.any():
        x[ok] = np.linalg.solve(R[ok], Q[ok].transpose(0, 2, 1) @ r[ok][..., None])[..., 0]
    for i in np.flatnonzero(~ok):
        x[i] = np.linalg.lstsq(J[i], r[i], rcond=None)[0]
    return x


def smc_twist(J_hat: np.ndarray, e_px: np.ndarray, fdot_ref_px_s: np.ndarray, kp: float, ks: float) -> np.ndarray:
    """Eq. 11: V = pinv(J_hat) (f_dot - Kp e - Ks sgn(e)), e = f - f(t); one case or a stack (pinv_apply)."""
    return pinv_apply(J_hat, fdot_ref_px_s - kp * e_px - ks * sgn(e_px))


def ibvs_twist(J_hat: np.ndarray, e_px: np.ndarray, lam: float, adaptive: AdaptiveGain | None = None) -> np.ndarray:
    """Eq. 5: V = -lambda pinv(J_hat) e, e = f - fd; with ``adaptive``, lambda = adaptive(x) with x the
    largest |component| of pinv(J_hat) e (each case's own, over a stack)."""
    v = pinv_apply(J_hat, e_px)
    if adaptive is None:
        return -lam * v
    return -np.asarray(adaptive(np.max(np.abs(v), axis=-1)))[..., None] * v


def pdsmc_twist(
    J_hat: np.ndarray, e_px: np.ndarray, e_dot_px_s, kp: float, kd: float, eta: float, phi: float
) -> np.ndarray:
    """PD-SMC (docs/paper.md form): sigma = Kp e + Kd e_dot, V = -pinv(J_hat) (sigma + eta sat(sigma / phi))."""
    sigma = kp * e_px + kd * e_dot_px_s
    return -pinv_apply(J_hat, sigma + eta * np.clip(sigma / phi, -1.0, 1.0))


@dataclass
class IBVS:
    """Classic proportional IBVS, eq. 5: V = -lambda pinv(J_hat) e, regulating to fd.

    With ``adaptive``, lambda = adaptive(x) with x the largest component of
    pinv(J_hat) e, the twist before the gain (as ViSP's vpServo evaluates its
    adaptive gain).
    """

    lam: float
    adaptive: AdaptiveGain | None = None
    tracks_plan = False

    def reset(self) -> None:
        pass

    def twist(self, f_px, f_ref_px, fdot_ref_px_s, J_hat, dt_s) -> np.ndarray:
        return ibvs_twist(J_hat, f_px - f_ref_px, self.lam, self.adaptive)


@dataclass
class SMC:
    """The proposed sliding-mode tracking law, eq. 11, on the surface s = e (eq. 6).

    V = pinv(J_hat) (f_dot - Kp e - Ks sgn(e)), e = f - f(t). Kp in 1/s, Ks in px/s.
    """

    kp: float
    ks: float
    tracks_plan = True

    def reset(self) -> None:
        pass

    def twist(self, f_px, f_ref_px, fdot_ref_px_s, J_hat, dt_s) -> np.ndarray:
        return smc_twist(J_hat, f_px - f_ref_px, fdot_ref_px_s, self.kp, self.ks)


@dataclass
class PDSMC:
    """Hybrid PD-SMC baseline (ref. [23]) in the standard form of docs/paper.md.

    sigma = Kp e + Kd e_dot, V = -pinv(J_hat) (Kp e + Kd e_dot + eta sat(sigma / phi)),
    e = f - fd, e_dot by backward difference (zero on the first step: no derivative
    kick). Its gains are not in the paper; ours are calibrated (config/profiles.yaml).
    """

    kp: float
    kd: float
    eta: float
    phi: float
    tracks_plan = False
    _e_prev: np.ndarray | None = field(default=None, repr=False)

    def reset(self) -> None:
        self._e_prev = None

    def twist(self, f_px, f_ref_px, fdot_ref_px_s, J_hat, dt_s) -> np.ndarray:
        e = f_px - f_ref_px
        e_dot = 0.0 if self._e_prev is None else (e - self._e_prev) / dt_s
        self._e_prev = e
        return pdsmc_twist(J_hat, e, e_dot, self.kp, self.kd, self.eta, self.phi)


def scale_twist_to_limits(V, max_linear_m_s: float | None = None, max_angular_rad_s: float | None = None):
    """Scale the whole twist (keeping its direction) until |v| and |w| are within the camera limits.

    As the robot body scales its joint-rate vector into Table 1's limits (eq. 12), the
    free camera's twist is scaled as a whole, so the camera keeps moving along the
    screw the law asked for, only slower. V is (6,) or (B, 6); a limit of None is no
    limit. Returns the scaled twist and the peak ratio max(|v| / v_max, |w| / w_max)
    before scaling (> 1: it was scaled down).
    """
    V = np.asarray(V, dtype=float)
    ratio = np.zeros(V.shape[:-1])
    if max_linear_m_s is not None:
        ratio = np.maximum(ratio, np.linalg.norm(V[..., :3], axis=-1) / max_linear_m_s)
    if max_angular_rad_s is not None:
        ratio = np.maximum(ratio, np.linalg.norm(V[..., 3:], axis=-1) / max_angular_rad_s)
    over = ratio > 1.0
    if not np.any(over):
        return V, ratio
    return np.where(over[..., None], V / np.where(over, ratio, 1.0)[..., None], V), ratio


@dataclass(frozen=True)
class GainCheck:
    """Eq. 24 evaluated for a depth-uncertainty bound."""

    ks: float
    ks_required: float
    delta_min: float
    delta_max: float

    @property
    def satisfied(self) -> bool:
        return self.ks > self.ks_required


def smc_gain_condition(
    ks: float, eta: float, fdot_max_px_s: float, depth_ratio_bounds: tuple[float, float]
) -> GainCheck:
    """Eq. 24: Ks > (eta + Delta_max |f_dot|) / (1 + Delta_min).

    ``depth_ratio_bounds`` = (min, max) of Z_hat / Z over the run, so (eq. A6)
    Delta = Z_hat / Z - 1 lies in [Delta_min, Delta_max]. The worst case of the
    feedforward mismatch uses max |Delta|; 1 + Delta_min must stay positive (a
    depth estimate of the right sign), else no Ks suffices.
    """
    rmin, rmax = depth_ratio_bounds
    if not 0 < rmin <= rmax:
        raise ValueError(f"depth ratio bounds must satisfy 0 < min <= max, got {depth_ratio_bounds!r}")
    dmin, dmax = rmin - 1.0, rmax - 1.0
    worst = max(abs(dmin), abs(dmax))
    return GainCheck(ks, (eta + worst * fdot_max_px_s) / (1.0 + dmin), dmin, dmax)


CONTROLLERS = ("smc", "pd-smc", "ibvs")


def make_controller(name: str, kp: float, ks: float, pdsmc: dict | None = None, adaptive: AdaptiveGain | None = None):
    """A controller by CLI name: ``smc`` (eq. 11), ``pd-smc`` (docs/paper.md form) or ``ibvs`` (eq. 5,
    with an optional adaptive gain, which only IBVS takes)."""
    if adaptive is not None and name != "ibvs":
        raise ValueError(f"an adaptive gain is for the ibvs controller, not {name!r}")
    if name == "smc":
        return SMC(kp=kp, ks=ks)
    if name == "ibvs":
        return IBVS(lam=kp, adaptive=adaptive)
    if name == "pd-smc":
        p = pdsmc or {}
        return PDSMC(kp=p["kp"], kd=p["kd"], eta=p["eta"], phi=p["phi"])
    raise ValueError(f"unknown controller {name!r} (smc, pd-smc, ibvs)")
