"""Per-cell consistency labels: ORB matches between frames k and k+1 checked against the IMU proxy.

Under the proxy's relative pose ``T_cam_k_cam_k+1 = (R, t)`` a static point satisfies
``x_k^T [t]_x R x_k+1 = 0`` (undistorted normalised coordinates). The Sampson distance of each match
(× fx → pixels) says whether it is consistent with the robot's own motion; with a tiny baseline the
rotation-only transfer error ``|x_k − π(R x_k+1)|`` is used instead. The counts are binned by the cell
of the keypoint in frame k+1 (the frame the mask is applied to). Training sums the counts over several
earlier frames (``label_gaps``) before turning them into targets.
"""

from __future__ import annotations

import numpy as np

from frontend.masking import keypoint_cells

from ldyno.data.sequence import CameraModel
from ldyno.training.config import ConsistencyConfig
from ldyno.training.geometry import so3_exp


def epipolar_error_px(norm0: np.ndarray, norm1: np.ndarray, rel6: np.ndarray, fx: float,
                      min_translation_m: float) -> np.ndarray:
    """Per-match error in pixels of matches (norm0 in frame k, norm1 in frame k+1) under rel6 = T_cam_k_cam_k+1."""
    R = so3_exp(rel6[3:])
    t = np.asarray(rel6[:3], dtype=np.float64)
    x0 = np.concatenate([norm0, np.ones((len(norm0), 1))], 1)
    x1 = np.concatenate([norm1, np.ones((len(norm1), 1))], 1)
    if np.linalg.norm(t) < min_translation_m:
        p = x1 @ R.T
        p = p[:, :2] / p[:, 2:3]
        return np.linalg.norm(p - norm0, axis=1) * fx
    tu = t / np.linalg.norm(t)
    tx = np.array([[0, -tu[2], tu[1]], [tu[2], 0, -tu[0]], [-tu[1], tu[0], 0]])
    E = tx @ R
    Ex1 = x1 @ E.T            # rows: E x1
    Etx0 = x0 @ E             # rows: E^T x0
    num = np.einsum("ij,ij->i", x0, Ex1) ** 2
    den = Ex1[:, 0] ** 2 + Ex1[:, 1] ** 2 + Etx0[:, 0] ** 2 + Etx0[:, 1] ** 2
    return np.sqrt(num / np.maximum(den, 1e-18)) * fx


def cell_counts(kp0_px: np.ndarray, kp1_px: np.ndarray, camera: CameraModel, rel6: np.ndarray,
                grid_shape: tuple[int, int], cfg: ConsistencyConfig) -> tuple[np.ndarray, np.ndarray]:
    """Matched keypoints (K,2 px each, distorted; kp1 in the frame the mask is for) → (consistent, inconsistent)
    match counts per cell of kp1, each (M,N) float64. Matches between the two thresholds count in neither."""
    m, n = grid_shape
    n_cons = np.zeros((m, n))
    n_inc = np.zeros((m, n))
    if len(kp0_px) == 0:
        return n_cons, n_inc
    err = epipolar_error_px(camera.undistort_points(kp0_px), camera.undistort_points(kp1_px), rel6,
                            camera.fx, cfg.min_translation_m)
    cons = err < cfg.consistent_px
    incons = err > cfg.inconsistent_px
    rows, cols = keypoint_cells(kp1_px, (m, n), (camera.height, camera.width))   # the frontend's block grid
    np.add.at(n_cons, (rows[cons], cols[cons]), 1)
    np.add.at(n_inc, (rows[incons], cols[incons]), 1)
    return n_cons, n_inc


def cell_targets(n_cons: np.ndarray, n_inc: np.ndarray, cfg: ConsistencyConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell match counts (M,N) → (target (M,N) float32 in [0,1], weight (M,N) float32).

    target = fraction of the cell's labelled matches that are consistent, and 0 where the cell holds at least
    ``inconsistent_cell_count`` inconsistent matches; weight = 1 + (inconsistent_weight − 1) · (1 − target) where a
    cell has labelled matches. Cells without labelled matches get ``unlabelled_target`` with ``unlabelled_weight``:
    textured, consistent cells then rank above textureless ones, which rank above inconsistent ones (the mask wants
    features).
    """
    target = np.full(n_cons.shape, cfg.unlabelled_target, np.float32)
    weight = np.full(n_cons.shape, cfg.unlabelled_weight, np.float32)
    total = n_cons + n_inc
    has = total > 0
    target[has] = (n_cons[has] / total[has]).astype(np.float32)
    if cfg.inconsistent_cell_count > 0:
        target[n_inc >= cfg.inconsistent_cell_count] = 0.0
    weight[has] = 1.0 + (cfg.inconsistent_weight - 1.0) * (1.0 - target[has])
    return target, weight


def cell_labels(kp0_px: np.ndarray, kp1_px: np.ndarray, camera: CameraModel, rel6: np.ndarray,
                grid_shape: tuple[int, int], cfg: ConsistencyConfig) -> tuple[np.ndarray, np.ndarray]:
    """One set of matches → (target, weight) per cell (:func:`cell_counts` then :func:`cell_targets`)."""
    return cell_targets(*cell_counts(kp0_px, kp1_px, camera, rel6, grid_shape, cfg), cfg)
