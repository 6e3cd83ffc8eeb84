"""Visual-inertial initialisation from a moving start: the first state from feature tracks and the IMU alone.

A closed-form alignment in the spirit of Martinelli's (IJCV 2014) and VINS-Mono's, over the tracks of the first
``window_s`` seconds, in the first body frame B0:

1. **Gyroscope bias, first guess.** The rotation of each pair of frames 3 apart, from its essential matrix
   (RANSAC), against the gyroscope's integrated rotation: the median of the pairs' Gauss–Newton steps.
2. **Rotations and preintegration.** ``R_0i`` from the gyroscope (bias removed) and ``Δp_0i`` (the double integral
   of the rotated specific force, gravity excluded), so the body's position is
   ``p_i = v0·t_i + ½·g0·t_i² + Δp_0i``, with the start velocity ``v0`` and gravity ``g0`` unknown (both in B0).
3. **Linear solve** (the first guess of the rest). Observation of feature f in frame i: its bearing
   ``d_if = R_0i R_bc u_if`` (unit, B0) is parallel to ``P_f − c_i``, with the camera centre
   ``c_i = p_i + R_0i t_bc``; so ``d × (P_f − v0·t_i − ½·g0·t_i²) = d × (Δp_0i + R_0i t_bc)``, linear in
   ``(v0, g0, P_f)`` (the points eliminated by Schur complement).
4. **Gauss–Newton on the ray angles** over ``(v0, g0, gyroscope bias, P_f)``, with a weak prior on the bias (the
   algebraic error of 3 shrinks the scene towards the cameras under pixel noise). Features whose rays miss by
   more than ``max_residual_deg`` (moving objects that passed RANSAC) are dropped and it is solved again; then
   ``|g0|`` is fixed to gravity (a 2-DoF correction of its direction, as VINS-Mono's RefineGravity).
5. **Start state** at frame 0: roll/pitch from ``g0``, yaw 0, position 0, velocity ``R_wb·v0``, the gyroscope bias,
   a zero accelerometer bias.

It fails (:class:`MotionInitError`, with the reason) when the motion cannot tell these apart: too few tracks, a
camera that barely moves (median parallax under ``min_parallax_deg`` once the gyroscope's rotation is removed), an
unconstrained ``|g0|`` more than ``max_gravity_error`` off, or a fit whose covariance leaves the velocity or the
tilt uncertain. The accelerometer bias and the IMU's lever arm are neglected (the smoother estimates the bias
afterwards).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import gtsam
import numpy as np

from backend.errors import BackendError
from backend.imu import DEFAULT_MAX_GAP_NS, ImuSamples, StartState, pose_matrix, window_segments
from backend.imu_only import rotation_between


class MotionInitError(BackendError):
    """The moving-start initialisation could not find a trustworthy start state."""


@dataclass(frozen=True)
class MotionInitConfig:
    """Settings of :func:`motion_start` (and of the smoother's start priors after it)."""

    window_s: float = 2.0              # tracks and IMU of the first this many seconds
    frame_step: int = 2                # every this many frames enter the alignment (and the rotation pairs)
    min_obs: int = 4                   # a track enters with at least this many observations
    min_features: int = 15             # fewer tracks than this: no initialisation
    min_parallax_deg: float = 1.0      # median angle between a track's first and last ray (rotation removed) below
                                       #   this: the camera barely moves, no initialisation
    ransac_px: float = 1.0             # essential-matrix RANSAC threshold of the rotation pairs, pixels
    max_residual_deg: float = 0.5      # a feature whose median ray misses its point by more than this is dropped
    max_gravity_error: float = 0.1     # the unconstrained |g0| must be within this fraction of gravity
    max_velocity_sigma_m_s: float = 0.05   # the fit's start-velocity standard deviation must be at most this …
    max_tilt_sigma_deg: float = 0.5    # … and its gravity-direction one at most this (else the motion did not tell)
    rot_sigma_rad: float = 0.05        # smoother prior on the start orientation (roll/pitch from the alignment) …
    vel_sigma_m_s: float = 0.5         # … and on the start velocity (validation replay, 30 s from frames 1100 and
                                       #   1700: 0.021 / 0.057 m ATE vs 0.025 / 0.066 with 0.02 rad and 0.1 m/s;
                                       #   the accelerometer bias, neglected here, leaves 0.1–0.4 m/s errors)
    gyro_bias_sigma: float = 5e-3      # smoother prior on the gyroscope bias, rad/s

    def __post_init__(self) -> None:
        if not (self.window_s > 0 and self.frame_step >= 1 and self.min_obs >= 2 and self.min_features >= 3):
            raise BackendError("MotionInitConfig: window_s > 0, frame_step >= 1, min_obs >= 2, min_features >= 3")
        if not (self.ransac_px > 0 and self.max_residual_deg > 0 and 0 < self.max_gravity_error < 1):
            raise BackendError("MotionInitConfig: ransac_px, max_residual_deg > 0 and max_gravity_error in (0, 1)")


@dataclass(frozen=True)
class MotionInitResult:
    """What :func:`motion_start` found."""

    start: StartState             # the state at the first frame
    gravity_free_m_s2: float      # |g0| of the unconstrained solve (a check of the alignment)
    features: int                 # tracks used in the final solve
    residual_deg: float           # median angle between a ray and its point, final solve
    frames: int                   # frames in the alignment
    velocity_sigma_m_s: float     # largest standard deviation of the start velocity (from the fit's covariance)
    tilt_sigma_deg: float         # largest standard deviation of the gravity direction


class _Imu:
    """IMU of the window in the body frame, cut at the frame times."""

    def __init__(self, samples: ImuSamples, t_ns: np.ndarray, R_body_imu: np.ndarray, max_gap_ns: int):
        segs = [window_segments(samples, int(t0), int(t1), max_gap_ns) for t0, t1 in zip(t_ns[:-1], t_ns[1:])]
        self.acc = np.concatenate([a for a, _, _ in segs]) @ R_body_imu.T     # (S,3) steps of every interval,
        self.gyr = np.concatenate([g for _, g, _ in segs]) @ R_body_imu.T     #   body frame
        self.dt = np.concatenate([d for _, _, d in segs])
        self.bounds = np.concatenate([[0], np.cumsum([len(d) for _, _, d in segs])])   # interval i: steps b_i…b_i+1

    def _steps(self, bg: np.ndarray) -> np.ndarray:
        """Exp((ω − bg)·dt) of every IMU step (S,3,3), batched Rodrigues."""
        phi = (self.gyr - bg) * self.dt[:, None]
        th = np.linalg.norm(phi, axis=1)
        K = _hat_rows(phi)
        small = th < 1e-9
        a = np.where(small, 1.0, np.sin(th) / np.where(small, 1.0, th))
        b = np.where(small, 0.5, (1 - np.cos(th)) / np.where(small, 1.0, th) ** 2)
        return np.eye(3)[None] + a[:, None, None] * K + b[:, None, None] * (K @ K)

    def rotations(self, bg: np.ndarray) -> list[np.ndarray]:
        """R_0i for every frame (R_00 = I) with gyroscope bias ``bg``."""
        return self.positions(bg)[0]

    def positions(self, bg: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """(R_0i, Δp_0i) for every frame: gravity-free double integral of the specific force, in B0 (midpoint)."""
        steps = self._steps(bg)
        R, v, p = np.eye(3), np.zeros(3), np.zeros(3)
        Rs, ps = [R], [p]
        for lo, hi in zip(self.bounds[:-1], self.bounds[1:]):
            for s in range(lo, hi):
                R1 = R @ steps[s]
                d = self.dt[s]
                a_b0 = 0.5 * (R + R1) @ self.acc[s]
                p = p + v * d + 0.5 * d * d * a_b0
                v = v + d * a_b0
                R = R1
            Rs.append(R)
            ps.append(p)
        return Rs, ps


def _pair_rotations(tracks: list[tuple[np.ndarray, np.ndarray]], focal_px: float, ransac_px: float
                    ) -> list[tuple[int, int, np.ndarray]]:
    """(i, j, R_ci_cj) from the essential matrix of entries i and j = i + 3 of ``tracks`` (ids, normalised xy):
    a gap of several frames makes a rotation error a smaller share of the bias's effect."""
    out = []
    for i, j in [(i, i + 3) for i in range(len(tracks) - 3)]:
        (ia, xa), (ib, xb) = tracks[i], tracks[j]
        _, a, b = np.intersect1d(ia, ib, return_indices=True)
        if len(a) < 12:
            continue
        p0, p1 = xa[a].astype(np.float64), xb[b].astype(np.float64)
        try:
            E, inl = cv2.findEssentialMat(p0, p1, np.eye(3), cv2.RANSAC, 0.999, ransac_px / focal_px)
        except cv2.error:            # degenerate input (OpenCV 5's solvePoly)
            continue
        if E is None or E.shape != (3, 3) or inl is None or int(inl.sum()) < 12:   # inliers counted before
            continue                                                                  # recoverPose rewrites them
        _, R, _, _ = cv2.recoverPose(E, p0, p1, np.eye(3), mask=inl.copy())
        out.append((i, j, R.T))               # recoverPose: x1 = R x0 + t, i.e. R_c1_c0; we want R_c0_c1
    return out


def _gyro_bias(imu: _Imu, pairs, R_bc: np.ndarray, iterations: int = 3, max_bias: float = 0.3) -> np.ndarray:
    """A first guess of the gyroscope bias: each pair's Gauss–Newton step that makes the gyro's R_b_i_b_j match
    the cameras' (numerical Jacobian), the median over the pairs (a pair whose essential matrix is degenerate,
    e.g. with no translation, gives a wild rotation), repeated; zero if that is above ``max_bias`` rad/s."""
    bg = np.zeros(3)
    if len(pairs) < 3:
        return bg
    vis = [(i, j, R_bc @ Rc @ R_bc.T) for i, j, Rc in pairs]

    def residual(b):
        Rs = imu.rotations(b)
        return np.stack([gtsam.Rot3.Logmap(gtsam.Rot3(Rv.T @ (Rs[i].T @ Rs[j]))) for i, j, Rv in vis])   # (P,3)

    for _ in range(iterations):
        r = residual(bg)
        J = np.stack([(residual(bg + e) - r) / 1e-4 for e in np.eye(3) * 1e-4], axis=2)   # (P,3,3)
        steps = np.stack([np.linalg.lstsq(Jp, -rp, rcond=None)[0] for Jp, rp in zip(J, r)])
        bg = bg + np.median(steps, axis=0)
    return bg if np.linalg.norm(bg) <= max_bias else np.zeros(3)


def _tangent_basis(g: np.ndarray) -> np.ndarray:
    a = g / np.linalg.norm(g)
    tmp = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    b1 = np.cross(a, tmp)
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(a, b1)], axis=1)         # (3,2)


