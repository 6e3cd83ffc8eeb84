"""Trajectory files: exact TUM round trip, readers agree with evo's, clear errors on bad rows."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ldyno.errors import InputError
from ldyno.evaluation.trajectories import (Trajectory, detect_format, from_evo, ns_to_s, read_trajectory, read_tum,
                                           s_to_ns, to_evo, write_tum)


def _yaw_poses(n: int) -> np.ndarray:
    """Poses on a circle of radius 2 m, yaw = heading, z rising 0.1 m/pose."""
    T = np.tile(np.eye(4), (n, 1, 1))
    a = np.linspace(0, np.pi, n)
    T[:, 0, 0] = T[:, 1, 1] = np.cos(a)
    T[:, 1, 0], T[:, 0, 1] = np.sin(a), -np.sin(a)
    T[:, :3, 3] = np.stack([2 * np.cos(a), 2 * np.sin(a), 0.1 * np.arange(n)], axis=1)
    return T


def test_tum_round_trip_is_exact_in_ns_and_xyzw_order(tmp_path: Path):
    t_ns = np.array([1403715273262142976, 1403715273312143104, 1403715273362142999], dtype=np.int64)
    T = _yaw_poses(3)
    path = write_tum(tmp_path / "trajectory.tum", t_ns, T)
    back = read_tum(path)
    np.testing.assert_array_equal(back.t_ns, t_ns)
    np.testing.assert_allclose(back.T_world_body, T, atol=1e-9)
    # file columns: t tx ty tz qx qy qz qw; the last pose has yaw 180° → q = (w 0, z ±1)
    rows = [line.split() for line in path.read_text().splitlines() if not line.startswith("#")]
    assert rows[0][0] == "1403715273.262142976"
    np.testing.assert_allclose(np.abs([float(v) for v in rows[2][4:]]), [0, 0, 1, 0], atol=1e-9)
    np.testing.assert_allclose([float(v) for v in rows[0][4:]], [0, 0, 0, 1], atol=1e-12)   # identity: qw last


def test_evo_reads_our_tum_file_identically(tmp_path: Path):
    from evo.tools import file_interface
    t_ns = 1_000_000_000 + np.arange(5, dtype=np.int64) * 50_000_000
    T = _yaw_poses(5)
    path = write_tum(tmp_path / "t.tum", t_ns, T)
    evo_traj = file_interface.read_tum_trajectory_file(str(path))
    np.testing.assert_allclose(evo_traj.timestamps, t_ns * 1e-9, atol=1e-12)
    np.testing.assert_allclose(np.stack(evo_traj.poses_se3), T, atol=1e-9)


def test_readers_match_evo_on_real_files(shared_data: Path, kitti00: Path):
    from evo.tools import file_interface
    kitti = kitti00 / "KITTI_00_ORB.txt"
    ours = read_trajectory(kitti, "kitti")
    ref = file_interface.read_kitti_poses_file(str(kitti))
    assert ours.t_ns is None and len(ours) == ref.num_poses == 4541
    np.testing.assert_array_equal(ours.T_world_body, np.stack(ref.poses_se3))
    csv = shared_data / "euroc_V1_01_easy_micro" / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    ours = read_trajectory(csv)
    ref = file_interface.read_euroc_csv_trajectory(str(csv))
    assert len(ours) == ref.num_poses == 2895
    np.testing.assert_allclose(ours.positions_xyz, ref.positions_xyz, atol=1e-12)
    np.testing.assert_allclose(ours.T_world_body, np.stack(ref.poses_se3), atol=1e-9)
    np.testing.assert_allclose(ns_to_s(ours.t_ns), ref.timestamps, rtol=0, atol=1e-6)
    assert int(ours.t_ns[0]) == int(csv.read_text().splitlines()[1].split(",")[0])
    # a sequence folder and the mav0 folder resolve to the same csv
    for folder in (shared_data / "euroc_V1_01_easy_micro", shared_data / "euroc_V1_01_easy_micro" / "mav0"):
        np.testing.assert_array_equal(read_trajectory(folder).t_ns, ours.t_ns)


def test_evo_conversion_round_trip():
    t_ns = np.array([5, 1_500_000_001, 3_000_000_007], dtype=np.int64) + 1_600_000_000_000_000_000
    T = _yaw_poses(3)
    traj = to_evo(t_ns, T)
    np.testing.assert_allclose(traj.timestamps - 1.6e9, [5e-9, 1.500000001, 3.000000007], atol=3e-7)
    t_back, T_back = from_evo(traj)
    assert np.max(np.abs(t_back - t_ns)) < 300          # float seconds at 1.6e9 s hold ~0.24 µs
    np.testing.assert_allclose(T_back, T, atol=1e-12)
    t0, T0 = from_evo(to_evo(None, T))
    assert t0 is None and np.allclose(T0, T)
    np.testing.assert_array_equal(s_to_ns(ns_to_s(np.array([0, 123_456_789]))), [0, 123_456_789])
    assert Trajectory.from_evo(traj).timed


def test_detect_format(tmp_path: Path):
    (tmp_path / "a.txt").write_text("0.0 1 2 3 0 0 0 1\n")
    (tmp_path / "b.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    (tmp_path / "c.txt").write_text("1 2 3\n")
    assert detect_format(tmp_path / "a.txt") == "tum"
    assert detect_format(tmp_path / "b.txt") == "kitti"
    assert detect_format(tmp_path / "x.csv") == "euroc"
    with pytest.raises(InputError, match="3 fields"):
        detect_format(tmp_path / "c.txt")


@pytest.mark.parametrize("text, fmt, match", [
    ("0.0 1 2 3 0 0 0 1\n0.1 1 2 3 0 0 1\n", "tum", r"line 2: expected 8 fields.*found 7"),
    ("# c\n0.0 1 2 3 0 0 0 1\n0.1 1 2 x 0 0 0 1\n", "tum", r"line 3: 'x' is not a number"),
    ("0.0 1 2 3 0 0 0 0\n", "tum", r"zero quaternion"),
    ("0.0 1 2 nan 0 0 0 1\n", "tum", r"non-finite"),
    ("# only a comment\n", "tum", r"no pose rows"),
    ("1 0 0 0 0 1 0 0 0 0 1\n", "kitti", r"line 1: expected 12 fields"),
    ("#t\n1,1,2,3,1,0,0,0\n2x,1,2,3,1,0,0,0\n", "euroc", r"line 3: timestamp '2x' is not a number"),
])
def test_malformed_rows_name_file_and_line(tmp_path: Path, text: str, fmt: str, match: str):
    path = tmp_path / ("bad.csv" if fmt == "euroc" else "bad.txt")
    path.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        read_trajectory(path, fmt)
    assert info.value.path == str(path)


def test_missing_and_header(tmp_path: Path):
    with pytest.raises(InputError, match="does not exist"):
        read_trajectory(tmp_path / "nope.tum")
    with pytest.raises(InputError, match="has no mav0"):
        read_trajectory(tmp_path, "euroc")
    path = tmp_path / "h.tum"
    path.write_text("timestamp tx ty tz qx qy qz qw\n1.25 1 2 3 0 0 0 1\n")
    traj = read_tum(path)
    assert traj.t_ns.tolist() == [1_250_000_000] and traj.positions_xyz.tolist() == [[1, 2, 3]]


@pytest.mark.parametrize("header", [
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []",
    "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []",
    "timestamp,p_RS_R_x,p_RS_R_y,p_RS_R_z,q_RS_w,q_RS_x,q_RS_y,q_RS_z",     # no '#': evo cannot, we can
])
def test_euroc_csv_header_styles(tmp_path: Path, header: str):
    path = tmp_path / "t.csv"
    path.write_text(f"{header}\n1403636579763555584, 1.5, 2, 3, 0, 0, 0, 1\n1403636579813555456,1,2,3,1,0,0,0\n")
    traj = read_trajectory(path)
    assert traj.t_ns.tolist() == [1403636579763555584, 1403636579813555456]
    np.testing.assert_allclose(traj.T_world_body[0, :3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)  # qz = 1
    assert traj.positions_xyz[0].tolist() == [1.5, 2, 3]
    if header.startswith("#"):
        from evo.tools import file_interface
        evo = file_interface.read_euroc_csv_trajectory(str(path))
        np.testing.assert_array_equal(traj.seconds, evo.timestamps)        # evo's own float seconds
        np.testing.assert_allclose(traj.T_world_body, np.stack(evo.poses_se3), atol=1e-15)


def test_repeated_decreasing_and_fractional_stamps_warn_once_each(tmp_path: Path, caplog):
    path = tmp_path / "t.tum"
    path.write_text("# c\n1.0 0 0 0 0 0 0 1\n1.0 1 0 0 0 0 0 1\n2.0 2 0 0 0 0 0 1\n1.5 3 0 0 0 0 0 1\n"
                    "1.5 4 0 0 0 0 0 1\n1.5 5 0 0 0 0 0 1\n")
    with caplog.at_level("WARNING"):
        traj = read_tum(path)
    assert traj.t_ns.tolist() == [1_000_000_000, 1_000_000_000, 2_000_000_000] + [1_500_000_000] * 3  # file order
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 2
    assert msgs[0].startswith(f"{path}: line 3 (pose row 2) repeats the timestamp of the row before (3 such rows)")
    assert msgs[1].startswith(f"{path}: line 5 (pose row 4) has a timestamp earlier than the row before;")
    caplog.clear()
    csv = tmp_path / "f.csv"
    csv.write_text("#t\n1000.4,0,0,0,1,0,0,0\n2000.6,0,0,0,1,0,0,0\n")
    with caplog.at_level("WARNING"):
        traj = read_trajectory(csv)
    assert traj.t_ns.tolist() == [1000, 2001]
    np.testing.assert_array_equal(traj.seconds, [1000.4 / 1e9, 2000.6 / 1e9])       # what evo reads
    assert [r.getMessage() for r in caplog.records] == [
        f"{csv}: line 2: timestamp '1000.4' is not whole nanoseconds; read as nanoseconds (as evo does), "
        "rounded to the nearest ns"]
