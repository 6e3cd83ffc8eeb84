"""`ldyno-vio ate` against evo's own Python API on files evo reads: the same statistics to 1e-6.

The reference figures come from evo alone: ``evo.tools.file_interface`` readers →
``evo.core.sync.associate_trajectories`` (max_diff 0.01 s, offset 0, as ``evo_ape``) →
``evo.main_ape.ape`` (translation part; se3 = ``-a``, sim3 = ``-as``, none). Ours come from the CLI
(``--json``). The small pairs are written here from a closed-form helix seen through a known Sim(3)
with seeded noise; KITTI is the shared ORB-SLAM2 pair.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from ldyno.cli import main
from ldyno.data.sequence import matrix_to_quat_wxyz

ALIGNS = ("se3", "sim3", "none")
STATS = ("rmse", "mean", "median", "std", "min", "max", "sse")


def _helix(t_s: np.ndarray) -> np.ndarray:
    """Closed-form body poses (N,4,4) at ``t_s`` (seconds from the start): a tilted, rising ellipse."""
    yaw, pitch = 0.2 * t_s, 0.1 * np.sin(0.5 * t_s)
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    T = np.tile(np.eye(4), (len(t_s), 1, 1))
    T[:, 0, :3] = np.stack([cy * cp, -sy, cy * sp], axis=1)
    T[:, 1, :3] = np.stack([sy * cp, cy, sy * sp], axis=1)
    T[:, 2, :3] = np.stack([-sp, 0 * t_s, cp], axis=1)
    T[:, :3, 3] = np.stack([3 * np.cos(0.2 * t_s), 2 * np.sin(0.3 * t_s), 0.5 * np.sin(0.1 * t_s) + 0.1 * t_s], axis=1)
    return T


def _estimate(t_s: np.ndarray, seed: int) -> np.ndarray:
    """The helix through a known Sim(3) (scale 0.8, 30° about z, a shift) plus 5 cm / ~1° seeded noise."""
    rng = np.random.default_rng(seed)
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    T = _helix(t_s)
    out = T.copy()
    for i in range(len(T)):
        w = rng.normal(0, 0.01, 3)
        th = np.linalg.norm(w)
        k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / th
        R_noise = np.eye(3) + np.sin(th) * k + (1 - np.cos(th)) * k @ k
        out[i, :3, :3] = R @ T[i, :3, :3] @ R_noise
    out[:, :3, 3] = 0.8 * T[:, :3, 3] @ R.T + [1.0, -2.0, 0.5] + rng.normal(0, 0.05, (len(T), 3))
    return out


def _tum_text(stamps: list[str], T: np.ndarray, comment: str = "# timestamp tx ty tz qx qy qz qw") -> str:
    """TUM as evo writes/reads it: single spaces, quaternion xyzw, stamps given as text."""
    q = matrix_to_quat_wxyz(T[:, :3, :3])
    rows = [comment] + [f"{st} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} {qi[1]:.12f} {qi[2]:.12f} {qi[3]:.12f} {qi[0]:.12f}"
                        for st, p, qi in zip(stamps, T[:, :3, 3], q)]
    return "\n".join(rows) + "\n"


def _euroc_text(t_ns: np.ndarray, T: np.ndarray, header: str, extra_columns: int = 0, sep: str = ",") -> str:
    q = matrix_to_quat_wxyz(T[:, :3, :3])
    rows = [header]
    for ti, p, qi in zip(t_ns, T[:, :3, 3], q):
        vals = [str(int(ti))] + [f"{v:.9f}" for v in p] + [f"{v:.12f}" for v in qi] + ["0.0"] * extra_columns
        rows.append(sep.join(vals))
    return "\n".join(rows) + "\n"


T0_S = 1305031102.0          # a TUM-RGBD-like epoch: float seconds there hold ~0.24 µs
EUROC_GT_HEADER = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
                   "q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
                   "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
                   "b_a_RS_S_z [m s^-2]")
EUROC_EST_HEADER = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []"


def _float_second_stamps(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Reference at 200 Hz (30 s); estimate at ~20 Hz with ±4 ms jitter, every 7th stamp exactly midway
    between two reference stamps (a tie evo breaks by its float arithmetic); the reference has a 1 s gap,
    so the ~19 estimate stamps inside it have no reference stamp within max_diff."""
    rng = np.random.default_rng(seed)
    t_ref = np.arange(6000) * 0.005
    t_ref = t_ref[(t_ref < 15.0) | (t_ref >= 16.0)]
    t_est = np.arange(1, 599) * 0.05 + rng.uniform(-0.004, 0.004, 598)
    t_est[::7] = np.round(t_est[::7] / 0.005) * 0.005 + 0.0025
    return t_ref, np.sort(t_est)


