"""What the viewer file shows, computed without rerun: the aligned trajectories, the series, the overlay classes."""

from __future__ import annotations

import numpy as np
import pytest

from ldyno.evaluation import viewer
from ldyno.pipeline import FrameRecord, RunResult


def _poses(n: int) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    s = np.linspace(0, 2.0, n)
    T[:, :3, 3] = np.stack([np.cos(s), np.sin(s), 0.3 * s], axis=1)     # a helix: not collinear
    for i, a in enumerate(s):
        c, d = np.cos(a), np.sin(a)
        T[i, :3, :3] = [[c, -d, 0], [d, c, 0], [0, 0, 1]]
    return T


def _result(T_est: np.ndarray, T_gt: np.ndarray | None, alignment: str = "se3", frames=None) -> RunResult:
    t = np.arange(len(T_est), dtype=np.int64) * 50_000_000
    return RunResult(record={}, t_ns=t, T_world_body=T_est, gt_t_ns=None if T_gt is None else t,
                     gt_T_world_body=T_gt, alignment=alignment, frames=frames)


def test_estimate_is_shown_aligned_as_scored():
    """An estimate that is the ground truth in another world frame (and, for sim3, another scale) lands on it."""
    gt = _poses(20)
    W = np.eye(4)
    W[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    W[:3, 3] = [5.0, -2.0, 1.0]
    est = W @ gt
    tr = viewer.trajectories(_result(est, gt))
    assert tr.alignment == "se3" and tr.est_xyz_m.shape == (20, 3)
    np.testing.assert_allclose(tr.est_xyz_m, gt[:, :3, 3], atol=1e-9)
    np.testing.assert_allclose(tr.est_R, gt[:, :3, :3], atol=1e-9)
    scaled = est.copy()
    scaled[:, :3, 3] *= 0.4
    tr = viewer.trajectories(_result(scaled, gt, alignment="sim3"))
    np.testing.assert_allclose(tr.est_xyz_m, gt[:, :3, 3], atol=1e-9)
    np.testing.assert_allclose(tr.est_R, gt[:, :3, :3], atol=1e-9)     # rotations without the scale
    tr = viewer.trajectories(_result(est, None))
    assert tr.alignment == "none" and tr.gt_xyz_m is None
    np.testing.assert_allclose(tr.est_xyz_m, est[:, :3, 3])


def test_series_are_per_frame_pair_and_skip_unknown_values():
    kp = np.zeros((0, 2), np.float32)
    frames = [FrameRecord(0, 0, kp, None, None, None, 5.0),
              FrameRecord(1, 1, kp, 120, 3.5, True, 1.0),
              FrameRecord(2, 2, kp, None, None, False, 2.0),
              FrameRecord(3, 3, kp, 80, 7.0, True, 3.0)]
    s = viewer.series(_result(_poses(4), None, frames=frames))
    assert s["inliers"][0].tolist() == [1, 3] and s["inliers"][1].tolist() == [120.0, 80.0]
    assert s["parallax_px"][1].tolist() == [3.5, 7.0]
    assert s["visual_factor"][0].tolist() == [1, 2, 3] and s["visual_factor"][1].tolist() == [1.0, 0.0, 1.0]
    assert s["backend_ms"][1].tolist() == [1.0, 2.0, 3.0]            # frame 0 (the start) is not a pair


def test_attention_classes_bin_scores_and_mark_the_dropped_cells():
    H, W = 4, 6
    scores = np.array([[0.0, 0.55, 1.0], [0.2, 0.96, 0.5]])
    keep = np.kron(np.array([[False, True, True], [False, True, False]]), np.ones((2, 2), bool))
    view = viewer.FrameView(np.zeros((H, W), np.uint8), keep, scores, np.zeros((0, 2)), np.zeros((0, 2)))
    classes = viewer.attention_classes(view)
    B = viewer.ATTENTION_BINS
    want_cells = np.array([[1 + 0, 1 + 5 + B, 1 + 9 + B], [1 + 2, 1 + 9 + B, 1 + 5]])
    np.testing.assert_array_equal(classes, np.kron(want_cells, np.ones((2, 2), np.int64)))
    colors = viewer.class_colors()
    assert all(colors[int(c)][1][3] == 150 for c in classes[~keep])            # dropped: dark
    assert all(colors[int(c)][0].startswith("kept") for c in classes[keep])
    no_scores = viewer.FrameView(view.image, keep, None, view.kept_px, view.dropped_px)
    np.testing.assert_array_equal(viewer.attention_classes(no_scores),
                                  np.where(keep, viewer.KEPT_ID, viewer.DROPPED_ID))
    assert viewer.attention_classes(viewer.FrameView(view.image, None, None, view.kept_px, view.dropped_px)) is None


def test_require_rerun_names_the_extra(monkeypatch):
    import sys

    from ldyno.errors import InputError
    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(InputError, match=r"pip install 'ldyno-vio\[viz\]'"):
        viewer.require_rerun()
