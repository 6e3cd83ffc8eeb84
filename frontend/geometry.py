"""Two-view geometry on normalised (undistorted) coordinates: essential matrix → relative pose.

Convention (DESIGN): the result is ``T_cam0_cam1`` — it maps points of camera k+1 (cam1) into camera k
(cam0). OpenCV's ``recoverPose`` returns R, t with ``X1 = R X0 + t`` (that is ``T_cam1_cam0``); here
``R_cam0_cam1 = Rᵀ`` and ``t_dir_cam0 = -Rᵀ t / ‖t‖`` (direction of cam1's centre seen from cam0).

Steps: E by ``cv2.USAC_MAGSAC`` (fallback ``cv2.RANSAC``; ``cv2.error`` from degenerate input means "no
result") with the threshold in normalised units (``ransac_threshold_px / focal_px``); RANSAC inliers and
outliers are counted before ``recoverPose`` (which rewrites its mask) and ``recoverPose`` runs on the
inliers only; then the degeneracy checks:

* too few inliers, or fewer than half of them in front of both cameras → None;
* near-zero parallax: the median angle between inlier bearings after removing the rotation (a robust
  pure-rotation fit: homography RANSAC + Kabsch on the bearings) below ``min_parallax_px / focal_px``.
  Translation is then unobservable and E's rotation can flip to the "twisted pair" solution, so the
  result keeps the pure-rotation estimate and ``t_dir_cam0 = None`` (``translation_ok`` False), or
  is None when ``low_parallax="none"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from frontend.errors import FrontendError

LOW_PARALLAX = ("rotation_only", "none")
CHEIRALITY_MAX_DEPTH = 1e7   # recoverPose: triangulated depths (in baselines) up to this count as in front


@dataclass(frozen=True)
class GeometryConfig:
    ransac_threshold_px: float = 1.0   # epipolar (Sampson) threshold in pixels, divided by focal_px
    confidence: float = 0.999          # RANSAC confidence
    max_iters: int = 10000             # RANSAC iterations cap
    min_inliers: int = 15              # fewer E inliers → no result
    min_parallax_px: float = 0.5       # median rotation-compensated flow below this (px) → low parallax
    low_parallax: str = "rotation_only"  # "rotation_only": rotation, no translation; "none": no result
    refine: bool = False               # Gauss-Newton refinement of (R, t) (Huber on the Sampson error);
                                       # off: MAGSAC's polished E is already at the ML optimum here (30
                                       # synthetic poses: median rotation error 0.0130° → 0.0125°, max unchanged)
    refine_gate: float = 3.0           # refine on all correspondences within this × the RANSAC threshold


@dataclass(frozen=True)
class TwoViewResult:
    R_cam0_cam1: np.ndarray            # 3×3 rotation of T_cam0_cam1
    t_dir_cam0: Optional[np.ndarray]   # (3,) unit translation of T_cam0_cam1, None when unobservable
    inlier_mask: np.ndarray            # (K,) bool, RANSAC inliers among the input correspondences
    n_inliers: int                     # RANSAC inliers (before recoverPose)
    n_outliers: int                    # K − n_inliers
    parallax_deg: float                # median rotation-compensated parallax of the inliers
    method: str                        # "magsac" | "ransac"

    @property
    def translation_ok(self) -> bool:
        return self.t_dir_cam0 is not None

    def T_cam0_cam1(self, scale: float = 1.0) -> np.ndarray:
        """4×4 pose with translation ``scale × t_dir`` (zero translation when unobservable)."""
        T = np.eye(4)
        T[:3, :3] = self.R_cam0_cam1
        if self.t_dir_cam0 is not None:
            T[:3, 3] = scale * self.t_dir_cam0
        return T


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees."""
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _bearings(xy: np.ndarray) -> np.ndarray:
    b = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    return b / np.linalg.norm(b, axis=1, keepdims=True)