def _write_pair(kind: str, root: Path) -> tuple[Path, Path, str, str]:
    """(reference, estimate, evo reader of the reference, evo reader of the estimate) for one pair kind."""
    t_ref, t_est = _float_second_stamps(seed=7)
    gt, est = root / f"{kind}_gt", root / f"{kind}_est"
    if kind in ("tum-float-s", "tum-repeated", "tum-unsorted-ref"):
        gt, est = gt.with_suffix(".txt"), est.with_suffix(".txt")
        ref_T = _helix(t_ref)
        stamps_ref = [f"{T0_S + t:.6f}" for t in t_ref]
        est_T = _estimate(t_est, seed=3)
        stamps_est = [f"{T0_S + t:.6f}" for t in t_est]
        if kind == "tum-repeated":               # pose row 433 repeats row 432's timestamp (another pose)
            stamps_est[432] = stamps_est[431]
        if kind == "tum-unsorted-ref":           # two reference rows swapped: evo falls back to linear search
            stamps_ref[1000], stamps_ref[1001] = stamps_ref[1001], stamps_ref[1000]
            ref_T[[1000, 1001]] = ref_T[[1001, 1000]]
        gt.write_text(_tum_text(stamps_ref, ref_T))
        est.write_text("# an estimate\n# with two comment lines\n" + _tum_text(stamps_est, est_T, comment="#"))
        return gt, est, "tum", "tum"
    if kind == "euroc-csv":
        gt, est = gt.with_suffix(".csv"), est.with_suffix(".csv")
        t0_ns = 1_403_636_579_763_555_584
        ref_ns = t0_ns + np.round(t_ref * 1e9).astype(np.int64)
        est_ns = t0_ns + np.round(t_est * 1e9).astype(np.int64)
        gt.write_text(_euroc_text(ref_ns, _helix(t_ref), EUROC_GT_HEADER, extra_columns=9, sep=", "))
        est.write_text(_euroc_text(est_ns, _estimate(t_est, seed=5), EUROC_EST_HEADER))
        return gt, est, "euroc", "euroc"
    raise AssertionError(kind)


def _evo_stats(gt: Path, est: Path, ref_reader: str, est_reader: str, align: str) -> dict:
    """evo_ape's figures via evo's API only."""
    from evo.core import metrics, sync
    from evo.main_ape import ape
    from evo.tools import file_interface
    read = {"tum": file_interface.read_tum_trajectory_file, "euroc": file_interface.read_euroc_csv_trajectory,
            "kitti": file_interface.read_kitti_poses_file}
    ref, traj = read[ref_reader](str(gt)), read[est_reader](str(est))
    if ref_reader != "kitti":
        ref, traj = sync.associate_trajectories(ref, traj, max_diff=0.01, offset_2=0.0)
    res = ape(ref, traj, metrics.PoseRelation.translation_part, align=align != "none",
              correct_scale=align == "sim3")
    return {**{k: float(res.stats[k]) for k in STATS}, "n": len(res.np_arrays["error_array"])}


