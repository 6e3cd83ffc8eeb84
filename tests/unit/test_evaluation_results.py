"""Result-folder helpers for the pipeline: score_run writes the contract's files, returns record keys."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ldyno.evaluation.records import METRICS_KEYS
from ldyno.evaluation.results import find_sequence_in_config, load_result, score_run, trajectory_metrics
from ldyno.evaluation.trajectories import read_tum


def _circle(n: int = 40) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(0, np.pi, n)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.stack([np.cos(a), np.sin(a), 0.01 * np.arange(n)], axis=1)
    return 2_000_000_000 + np.arange(n, dtype=np.int64) * 50_000_000, T


def test_score_run_writes_files_and_returns_record_keys(tmp_path: Path):
    t, gt = _circle()
    est = gt.copy()
    est[:, 2, 3] += 0.25                               # APE 0.25 m without alignment, 0 with se3
    rec = score_run(tmp_path, t, est, t, gt, align="none", title="x")
    assert set(rec) <= set(METRICS_KEYS)
    assert rec["alignment"] == "none" and rec["ate_rmse_m"] == pytest.approx(0.25, abs=1e-9)
    assert rec["ate_max_m"] == pytest.approx(0.25, abs=1e-9) and rec["rpe_trans_m"] == pytest.approx(0, abs=1e-9)
    assert rec["rpe_rot_deg"] == pytest.approx(0, abs=1e-9)
    assert {p.name for p in tmp_path.iterdir()} == {"trajectory.tum", "trajectory.csv", "groundtruth.tum", "ate.png"}
    np.testing.assert_array_equal(read_tum(tmp_path / "trajectory.tum").t_ns, t)
    run = load_result(tmp_path)                        # no metrics.json: plot re-scores with se3
    assert run.ape.alignment == "se3" and run.ape["rmse"] < 1e-9


def test_score_run_without_groundtruth(tmp_path: Path):
    t, gt = _circle()
    rec = score_run(tmp_path, t, gt)
    assert rec == trajectory_metrics() and all(v is None for v in rec.values())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trajectory.csv", "trajectory.tum"]


def test_trajectory_csv_is_euroc_that_evo_reads_as_trajectory_tum(tmp_path: Path):
    """trajectory.csv (EuRoC ground-truth header) holds the poses of trajectory.tum, as evo reads both."""
    from evo.tools import file_interface
    from ldyno.evaluation.trajectories import read_trajectory
    n = 25
    t = 1_403_636_579_763_555_584 + np.arange(n, dtype=np.int64) * 50_000_001   # EuRoC-like epoch stamps
    a = np.linspace(0, 2.5, n)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = [[[np.cos(x), -np.sin(x), 0], [np.sin(x), np.cos(x), 0], [0, 0, 1]] for x in a]
    T[:, :3, 3] = np.stack([np.cos(a), np.sin(a), 0.05 * a], axis=1)
    score_run(tmp_path, t, T)
    csv_text = (tmp_path / "trajectory.csv").read_text().splitlines()
    assert csv_text[0] == ("#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],"
                           "q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []")
    assert csv_text[1].split(",")[0] == str(t[0]) and len(csv_text) == n + 1
    from_csv = file_interface.read_euroc_csv_trajectory(str(tmp_path / "trajectory.csv"))
    from_tum = file_interface.read_tum_trajectory_file(str(tmp_path / "trajectory.tum"))
    assert from_csv.num_poses == from_tum.num_poses == n
    np.testing.assert_array_equal(from_csv.positions_xyz, from_tum.positions_xyz)        # same digits
    np.testing.assert_array_equal(from_csv.orientations_quat_wxyz, from_tum.orientations_quat_wxyz)
    np.testing.assert_allclose(from_csv.timestamps, from_tum.timestamps, rtol=0, atol=5e-7)  # float s at 1.4e9 s
    np.testing.assert_allclose(np.stack(from_csv.poses_se3), T, atol=1e-9)
    ours_csv, ours_tum = read_trajectory(tmp_path / "trajectory.csv"), read_trajectory(tmp_path / "trajectory.tum")
    np.testing.assert_array_equal(ours_csv.t_ns, t)                                      # exact ns both ways
    np.testing.assert_array_equal(ours_tum.t_ns, t)
    np.testing.assert_allclose(ours_csv.T_world_body, ours_tum.T_world_body, rtol=0, atol=1e-15)


def test_find_sequence_in_config():
    assert find_sequence_in_config({"dataset": "euroc", "path": "/a"}) == ("euroc", "/a")
    assert find_sequence_in_config({"seed": 0, "data": {"dataset": "kitti", "path": ["/b", "/c"]}}) == ("kitti", "/b")
    assert find_sequence_in_config({"data": {"dataset": "euroc"}}) is None