def _schur(f: np.ndarray, n_feat: int, A_p: np.ndarray, A_s: np.ndarray, rhs: np.ndarray,
           prior: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """min Σ_k |A_p[k]·P_f(k) + A_s[k]·x − rhs[k]|² over the points P (n_feat,3) and x (ns,): the points are
    eliminated, 3×3 per feature (Schur complement). ``A_p`` (K,3,3), ``A_s`` (K,3,ns), ``rhs`` (K,3).
    ``prior`` (Λ (ns,ns), b (ns,)) adds ½xᵀΛx − bᵀx. Returns (P, x, the reduced normal matrix of x (ns,ns))."""
    ns = A_s.shape[2]
    H_ff = np.zeros((n_feat, 3, 3))
    H_fs = np.zeros((n_feat, 3, ns))
    b_f = np.zeros((n_feat, 3))
    np.add.at(H_ff, f, np.einsum("kji,kjl->kil", A_p, A_p))
    np.add.at(H_fs, f, np.einsum("kji,kjl->kil", A_p, A_s))
    np.add.at(b_f, f, np.einsum("kji,kj->ki", A_p, rhs))
    H_ss = np.einsum("kji,kjl->il", A_s, A_s)
    b_s = np.einsum("kji,kj->i", A_s, rhs)
    if prior is not None:
        H_ss = H_ss + prior[0]
        b_s = b_s + prior[1]
    H_ff_inv = np.linalg.inv(H_ff + np.eye(3)[None] * 1e-12 * np.trace(H_ff, axis1=1, axis2=2)[:, None, None])
    H_sf_inv = np.einsum("fji,fjk->fik", H_fs, H_ff_inv)                              # H_sf H_ff⁻¹
    S = H_ss - np.einsum("fij,fjk->ik", H_sf_inv, H_fs)
    x = np.linalg.solve(S, b_s - np.einsum("fij,fj->i", H_sf_inv, b_f))
    return np.einsum("fij,fj->fi", H_ff_inv, b_f - H_fs @ x), x, S


@dataclass(frozen=True)
class _Rays:
    """The alignment's rays: per ray its frame ``i`` (K,), feature ``f`` (K,) and unit bearing in the camera
    ``u`` (K,3); ``n_feat`` features."""

    i: np.ndarray
    f: np.ndarray
    u: np.ndarray
    n_feat: int

    def subset(self, keep_feat: np.ndarray) -> "_Rays":
        new_index = np.cumsum(keep_feat) - 1
        k = keep_feat[self.f]
        return _Rays(self.i[k], new_index[self.f[k]], self.u[k], int(keep_feat.sum()))


class _Geometry:
    """Ray geometry in B0 for a gyroscope bias: per ray its frame time ``t`` (K,), bearing ``d`` (K,3) and
    ``c0`` (K,3) = Δp_0i + R_0i t_bc (the camera centre less v0·t + ½g0·t²)."""

    def __init__(self, imu: "_Imu", times: np.ndarray, T_body_cam: np.ndarray, rays: _Rays, bg: np.ndarray):
        R_bc, t_bc = T_body_cam[:3, :3], T_body_cam[:3, 3]
        Rs, ps = (np.stack(a) for a in imu.positions(bg))
        R = Rs[rays.i]
        self.f, self.n_feat = rays.f, rays.n_feat
        self.t = times[rays.i]
        self.d = np.einsum("kij,kj->ki", R @ R_bc, rays.u)
        self.c0 = ps[rays.i] + R @ t_bc

    def centres(self, v0: np.ndarray, g0: np.ndarray) -> np.ndarray:
        return v0[None] * self.t[:, None] + 0.5 * g0[None] * self.t[:, None] ** 2 + self.c0

    def errors(self, v0, g0, P) -> tuple[np.ndarray, np.ndarray]:
        """(angle in rad, range in m) of every ray against its point."""
        r = P[self.f] - self.centres(v0, g0)
        return (np.arctan2(np.linalg.norm(np.cross(self.d, r), axis=1), np.einsum("ki,ki->k", self.d, r)),
                np.linalg.norm(r, axis=1))

    def centre_jacobian(self, gravity: float | None, g_dir: np.ndarray | None) -> np.ndarray:
        """∂c/∂x (K,3,ns): x = (v0, g0), or with ``gravity`` (v0, a 2-DoF correction of ``g_dir``)."""
        t = self.t[:, None, None]
        eye = np.eye(3)[None]
        g_part = 0.5 * t * t * (eye if gravity is None else gravity * _tangent_basis(g_dir)[None])
        return np.concatenate([t * eye, g_part], axis=2)


def _hat_rows(d: np.ndarray) -> np.ndarray:
    """[d]× for every row of ``d`` (K,3) → (K,3,3)."""
    z = np.zeros(len(d))
    return np.stack([np.stack([z, -d[:, 2], d[:, 1]], 1), np.stack([d[:, 2], z, -d[:, 0]], 1),
                     np.stack([-d[:, 1], d[:, 0], z], 1)], 1)


def _linear_solve(geo: _Geometry):
    """Linear least squares of the ray constraints ``[d]×(P_f − c_i) = 0`` (a first guess: this algebraic
    error shrinks the scene towards the cameras under noise). Returns (v0, g0, P (F,3))."""
    D = _hat_rows(geo.d)
    P, x, _ = _schur(geo.f, geo.n_feat, D, -D @ geo.centre_jacobian(None, None), np.einsum("kij,kj->ki", D, geo.c0))
    return x[:3], x[3:6], P


def _feature_medians(values: np.ndarray, f: np.ndarray, n_feat: int) -> np.ndarray:
    """Median of ``values`` (K,) per feature ``f`` (K,) → (n_feat,)."""
    order = np.argsort(f, kind="stable")
    groups = np.split(values[order], np.cumsum(np.bincount(f, minlength=n_feat))[:-1])
    return np.array([np.median(g) if len(g) else np.inf for g in groups])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


@dataclass
class _Solution:
    v0: np.ndarray             # start velocity, B0
    g0: np.ndarray             # gravity, B0
    bg: np.ndarray             # gyroscope bias
    P: np.ndarray              # (F,3) points, B0
    cov: np.ndarray | None = None   # covariance of (v0, g0 or its 2-DoF direction, bg) at the end


def _refine(rays: _Rays, make_geo, sol: _Solution, gravity: float | None = None, iterations: int = 10,
            bias_sigma: float = 0.1) -> _Solution:
    """Gauss–Newton on the geometric error: each ray's miss ``(I − ddᵀ)·q`` (``q`` the unit vector from the
    camera centre to the point, ≈ the angle), over (v0, g0, gyroscope bias, P); with ``gravity``, |g0| is held at
    it and its direction corrected. The bias's columns are numerical (the IMU integrated again). Steps that do
    not lower the error are halved (up to 4 times). A prior N(0, ``bias_sigma``²) per axis keeps the bias where
    the rays do not tell (a MEMS gyroscope's bias is well under 0.1 rad/s); it is weighted as the residuals'
    variance at the first guess. ``make_geo(rays, bg)`` → :class:`_Geometry`."""
    def misses(geo, v0, g0, P):
        q = P[geo.f] - geo.centres(v0, g0)
        rho = np.linalg.norm(q, axis=1)
        q = q / rho[:, None]
        return q - geo.d * np.einsum("ki,ki->k", geo.d, q)[:, None], q, rho

    v0, g0, bg, P = sol.v0, sol.g0, sol.bg, sol.P
    geo = make_geo(rays, bg)
    sigma2 = (np.deg2rad(0.05)) ** 2                      # ray noise the prior is scaled to (≈ 0.4 px)
    w_bias = sigma2 / bias_sigma ** 2

    def cost(geo, v0, g0, P, b):
        ang, _ = geo.errors(v0, g0, P)
        return float(np.sum(np.sin(ang) ** 2) + w_bias * b @ b)

    best = cost(geo, v0, g0, P, bg)
    S = None
    for _ in range(iterations):
        g_dir = _unit(g0)
        res, q, rho = misses(geo, v0, g0, P)
        Mperp = np.eye(3)[None] - geo.d[:, :, None] * geo.d[:, None, :]
        A = Mperp @ (np.eye(3)[None] - q[:, :, None] * q[:, None, :]) / rho[:, None, None]   # ∂res/∂P
        cols = []
        for e in np.eye(3) * 1e-5:
            cols.append((misses(make_geo(rays, bg + e), v0, g0, P)[0] - res) / 1e-5)
        A_s = np.concatenate([-A @ geo.centre_jacobian(gravity, g_dir), np.stack(cols, axis=2)], axis=2)
        ng_ = 3 if gravity is None else 2
        lam = np.zeros((A_s.shape[2], A_s.shape[2]))        # the bias prior, N(0, bias_sigma²), in sin² units
        lam[3 + ng_:, 3 + ng_:] = np.eye(3) * w_bias
        dP, dx, S = _schur(geo.f, geo.n_feat, A, A_s, -res, (lam, -lam @ np.r_[np.zeros(3 + ng_), bg]))
        step = 1.0
        for _ in range(5):
            nv = v0 + step * dx[:3]
            ng = g0 + step * dx[3:6] if gravity is None else \
                gravity * _unit(g_dir + _tangent_basis(g_dir) @ (step * dx[3:5]))
            nb = bg + step * dx[3 + ng_:]
            nP = P + step * dP
            ngeo = make_geo(rays, nb)
            new = cost(ngeo, nv, ng, nP, nb)
            if new < best:
                break
            step *= 0.5
        else:
            break
        converged = best - new < 1e-9 * max(best, 1e-30)
        v0, g0, bg, P, geo, best = nv, ng, nb, nP, ngeo, new
        if converged:
            break
    dof = max(2 * len(rays.f) - (S.shape[0] if S is not None else 0) - 3 * rays.n_feat, 1)
    cov = None if S is None else np.linalg.pinv(S) * best / dof
    return _Solution(v0, g0, bg, P, cov)


def motion_start(samples: ImuSamples, t_frames_ns: np.ndarray, tracks: list[tuple[np.ndarray, np.ndarray]],
                 T_body_cam: np.ndarray, focal_px: float, config: MotionInitConfig = MotionInitConfig(), *,
                 gravity_m_s2: float = 9.81, T_body_imu: np.ndarray | None = None,
                 max_gap_ns: int = DEFAULT_MAX_GAP_NS) -> MotionInitResult:
    """The start state at ``t_frames_ns[0]`` from a moving start (see the module docstring).

    ``t_frames_ns`` (N,): the frames of the window (IMU clock), increasing; ``tracks``: per frame (track ids (M,),
    undistorted normalised xy (M,2)); ``focal_px`` converts ``config.ransac_px``. Raises :class:`MotionInitError`."""
    cfg = config
    t_ns = np.asarray(t_frames_ns, dtype=np.int64)
    if len(t_ns) != len(tracks) or len(t_ns) < 3 or np.any(np.diff(t_ns) <= 0):
        raise MotionInitError("needs at least 3 frames with increasing times, one track set per frame")
    sel = np.arange(0, len(t_ns), cfg.frame_step)
    t_ns = t_ns[sel]
    tracks = [tracks[i] for i in sel]
    T_bc = np.asarray(T_body_cam, np.float64)
    R_bc = T_bc[:3, :3]
    R_bi = np.eye(3) if T_body_imu is None else np.asarray(T_body_imu)[:3, :3]
    imu = _Imu(samples, t_ns, R_bi, max_gap_ns)

    bg = _gyro_bias(imu, _pair_rotations(tracks, focal_px, cfg.ransac_px), R_bc)   # a first guess
    times = (t_ns - t_ns[0]) * 1e-9

    # rays of the tracks seen in at least min_obs frames
    seen: dict[int, list[tuple[int, np.ndarray]]] = {}
    for i, (ids, xy) in enumerate(tracks):
        for tid, p in zip(np.asarray(ids).tolist(), np.asarray(xy, np.float64)):
            seen.setdefault(tid, []).append((i, p))
    feats = [o for o in seen.values() if len(o) >= cfg.min_obs]
    if len(feats) < cfg.min_features:
        raise MotionInitError(f"{len(feats)} feature tracks last {cfg.min_obs} frames of the first "
                              f"{cfg.window_s:g} s (at least {cfg.min_features} are needed)")
    fi = np.array([(i, f) for f, o in enumerate(feats) for i, _ in o], np.int64)
    u = np.c_[np.array([p for o in feats for _, p in o]), np.ones(len(fi))]
    rays = _Rays(fi[:, 0], fi[:, 1], u / np.linalg.norm(u, axis=1, keepdims=True), len(feats))

    def make_geo(r: _Rays, b: np.ndarray) -> _Geometry:
        return _Geometry(imu, times, T_bc, r, b)

    geo = make_geo(rays, bg)
    first = np.flatnonzero(np.r_[True, rays.f[1:] != rays.f[:-1]])   # rays are grouped by feature, in frame
    last = np.r_[first[1:] - 1, len(rays.f) - 1]                       #   order: each one's first and last ray
    parallax_deg = float(np.degrees(np.median(np.arccos(np.clip(
        np.einsum("ki,ki->k", geo.d[first], geo.d[last]), -1.0, 1.0)))))   # rotation removed by the gyroscope
    if parallax_deg < cfg.min_parallax_deg:
        raise MotionInitError(f"the camera barely moves in the first {cfg.window_s:g} s (median parallax "
                              f"{parallax_deg:.2f} deg once the gyroscope's rotation is removed; at least "
                              f"{cfg.min_parallax_deg:g} is needed)")
    v0, g0, P = _linear_solve(geo)
    sol = _refine(rays, make_geo, _Solution(v0, g0, bg, P))
    limit = np.deg2rad(cfg.max_residual_deg)
    for it in range(8):
        # drop the features whose rays miss their point, the worst first (3× the median miss) in the first
        # passes, then every one beyond the limit; solve again from the last solution
        ang, _ = make_geo(rays, sol.bg).errors(sol.v0, sol.g0, sol.P)
        med = _feature_medians(ang, rays.f, rays.n_feat)
        bound = max(limit, 3.0 * float(np.median(med))) if it < 3 else limit
        bad = (med > bound) | ~np.all(np.isfinite(sol.P), axis=1)
        if not bad.any() and med.max() <= limit:
            break
        if (~bad).sum() < cfg.min_features:
            raise MotionInitError(f"only {int((~bad).sum())} of {len(feats)} feature tracks fit one motion within "
                                  f"{cfg.max_residual_deg:g} deg (at least {cfg.min_features} are needed)")
        rays = rays.subset(~bad)
        sol = _refine(rays, make_geo, _Solution(sol.v0, sol.g0, sol.bg, sol.P[~bad]))
    else:
        raise MotionInitError(f"the feature tracks do not fit one motion within {cfg.max_residual_deg:g} deg")
    g_free = float(np.linalg.norm(sol.g0))
    if not abs(g_free - gravity_m_s2) <= cfg.max_gravity_error * gravity_m_s2:
        raise MotionInitError(f"the alignment finds |gravity| = {g_free:.2f} m/s² (expected {gravity_m_s2:g}): the "
                              f"first {cfg.window_s:g} s do not excite it (too little acceleration or parallax)")
    sol = _refine(rays, make_geo, _Solution(sol.v0, gravity_m_s2 * _unit(sol.g0), sol.bg, sol.P),
                  gravity=gravity_m_s2)                                             # |g0| held at gravity
    sig_v = float(np.sqrt(np.linalg.eigvalsh(sol.cov[:3, :3]).max()))
    sig_tilt = float(np.rad2deg(np.sqrt(np.linalg.eigvalsh(sol.cov[3:5, 3:5]).max())))
    if sig_v > cfg.max_velocity_sigma_m_s or sig_tilt > cfg.max_tilt_sigma_deg:
        raise MotionInitError(f"the first {cfg.window_s:g} s leave the start uncertain (velocity sigma "
                              f"{sig_v:.3f} m/s, tilt sigma {sig_tilt:.2f} deg; at most {cfg.max_velocity_sigma_m_s:g} "
                              f"and {cfg.max_tilt_sigma_deg:g}): too little acceleration or parallax")
    v0, g0, bg = sol.v0, sol.g0, sol.bg
    ang, _ = make_geo(rays, bg).errors(v0, g0, sol.P)
    R_wb = rotation_between(-g0 / np.linalg.norm(g0), np.array([0.0, 0.0, 1.0]))   # body "up" → world z
    start = StartState(int(t_ns[0]), pose_matrix(R_wb, np.zeros(3)), R_wb @ v0, bg, np.zeros(3))
    return MotionInitResult(start, g_free, rays.n_feat, float(np.rad2deg(np.median(ang))), len(t_ns), sig_v,
                            sig_tilt)