def _ours(gt: Path, est: Path, align: str, capsys) -> dict:
    rc = main(["ate", "--gt", str(gt), "--est", str(est), "--align", align, "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    return json.loads(out)


def _show(request, capsys, text: str) -> None:
    """The measured agreement, on the terminal with ``pytest -s`` (silent otherwise)."""
    if request.config.getoption("capture") == "no":
        with capsys.disabled():
            print(text)


def _assert_same(ours: dict, evo: dict) -> float:
    assert ours["n"] == evo["n"]
    worst = max(abs(ours[k] - evo[k]) for k in STATS)
    for k in STATS:
        assert ours[k] == pytest.approx(evo[k], rel=0, abs=1e-6 * max(1.0, abs(evo[k]))), k
    return worst


@pytest.mark.parametrize("kind", ["tum-float-s", "tum-repeated", "tum-unsorted-ref", "euroc-csv"])
def test_ate_matches_evo_api_on_written_pairs(kind: str, tmp_path: Path, capsys, request):
    gt, est, r_ref, r_est = _write_pair(kind, tmp_path)
    for align in ALIGNS:
        evo = _evo_stats(gt, est, r_ref, r_est, align)
        ours = _ours(gt, est, align, capsys)
        assert ours["alignment"] == align
        worst = _assert_same(ours, evo)
        _show(request, capsys, f"{kind} {align}: n={evo['n']} rmse={evo['rmse']:.6f} max |ours - evo| = {worst:.1e}")
        assert 570 < evo["n"] < 585                  # the stamps in the reference's gap stay unpaired


def test_ate_matches_evo_api_on_kitti(kitti00: Path, capsys, request):
    gt, est = kitti00 / "KITTI_00_gt.txt", kitti00 / "KITTI_00_ORB.txt"
    for align in ALIGNS:
        evo = _evo_stats(gt, est, "kitti", "kitti", align)
        worst = _assert_same(_ours(gt, est, align, capsys), evo)
        _show(request, capsys, f"kitti00 {align}: n={evo['n']} rmse={evo['rmse']:.6f} max |ours - evo| = {worst:.1e}")
        assert evo["n"] == 4541


def test_repeated_timestamp_is_one_warning_naming_file_and_line(tmp_path: Path, capsys, caplog):
    """The issue's case: evo_ape scores a float-second TUM estimate with a repeated stamp at pose row 433;
    so does ate (both rows kept and paired, as evo pairs them), with one warning line."""
    gt, est, _, _ = _write_pair("tum-repeated", tmp_path)
    with caplog.at_level(logging.WARNING, logger="ldyno"):
        ours = _ours(gt, est, "se3", capsys)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1, warnings
    # two comment lines and the header comment come first: pose row 433 is file line 436
    assert warnings[0].startswith(f"{est}: line 436 (pose row 433) repeats the timestamp of the row before; "
                                  "kept, as evo does")
    assert ours["n"] == _evo_stats(gt, est, "tum", "tum", "se3")["n"]
    # the repeated row is paired: one more pair than without it
    lines = est.read_text().splitlines()
    without = tmp_path / "without.txt"
    without.write_text("\n".join(lines[:435] + lines[436:]) + "\n")
    assert _ours(gt, without, "se3", capsys)["n"] == ours["n"] - 1


def test_float_seconds_of_the_file_decide_ties_as_in_evo(tmp_path: Path):
    """The estimate's midway stamps are ties in exact decimal; evo breaks them with its own float seconds
    (EuRoC: float(ns text) / 1e9), and pairing on those, not on seconds recomputed from integer ns, gives
    evo's pairs exactly (recomputed seconds differ by up to one ulp, 0.24 µs, and flip some ties)."""
    from evo.core import sync
    from evo.tools import file_interface
    from ldyno.evaluation.metrics import paired
    from ldyno.evaluation.trajectories import ns_to_s, read_trajectory
    gt, est, _, _ = _write_pair("euroc-csv", tmp_path)
    ref_e, est_e = sync.associate_trajectories(file_interface.read_euroc_csv_trajectory(str(gt)),
                                               file_interface.read_euroc_csv_trajectory(str(est)), max_diff=0.01)
    ref, traj = read_trajectory(gt), read_trajectory(est)
    ref_o, est_o = paired(ref, traj)
    np.testing.assert_array_equal(ref_o.seconds, ref_e.timestamps)
    np.testing.assert_array_equal(est_o.seconds, est_e.timestamps)
    np.testing.assert_array_equal(ref_o.T_world_body[:, :3, 3], ref_e.positions_xyz)
    # the check has teeth: seconds from integer ns would pair some ties with the other neighbour
    i_est, i_ref = sync.matching_time_indices(ns_to_s(traj.t_ns), ns_to_s(ref.t_ns), 0.01)
    assert np.count_nonzero(ref.seconds[i_ref] != ref_e.timestamps) > 0


def _evo_rpe_stats(gt: Path, est: Path, reader: str, delta: float, unit: str, relation: str) -> dict:
    """evo_rpe's figures via evo's API only (no alignment; consecutive pairs, as evo_rpe without --all_pairs)."""
    from evo.core import metrics, sync
    from evo.main_rpe import rpe
    from evo.tools import file_interface
    read = {"tum": file_interface.read_tum_trajectory_file, "kitti": file_interface.read_kitti_poses_file}
    ref, traj = read[reader](str(gt)), read[reader](str(est))
    if reader != "kitti":
        ref, traj = sync.associate_trajectories(ref, traj, max_diff=0.01, offset_2=0.0)
    rel = {"t": metrics.PoseRelation.translation_part, "r": metrics.PoseRelation.rotation_angle_deg}[relation]
    res = rpe(ref, traj, rel, delta=delta, delta_unit={"frames": metrics.Unit.frames, "m": metrics.Unit.meters}[unit],
              all_pairs=False)
    return {**{k: float(res.stats[k]) for k in STATS}, "n": len(res.np_arrays["error_array"])}


def _ours_rpe(gt: Path, est: Path, args: list[str], capsys) -> dict:
    rc = main(["rpe", "--gt", str(gt), "--est", str(est), *args, "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    return json.loads(out)


def test_rpe_matches_evo_api(kitti00: Path, tmp_path: Path, capsys, request):
    """`ldyno-vio rpe` against evo's own RPE: the written float-second TUM pair (20 frames) and the KITTI pair
    (100 frames and 100 m of path), translation and rotation, to 1e-6."""
    gt, est, _, _ = _write_pair("tum-float-s", tmp_path)
    cases = [(gt, est, "tum", 20, "frames"), (kitti00 / "KITTI_00_gt.txt", kitti00 / "KITTI_00_ORB.txt", "kitti", 100,
                                                "frames"), (kitti00 / "KITTI_00_gt.txt", kitti00 / "KITTI_00_ORB.txt",
                                                            "kitti", 100, "m")]
    for g, e, reader, delta, unit in cases:
        ours = _ours_rpe(g, e, ["--delta", str(delta), "--delta-unit", unit], capsys)
        assert (ours["delta"], ours["delta_unit"], ours["alignment"]) == (delta, unit, "none")
        for rel, key in (("t", "trans_m"), ("r", "rot_deg")):
            evo = _evo_rpe_stats(g, e, reader, delta, unit, rel)
            worst = _assert_same({**ours[key], "n": ours["n"]}, evo)
            _show(request, capsys, f"rpe {reader} {delta} {unit} {key}: n={evo['n']} rmse={evo['rmse']:.6f} "
                                   f"max |ours - evo| = {worst:.1e}")


def test_rpe_of_a_known_drift_from_files(tmp_path: Path, capsys):
    """Closed form through the CLI: a straight line at 0.05 m per frame, the estimate 2 % long and yawing
    0.001 rad per frame → over 20 frames 0.02 rad per pair and the translation error below; a non-positive or
    fractional frame delta is an error (exit 2)."""
    n = 201
    t_s = np.arange(n) * 0.05
    gt_T = np.tile(np.eye(4), (n, 1, 1))
    gt_T[:, 0, 3] = 0.05 * np.arange(n)
    est_T = gt_T.copy()
    est_T[:, 0, 3] *= 1.02
    for i in range(n):
        c, s = np.cos(0.001 * i), np.sin(0.001 * i)
        est_T[i, :2, :2] = [[c, -s], [s, c]]
    stamps = [f"{T0_S + t:.6f}" for t in t_s]
    gt, est = tmp_path / "gt.txt", tmp_path / "est.txt"
    gt.write_text(_tum_text(stamps, gt_T))
    est.write_text(_tum_text(stamps, est_T))
    ours = _ours_rpe(gt, est, ["--delta", "20"], capsys)
    assert ours["n"] == 10
    np.testing.assert_allclose(ours["rot_deg"]["max"], np.degrees(0.02), rtol=1e-6)
    np.testing.assert_allclose(ours["rot_deg"]["min"], np.degrees(0.02), rtol=1e-6)
    # pair i → i + 20: the truth moves (1, 0, 0) m; the estimate moves R_iᵀ (1.02, 0, 0) in its own frame i
    # (R_i = yaw 0.001·i), so the error is |(1.02 cos θ_i − 1, −1.02 sin θ_i)|
    # (evo's relative error (Q_i⁻¹Q_j)⁻¹ (P_i⁻¹P_j))
    errs = [np.hypot(np.cos(0.001 * i) * 1.02 - 1.0, -np.sin(0.001 * i) * 1.02) for i in range(0, n - 20, 20)]
    assert ours["trans_m"]["max"] == pytest.approx(max(errs), rel=1e-6)
    assert ours["trans_m"]["min"] == pytest.approx(min(errs), rel=1e-6)
    assert ours["trans_m"]["rmse"] == pytest.approx(float(np.sqrt(np.mean(np.square(errs)))), rel=1e-6)
    assert main(["rpe", "--gt", str(gt), "--est", str(est), "--delta", "20"]) == 0   # the text form, same figures
    text = capsys.readouterr().out.splitlines()
    assert text[0] == "RPE over pose pairs 20 frames apart, alignment none, 10 pairs"
    assert text[2] == f"    rmse   {ours['trans_m']['rmse']:.6f}" and text[9] == f"    rmse   {ours['rot_deg']['rmse']:.6f}"
    for bad in (["--delta", "0"], ["--delta", "2.5"]):
        assert main(["rpe", "--gt", str(gt), "--est", str(est), *bad]) == 2
        assert capsys.readouterr().err.startswith("error: RPE delta")
