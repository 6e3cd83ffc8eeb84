"""Supervision targets per consecutive camera pair: the IMU proxies (training) and ground truth (metrics only)."""

from __future__ import annotations

import numpy as np

from ldyno.data.sequence import Sequence
from ldyno.errors import InputError
from ldyno.training.geometry import rel6_from_T


def proxy_rel6(seq: Sequence, init: str, estimate=None) -> np.ndarray:
    """(F−1, 6) IMU relative-pose proxies ``[t, so3 log]`` of ``T_cam_k_cam_k+1`` for every consecutive frame pair.

    ``init``: "vio" / "estimate" / "groundtruth" (:func:`ldyno.proxies.sequence_proxies`); ``estimate``: the
    start states to use (e.g. a cached :func:`ldyno.proxies.vio_estimate`), None = compute them.
    """
    from ldyno.proxies import sequence_proxies
    images = seq.require_images()
    ps = sequence_proxies(seq, window_s=None, init=init, estimate=estimate)
    t0 = np.asarray(ps.t0_ns, dtype=np.int64)
    t1 = np.asarray(ps.t1_ns, dtype=np.int64)
    if len(t0) != len(images) - 1 or np.any(t0 != images.t_ns[:-1]) or np.any(t1 != images.t_ns[1:]):
        raise InputError(f"IMU proxies ({len(t0)}) do not cover the {len(images) - 1} consecutive camera pairs",
                         seq.path)
    rel6 = np.asarray(ps.rel6_cam, dtype=np.float64)
    if not np.all(np.isfinite(rel6)):
        raise InputError("IMU proxies hold NaN/inf", seq.path)
    return rel6


def groundtruth_rel6(seq: Sequence) -> np.ndarray | None:
    """(F−1, 6) ground-truth relative camera poses (for error metrics only, never for supervision); None without GT
    or when a frame lies outside the ground-truth span."""
    gt, images, cam = seq.groundtruth, seq.images, seq.camera
    if gt is None or images is None or cam is None:
        return None
    T_wc = []
    for t in images.t_ns:
        T = gt.interpolate_pose(int(t))
        if T is None:
            return None
        T_wc.append(T @ cam.T_body_cam)
    T_wc = np.stack(T_wc)
    rel = np.linalg.inv(T_wc[:-1]) @ T_wc[1:]
    return rel6_from_T(rel)