def kabsch(b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Rotation R minimising Σ‖b0 − R b1‖² (unit bearings N×3)."""
    C = b0.T @ b1
    U, _, Vt = np.linalg.svd(C)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _so3_exp(w: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(w)
    if th < 1e-12:
        return np.eye(3) + _skew(w)
    k = _skew(w / th)
    return np.eye(3) + np.sin(th) * k + (1 - np.cos(th)) * k @ k


def _sampson(R: np.ndarray, t: np.ndarray, x0h: np.ndarray, x1h: np.ndarray) -> np.ndarray:
    """Signed Sampson residuals of x1ᵀ E x0 with E = [t]× R (X1 = R X0 + t)."""
    E = _skew(t) @ R
    Ex0 = x0h @ E.T
    Etx1 = x1h @ E
    num = np.sum(x1h * Ex0, axis=1)
    den = np.sqrt(Ex0[:, 0] ** 2 + Ex0[:, 1] ** 2 + Etx1[:, 0] ** 2 + Etx1[:, 1] ** 2) + 1e-15
    return num / den


def refine_pose(R: np.ndarray, t: np.ndarray, x0: np.ndarray, x1: np.ndarray, iters: int = 10,
                huber: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton on the Sampson error over (R, unit t) with X1 = R X0 + t; numeric Jacobian (5 params)."""
    x0h = np.concatenate([x0, np.ones((len(x0), 1))], axis=1)
    x1h = np.concatenate([x1, np.ones((len(x1), 1))], axis=1)
    t = t / np.linalg.norm(t)

    def params_to(Rb, tb, p):
        Rn = _so3_exp(p[:3]) @ Rb
        # tangent basis of the sphere at tb
        a = np.array([1.0, 0, 0]) if abs(tb[0]) < 0.9 else np.array([0, 1.0, 0])
        e1 = np.cross(tb, a)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(tb, e1)
        tn = tb + p[3] * e1 + p[4] * e2
        return Rn, tn / np.linalg.norm(tn)

    r = _sampson(R, t, x0h, x1h)
    cost = float(r @ r)
    eps = 1e-7
    for _ in range(iters):
        J = np.empty((len(r), 5))
        for k in range(5):
            p = np.zeros(5)
            p[k] = eps
            Rk, tk = params_to(R, t, p)
            J[:, k] = (_sampson(Rk, tk, x0h, x1h) - r) / eps
        w = np.ones(len(r))
        if huber is not None:
            a = np.abs(r)
            w = np.where(a <= huber, 1.0, huber / np.maximum(a, 1e-15))
        JtW = J.T * w
        try:
            dp = -np.linalg.solve(JtW @ J + 1e-12 * np.eye(5), JtW @ r)
        except np.linalg.LinAlgError:
            break
        Rn, tn = params_to(R, t, dp)
        rn = _sampson(Rn, tn, x0h, x1h)
        cn = float(rn @ rn)
        if cn >= cost:
            break
        R, t, r, cost = Rn, tn, rn, cn
        if np.linalg.norm(dp) < 1e-10:
            break
    return R, t


def _essential(n0: np.ndarray, n1: np.ndarray, thr: float, cfg: GeometryConfig):
    for method, name in ((cv2.USAC_MAGSAC, "magsac"), (cv2.RANSAC, "ransac")):
        try:
            E, mask = cv2.findEssentialMat(n0, n1, np.eye(3), method=method, prob=cfg.confidence,
                                           threshold=thr, maxIters=cfg.max_iters)
        except cv2.error:
            continue
        if E is None or mask is None or E.shape[0] < 3:
            continue
        return E[:3].astype(np.float64), mask.ravel().astype(bool), name
    return None


def pure_rotation(n0: np.ndarray, n1: np.ndarray, thr: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Robust rotation-only fit: homography RANSAC inliers → Kabsch on bearings → re-select → refit.

    Returns (R_cam0_cam1, inlier bool mask) or None.
    """
    try:
        H, hm = cv2.findHomography(n0, n1, cv2.RANSAC, 2.0 * thr, maxIters=2000, confidence=0.999)
    except cv2.error:
        return None
    if H is None or hm is None or hm.sum() < 5:
        return None
    b0, b1 = _bearings(n0), _bearings(n1)
    inl = hm.ravel().astype(bool)
    R = kabsch(b0[inl], b1[inl])
    for _ in range(2):
        ang = np.arccos(np.clip(np.sum(b0 * (b1 @ R.T), axis=1), -1, 1))
        inl = ang < 3.0 * thr
        if inl.sum() < 5:
            return None
        R = kabsch(b0[inl], b1[inl])
    return R, inl


def two_view(norm0: np.ndarray, norm1: np.ndarray, config: GeometryConfig = GeometryConfig(), *,
             focal_px: float) -> TwoViewResult | None:
    """Relative pose ``T_cam0_cam1`` from K matched normalised coordinates (K,2) of frames k, k+1; None if degenerate."""
    if config.low_parallax not in LOW_PARALLAX:
        raise FrontendError(f"unknown low_parallax {config.low_parallax!r} (expected {', '.join(LOW_PARALLAX)})")
    if not focal_px > 0:
        raise FrontendError(f"focal_px must be positive, got {focal_px}")
    n0 = np.ascontiguousarray(norm0, dtype=np.float64).reshape(-1, 2)
    n1 = np.ascontiguousarray(norm1, dtype=np.float64).reshape(-1, 2)
    if n0.shape != n1.shape:
        raise FrontendError(f"correspondence arrays differ in shape: {n0.shape} vs {n1.shape}")
    K = len(n0)
    if K < max(8, config.min_inliers):
        return None
    thr = config.ransac_threshold_px / float(focal_px)
    est = _essential(n0, n1, thr, config)
    if est is None:
        return None
    E, inl, method = est
    n_in = int(inl.sum())
    if n_in < config.min_inliers:
        return None
    try:
        # the distanceThresh overload: the plain one drops points farther than 50 baselines, which at
        # frame-to-frame baselines (cm) and room depths (m) is nearly all of them
        good, R, t, _, _ = cv2.recoverPose(E, n0[inl], n1[inl], np.eye(3), distanceThresh=CHEIRALITY_MAX_DEPTH)
    except cv2.error:
        good, R, t = 0, None, None
    b0, b1 = _bearings(n0[inl]), _bearings(n1[inl])

    def median_parallax(R_c0c1: np.ndarray) -> float:
        return float(np.median(np.arccos(np.clip(np.sum(b0 * (b1 @ R_c0c1.T), axis=1), -1, 1))))

    rot = pure_rotation(n0[inl], n1[inl], thr)
    # parallax left after removing the best rotation: the pure-rotation fit (robust when the
    # translation is tiny) or E's rotation (when there is real parallax), whichever explains more
    candidates = [median_parallax(rot[0])] if rot is not None else []
    if R is not None:
        candidates.append(median_parallax(R.T))
    if not candidates:
        return None
    parallax = min(candidates)
    common = dict(inlier_mask=inl, n_inliers=n_in, n_outliers=K - n_in,
                  parallax_deg=float(np.degrees(parallax)), method=method)
    if parallax < config.min_parallax_px / float(focal_px):
        if config.low_parallax == "none" or rot is None:
            return None
        return TwoViewResult(R_cam0_cam1=rot[0], t_dir_cam0=None, **common)
    if R is None or good < 0.5 * n_in:
        return None
    t = t.ravel() / (np.linalg.norm(t) + 1e-300)
    if config.refine:
        # RANSAC's inlier set drops the tail of the noise distribution, which biases a fit on it alone:
        # re-gate all correspondences at refine_gate × threshold and refine with a Huber loss
        x0h = np.concatenate([n0, np.ones((K, 1))], axis=1)
        x1h = np.concatenate([n1, np.ones((K, 1))], axis=1)
        gate = np.abs(_sampson(R, t, x0h, x1h)) < config.refine_gate * thr
        if gate.sum() >= config.min_inliers:
            R, t = refine_pose(R, t, n0[gate], n1[gate], huber=thr)
    R_c0c1 = R.T
    t_c0c1 = -R.T @ t
    return TwoViewResult(R_cam0_cam1=R_c0c1, t_dir_cam0=t_c0c1 / np.linalg.norm(t_c0c1), **common)


# ---------------------------------------------------------------------------------------------
# Translation direction with a known rotation (IMU-aided two-view)

@dataclass(frozen=True)
class DirectionResult:
    t_dir_cam0: np.ndarray             # (3,) unit translation of T_cam0_cam1 (direction of cam1's centre in cam0)
    inlier_mask: np.ndarray            # (K,) bool, inliers of the 2-point RANSAC
    n_inliers: int                     # inlier count
    n_outliers: int                    # K − n_inliers
    parallax_deg: float                # median parallax of the inliers after removing the given rotation


def _epipolar_px(t: np.ndarray, R: np.ndarray, x0h: np.ndarray, x1h: np.ndarray, focal_px: float) -> np.ndarray:
    """Sampson distance (px) of x0ᵀ [t]ₓ R x1 = 0 for one (3,) or many (S,3) translations → (K,) or (S,K)."""
    Rx1 = x1h @ R.T                                    # (K,3)
    T = np.atleast_2d(t)                               # (S,3)
    # the cross products written out per component, broadcast (S,1) × (K,): the same arithmetic as np.cross on
    # (S,K,3) copies of the inputs (bit-identical), 2.5× faster at S = 200, K = 300
    t0, t1, t2 = T[:, 0:1], T[:, 1:2], T[:, 2:3]
    r0, r1, r2 = Rx1[:, 0], Rx1[:, 1], Rx1[:, 2]
    e0, e1, e2 = t1 * r2 - t2 * r1, t2 * r0 - t0 * r2, t0 * r1 - t1 * r0       # [t]ₓ R x1, (S,K) each
    a0, a1, a2 = x0h[:, 0], x0h[:, 1], x0h[:, 2]
    Etx0 = np.stack([a1 * t2 - a2 * t1, a2 * t0 - a0 * t2, a0 * t1 - a1 * t0], axis=2) @ R   # (x0 × t)ᵀ R
    num = a0 * e0 + a1 * e1 + a2 * e2
    den = e0 ** 2 + e1 ** 2 + Etx0[..., 0] ** 2 + Etx0[..., 1] ** 2
    err = np.abs(num) / np.sqrt(den + 1e-30) * focal_px
    return err[0] if np.ndim(t) == 1 else err


def direction_given_rotation(norm0: np.ndarray, norm1: np.ndarray, R_cam0_cam1: np.ndarray, *, focal_px: float,
                             threshold_px: float = 1.0, iterations: int = 200, min_inliers: int = 15,
                             min_parallax_px: float = 2.0, seed: int = 0) -> DirectionResult | None:
    """Unit translation of ``T_cam0_cam1`` from matched normalised coordinates (K,2) when its rotation is known
    (e.g. from the gyroscope): every match gives ``t · (R x1 × x0) = 0``, so two matches fix ``t``
    (2-point RANSAC, seeded), refined as the null vector over the inliers; the sign makes most inliers lie
    in front of both cameras. Unlike the essential matrix this stays well-posed for planar scenes.
    None when too few inliers agree or the rotation-compensated parallax is below ``min_parallax_px``."""
    n0 = np.ascontiguousarray(norm0, dtype=np.float64).reshape(-1, 2)
    n1 = np.ascontiguousarray(norm1, dtype=np.float64).reshape(-1, 2)
    if n0.shape != n1.shape:
        raise FrontendError(f"correspondence arrays differ in shape: {n0.shape} vs {n1.shape}")
    if not focal_px > 0:
        raise FrontendError(f"focal_px must be positive, got {focal_px}")
    R = np.asarray(R_cam0_cam1, dtype=np.float64)
    K = len(n0)
    if K < max(min_inliers, 2):
        return None
    x0h = np.concatenate([n0, np.ones((K, 1))], axis=1)
    x1h = np.concatenate([n1, np.ones((K, 1))], axis=1)
    b0, b1r = _bearings(n0), _bearings(n1) @ R.T
    par = np.arccos(np.clip(np.sum(b0 * b1r, axis=1), -1.0, 1.0))       # rotation-compensated parallax (rad)
    a = np.cross(x1h @ R.T, x0h)                                       # t ⟂ a_i
    rng = np.random.default_rng(seed)
    i = rng.integers(0, K, iterations)
    j = (i + rng.integers(1, K, iterations)) % K
    cand = np.cross(a[i], a[j])
    norms = np.linalg.norm(cand, axis=1)
    cand = cand[norms > 1e-12] / norms[norms > 1e-12, None]
    if len(cand) == 0:
        return None
    err = _epipolar_px(cand, R, x0h, x1h, focal_px)                   # (S,K)
    inl = err[int(np.argmax((err < threshold_px).sum(axis=1)))] < threshold_px
    for _ in range(3):                                                 # null vector over the inliers, re-gated
        if inl.sum() < min_inliers:
            return None
        w = a[inl] / (np.linalg.norm(a[inl], axis=1, keepdims=True) + 1e-30)
        t = np.linalg.eigh(w.T @ w)[1][:, 0]
        inl = _epipolar_px(t, R, x0h, x1h, focal_px) < threshold_px
    n_in = int(inl.sum())
    if n_in < min_inliers:
        return None
    parallax = float(np.median(par[inl]))
    if parallax * focal_px < min_parallax_px:
        return None
    # sign: depths s0, s1 of s0·x0 = s1·R x1 + t positive for most inliers
    s = _two_depths(np.stack([x0h[inl], -(x1h[inl] @ R.T)], axis=2), t)   # A_i: (3,2)
    if np.count_nonzero((s[:, 0] > 0) & (s[:, 1] > 0)) < np.count_nonzero((s[:, 0] < 0) & (s[:, 1] < 0)):
        t = -t
    return DirectionResult(t_dir_cam0=t / np.linalg.norm(t), inlier_mask=inl, n_inliers=n_in,
                           n_outliers=K - n_in, parallax_deg=float(np.degrees(parallax)))


def _two_depths(A: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Least-squares (s0, s1) of A_i [s0, s1]ᵀ = t for each (3,2) A_i → (n,2)."""
    AtA = np.einsum("nki,nkj->nij", A, A)
    Atb = np.einsum("nki,k->ni", A, t)
    det = AtA[:, 0, 0] * AtA[:, 1, 1] - AtA[:, 0, 1] ** 2
    det = np.where(np.abs(det) < 1e-30, 1e-30, det)
    s0 = (AtA[:, 1, 1] * Atb[:, 0] - AtA[:, 0, 1] * Atb[:, 1]) / det
    s1 = (AtA[:, 0, 0] * Atb[:, 1] - AtA[:, 0, 1] * Atb[:, 0]) / det
    return np.stack([s0, s1], axis=1)


def parallax_given_rotation(norm0: np.ndarray, norm1: np.ndarray, R_cam0_cam1: np.ndarray) -> float | None:
    """Median angle (rad) between matched bearings after removing the rotation ``R_cam0_cam1``; None without matches."""
    n0 = np.asarray(norm0, dtype=np.float64).reshape(-1, 2)
    if len(n0) == 0:
        return None
    b1r = _bearings(np.asarray(norm1, dtype=np.float64).reshape(-1, 2)) @ np.asarray(R_cam0_cam1, np.float64).T
    return float(np.median(np.arccos(np.clip(np.sum(_bearings(n0) * b1r, axis=1), -1.0, 1.0))))
