"""Small SE(3)/SO(3) helpers (numpy) for targets and error metrics; the 6-vector is DESIGN's [t, so3 log]."""

from __future__ import annotations

import numpy as np


def so3_log(R: np.ndarray) -> np.ndarray:
    """(…,3,3) rotations → (…,3) axis-angle (rad)."""
    R = np.asarray(R, dtype=np.float64)
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    th = np.arccos(cos)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(th)
    small = s < 1e-8
    k = np.where(small, 0.5, th / (2 * np.where(small, 1.0, s)))
    return w * k[..., None]


def so3_exp(r: np.ndarray) -> np.ndarray:
    """(…,3) axis-angle → (…,3,3) rotations (Rodrigues)."""
    r = np.asarray(r, dtype=np.float64)
    th = np.linalg.norm(r, axis=-1)[..., None, None]
    K = np.zeros(r.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -r[..., 2], r[..., 1], -r[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    safe = np.where(th < 1e-8, 1.0, th)
    a = np.where(th < 1e-8, 1.0, np.sin(safe) / safe)
    b = np.where(th < 1e-8, 0.5, (1 - np.cos(safe)) / safe ** 2)
    return np.eye(3) + a * K + b * (K @ K)


def rel6_from_T(T: np.ndarray) -> np.ndarray:
    """(…,4,4) → (…,6) [t, so3 log]."""
    return np.concatenate([T[..., :3, 3], so3_log(T[..., :3, :3])], -1)


def T_from_rel6(rel6: np.ndarray) -> np.ndarray:
    """(…,6) [t, so3 log] → (…,4,4)."""
    rel6 = np.asarray(rel6, dtype=np.float64)
    T = np.zeros(rel6.shape[:-1] + (4, 4))
    T[..., :3, :3] = so3_exp(rel6[..., 3:])
    T[..., :3, 3] = rel6[..., :3]
    T[..., 3, 3] = 1.0
    return T


def pose_errors(pred6: np.ndarray, ref6: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pair translation error (m, Euclidean) and rotation error (deg, geodesic) between 6-vectors."""
    t_err = np.linalg.norm(pred6[..., :3] - ref6[..., :3], axis=-1)
    dR = np.swapaxes(so3_exp(pred6[..., 3:]), -1, -2) @ so3_exp(ref6[..., 3:])
    r_err = np.degrees(np.linalg.norm(so3_log(dR), axis=-1))
    return t_err, r_err


def compose_over_gap(rel6: np.ndarray, gap: int, step: int = 1) -> np.ndarray:
    """(F−1, 6) poses of consecutive pairs → poses of the pairs (k, k+gap) for k = 0, step, 2·step, … (``gap``
    steps composed, left to right): (F−gap, 6) with ``step`` 1, the non-overlapping pairs with ``step == gap``."""
    rel6 = np.asarray(rel6, dtype=np.float64)
    if gap == 1 and step == 1:
        return rel6
    T = T_from_rel6(rel6)
    starts = np.arange(0, len(T) - gap + 1, step)
    acc = T[starts]
    for j in range(1, gap):
        acc = acc @ T[starts + j]
    return rel6_from_T(acc)
