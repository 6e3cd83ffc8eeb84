"""APE/RPE through evo against closed-form truths: known offsets, rigid/similarity transforms, drift."""

from __future__ import annotations

import numpy as np
import pytest

from ldyno.errors import InputError
from ldyno.evaluation.metrics import ape, ate_from_arrays, format_ape, rpe, rpe_from_arrays
from ldyno.evaluation.trajectories import Trajectory

N = 60
T0_NS = 1_403_715_273_000_000_000


def _helix(n: int = N) -> np.ndarray:
    """Body poses along a helix (non-planar, so Umeyama is well posed), yaw = path heading."""
    T = np.tile(np.eye(4), (n, 1, 1))
    a = np.linspace(0, 1.5 * np.pi, n)
    T[:, 0, 0] = T[:, 1, 1] = np.cos(a)
    T[:, 1, 0], T[:, 0, 1] = np.sin(a), -np.sin(a)
    T[:, :3, 3] = np.stack([3 * np.cos(a), 3 * np.sin(a), 0.05 * np.arange(n)], axis=1)
    return T


def _t(n: int = N, period_ns: int = 50_000_000) -> np.ndarray:
    return T0_NS + np.arange(n, dtype=np.int64) * period_ns


def _rigid(yaw: float, t: tuple[float, float, float], s: float = 1.0) -> np.ndarray:
    S = np.eye(4)
    S[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    S[:3, :3] *= s
    S[:3, 3] = t
    return S


def _apply(S: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Move a trajectory by the similarity S (positions scaled, rotations kept orthonormal)."""
    s = np.cbrt(np.linalg.det(S[:3, :3]))
    out = T.copy()
    out[:, :3, :3] = (S[:3, :3] / s) @ T[:, :3, :3]
    out[:, :3, 3] = (S[:3, :3] @ T[:, :3, 3].T).T + S[:3, 3]
    return out


def test_no_alignment_gives_the_known_constant_offset():
    gt = _helix()
    est = gt.copy()
    est[:, :3, 3] += [0.3, 0.4, 0.0]                      # |offset| = 0.5 m at every pose
    res = ate_from_arrays(_t(), gt, _t(), est, align="none")
    assert res.n == N and res.alignment == "none"
    np.testing.assert_allclose(res.errors_m, 0.5, atol=1e-12)
    for k in ("rmse", "mean", "median", "min", "max"):
        assert res[k] == pytest.approx(0.5, abs=1e-12)
    assert res["std"] == pytest.approx(0.0, abs=1e-12)
    assert res["sse"] == pytest.approx(N * 0.25, rel=1e-12)
    np.testing.assert_array_equal(res.T_align, np.eye(4))


def test_se3_alignment_removes_a_rigid_transform_and_recovers_it():
    gt = _helix()
    S = _rigid(0.7, (5.0, -2.0, 1.0))
    res = ate_from_arrays(_t(), gt, _t(), _apply(S, gt), align="se3")
    assert res["rmse"] < 1e-9 and res.scale == 1.0
    np.testing.assert_allclose(res.T_align @ S, np.eye(4), atol=1e-9)      # alignment = S⁻¹
    np.testing.assert_allclose(res.est_aligned.positions_xyz, gt[:, :3, 3], atol=1e-9)


def test_sim3_fixes_scale_that_se3_cannot():
    gt = _helix()
    est = _apply(_rigid(-0.3, (1.0, 2.0, 0.0), s=2.5), gt)
    assert ate_from_arrays(_t(), gt, _t(), est, align="sim3")["rmse"] < 1e-9
    res = ate_from_arrays(_t(), gt, _t(), est, align="sim3")
    assert res.scale == pytest.approx(1 / 2.5, rel=1e-9)
    assert ate_from_arrays(_t(), gt, _t(), est, align="se3")["rmse"] > 1.0


def test_se3_rmse_is_the_least_squares_residual_of_noise():
    gt = _helix()
    rng = np.random.default_rng(3)
    noise = rng.normal(0, 0.02, (N, 3))
    noise -= noise.mean(axis=0)                           # the best translation is then exactly S⁻¹'s
    est = gt.copy()
    est[:, :3, 3] += noise
    est = _apply(_rigid(1.1, (0.5, 0.5, 0.5)), est)
    res = ate_from_arrays(_t(), gt, _t(), est, align="se3")
    truth = float(np.sqrt(np.mean(np.sum(noise ** 2, axis=1))))
    assert res["rmse"] <= truth + 1e-12                   # Umeyama minimises it
    assert res["rmse"] == pytest.approx(truth, rel=0.05)  # and a small rotation fit cannot remove much


def test_association_pairs_nearest_timestamps_within_max_diff():
    gt = _helix(2 * N)
    t_gt = _t(2 * N, 25_000_000)
    t_est = t_gt[::2] + 3_000_000                         # half rate, 3 ms late
    est = gt[::2].copy()
    est[:, :3, 3] += [0.0, 0.0, 0.1]
    res = ate_from_arrays(t_gt, gt, t_est, est, align="none", max_diff_s=0.01)
    assert res.n == N
    np.testing.assert_allclose(res.errors_m, 0.1, atol=1e-12)
    np.testing.assert_array_equal(res.t_ns, t_est)
    with pytest.raises(InputError, match="no timestamps match"):
        ate_from_arrays(t_gt, gt, t_est, est, align="none", max_diff_s=0.001)


def test_too_few_or_degenerate_poses_are_input_errors():
    gt = _helix()
    with pytest.raises(InputError, match=r"only 2 poses match.*need 3"):
        ate_from_arrays(_t(), gt, _t()[:2], gt[:2], align="se3")
    static = np.tile(np.eye(4), (10, 1, 1))
    with pytest.raises(InputError, match="static or collinear"):
        ate_from_arrays(_t(10), static, _t(10), static, align="se3")
    with pytest.raises(InputError, match="unknown alignment"):
        ate_from_arrays(_t(), gt, _t(), gt, align="affine")


def test_untimed_paths_pair_by_index():
    gt = _helix()
    res = ape(Trajectory(gt, None, "gt"), Trajectory(_apply(_rigid(0.2, (1, 1, 1)), gt), None, "est"))
    assert res.n == N and res["rmse"] < 1e-9 and res.t_ns is None
    with pytest.raises(InputError, match="pair by index") as info:
        ape(Trajectory(gt, None, "gt"), Trajectory(gt[:-1], None, "est.txt"))
    assert info.value.path == "est.txt"


def test_inputs_are_not_modified():
    gt = _helix()
    est_traj = Trajectory(_apply(_rigid(0.5, (1, 0, 0)), gt), _t(), "est")
    before = est_traj.T_world_body.copy()
    evo_est = est_traj.to_evo()
    ape(Trajectory(gt, _t()), est_traj)
    ape(Trajectory(gt, _t()).to_evo(), evo_est)
    np.testing.assert_array_equal(est_traj.T_world_body, before)
    np.testing.assert_allclose(evo_est.positions_xyz, before[:, :3, 3])


def test_rpe_scale_error_and_rotation_drift():
    # straight line at 1 m per frame; the estimate moves 1.1 m per frame → 0.1 m RPE per consecutive pair
    n = 20
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 0, 3] = np.arange(n)
    est = gt.copy()
    est[:, 0, 3] *= 1.1
    res = rpe_from_arrays(_t(n), gt, _t(n), est)
    assert res.n == n - 1
    np.testing.assert_allclose(res.trans_errors_m, 0.1, atol=1e-12)
    np.testing.assert_allclose(res.rot_errors_deg, 0.0, atol=1e-9)
    assert rpe_from_arrays(_t(n), gt, _t(n), est, delta=2)["trans_m"]["mean"] == pytest.approx(0.2, abs=1e-12)
    helix = _helix()
    scaled = _apply(_rigid(0.4, (1, 2, 3), s=1.1), helix)
    assert rpe_from_arrays(_t(), helix, _t(), scaled, align="sim3")["trans_m"]["max"] < 1e-9
    se3 = rpe_from_arrays(_t(), helix, _t(), scaled, align="se3")
    assert se3["trans_m"]["max"] > 0.01
    np.testing.assert_allclose(se3.trans_errors_m, rpe_from_arrays(_t(), helix, _t(), scaled).trans_errors_m,
                               atol=1e-12)                              # rigid alignment: same RPE
    with pytest.raises(InputError, match="collinear"):                # a straight line fixes no rotation
        rpe_from_arrays(_t(n), gt, _t(n), est, align="sim3")
    # standing still while the estimate yaws 0.01 rad per frame → 0.01 rad per pair, no translation error
    still = np.tile(np.eye(4), (n, 1, 1))
    yawing = np.stack([_rigid(0.01 * k, (0, 0, 0)) for k in range(n)])
    res = rpe_from_arrays(_t(n), still, _t(n), yawing)
    np.testing.assert_allclose(res.rot_errors_deg, np.degrees(0.01), rtol=1e-9)
    np.testing.assert_allclose(res.trans_errors_m, 0.0, atol=1e-12)
    stats = res.stats()
    assert stats["rot_deg"]["rmse"] == pytest.approx(np.degrees(0.01), rel=1e-9) and stats["delta_unit"] == "frames"


def test_rpe_in_metres_and_errors():
    n = 20
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 0, 3] = 0.5 * np.arange(n)                       # 0.5 m per frame: delta 1 m = 2 frames
    est = gt.copy()
    est[:, 0, 3] *= 1.2
    res = rpe(Trajectory(gt, _t(n)), Trajectory(est, _t(n)), delta=1.0, delta_unit="m", all_pairs=False)
    np.testing.assert_allclose(res.trans_errors_m, 0.2, atol=1e-9)
    with pytest.raises(InputError, match="RPE"):
        rpe(Trajectory(gt, _t(n)), Trajectory(est, _t(n)), delta=100, delta_unit="frames")
    with pytest.raises(InputError, match="delta unit"):
        rpe(Trajectory(gt, _t(n)), Trajectory(est, _t(n)), delta_unit="s")
    for bad, match in ((0, "must be > 0"), (-1.0, "must be > 0"), (2.5, "whole number")):
        with pytest.raises(InputError, match=match):
            rpe(Trajectory(gt, _t(n)), Trajectory(est, _t(n)), delta=bad)
    assert rpe(Trajectory(gt, _t(n)), Trajectory(est, _t(n)), delta=2.0).delta == 2   # whole frames as an int


def test_format_ape_lists_the_figures():
    gt = _helix()
    text = format_ape(ate_from_arrays(_t(), gt, _t(), gt, align="none").stats())
    assert "alignment none" in text and f"{N} poses" in text and "rmse   0.000000" in text


def test_constant_pose_baseline_on_a_straight_line_has_its_closed_form():
    from ldyno.evaluation.metrics import constant_pose_ape
    n, step_m = 41, 0.05
    u = np.array([2.0, -1.0, 2.0]) / 3.0                      # unit direction
    T = _helix(n)                                             # any orientations: APE is on translation only
    T[:, :3, 3] = np.array([1.0, 2.0, 0.5]) + step_m * np.arange(n)[:, None] * u
    ref = Trajectory(T, _t(n), "gt")
    held = constant_pose_ape(ref, align="none")               # error i·d: RMSE d·sqrt((n−1)(2n−1)/6)
    assert held["rmse"] == pytest.approx(step_m * np.sqrt((n - 1) * (2 * n - 1) / 6), rel=1e-12)
    assert held["mean"] == pytest.approx(step_m * (n - 1) / 2, rel=1e-12)
    assert held["max"] == pytest.approx(step_m * (n - 1), rel=1e-12) and held["n"] == n
    for align in ("se3", "sim3"):                             # best placement = the centroid: |i − (n−1)/2|·d
        best = constant_pose_ape(ref, align=align)
        assert best["rmse"] == pytest.approx(step_m * np.sqrt((n * n - 1) / 12), rel=1e-12)
        assert best["max"] == pytest.approx(step_m * (n - 1) / 2, rel=1e-12)
        assert best.alignment == align and best.n == n
    # evo's Umeyama cannot align a constant estimate itself (degenerate), hence the closed-form placement
    with pytest.raises(InputError, match="cannot align"):
        ape(ref, Trajectory(np.repeat(T[:1], n, axis=0), _t(n), "held"), align="se3")
    # the limit evo's own Umeyama reaches: a helix shrunk towards its centroid by 1e-6 (non-degenerate), se3-aligned
    H = _helix()
    shrunk = H.copy()
    c = H[:, :3, 3].mean(axis=0)
    shrunk[:, :3, 3] = c + 1e-6 * (H[:, :3, 3] - c)
    limit = ape(Trajectory(H, _t(), "gt"), Trajectory(shrunk, _t(), "shrunk"), align="se3")["rmse"]
    assert constant_pose_ape(Trajectory(H, _t(), "gt"), align="se3")["rmse"] == pytest.approx(limit, abs=1e-5)
    with pytest.raises(InputError):
        constant_pose_ape(Trajectory(T[:2], _t(2), "short"), align="se3")
