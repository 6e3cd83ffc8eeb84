"""`ldyno-vio proxies` on the real EuRoC slice (145 s of ADIS16448 IMU) and on broken inputs."""

from pathlib import Path

import numpy as np

from ldyno.cli import main
from ldyno.data import open_sequence
from ldyno.data.sequence import quat_wxyz_to_matrix
from ldyno.proxies import CSV_HEADER, sequence_proxies


def _read_csv(path: Path):
    lines = path.read_text().splitlines()
    assert lines[0] == CSV_HEADER
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    t0 = np.array([int(ln.split(",")[0]) for ln in lines[1:]])
    t1 = np.array([int(ln.split(",")[1]) for ln in lines[1:]])
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, 3] = rows[:, 2:5]
    T[:, :3, :3] = quat_wxyz_to_matrix(rows[:, 5:9])
    return t0, t1, T


def _errors(gt, t0, t1, T):
    te, re = [], []
    for a, b, Tk in zip(t0, t1, T):
        truth = np.linalg.inv(gt.interpolate_pose(int(a))) @ gt.interpolate_pose(int(b))
        te.append(np.linalg.norm(Tk[:3, 3] - truth[:3, 3]))
        E = truth[:3, :3].T @ Tk[:3, :3]
        re.append(np.degrees(np.arccos(np.clip((np.trace(E) - 1) / 2, -1, 1))))
    return np.mean(te), np.mean(re)


def test_windowed_proxies_match_groundtruth_on_euroc(euroc_micro, tmp_path, capsys):
    out = tmp_path / "p.csv"
    rc = main(["proxies", "--dataset", "euroc", "--path", str(euroc_micro), "--window-s", "0.5",
               "--init", "groundtruth", "--out", str(out)])
    assert rc == 0
    t0, t1, T = _read_csv(out)
    seq = open_sequence("euroc", euroc_micro)
    assert len(T) >= 280                                    # the whole 145 s, back to back
    assert np.all(t0[1:] == t1[:-1])
    np.testing.assert_allclose((t1 - t0) * 1e-9, 0.5, atol=0.026)
    trans_m, rot_deg = _errors(seq.groundtruth, t0, t1, T)
    assert trans_m <= 0.010, trans_m                          # measured 0.62 cm
    assert rot_deg <= 0.1, rot_deg                            # measured 0.061°
    # refusing to overwrite, then --force
    assert main(["proxies", "--dataset", "euroc", "--path", str(euroc_micro), "--window-s", "0.5",
                 "--out", str(out)]) == 2
    assert "use --force" in capsys.readouterr().err
    assert main(["proxies", "--dataset", "euroc", "--path", str(euroc_micro), "--window-s", "0.5",
                 "--out", str(out), "--force"]) == 0


def test_camera_pair_proxies_for_training(euroc_micro):
    seq = open_sequence("euroc", euroc_micro)
    p = sequence_proxies(seq, init="groundtruth")
    cam = seq.images.t_ns
    assert len(p) == len(cam) - 1 and np.all(p.t0_ns == cam[:-1]) and np.all(p.t1_ns == cam[1:])
    T_bc = seq.camera.T_body_cam
    np.testing.assert_allclose(p.T_cam0_cam1, np.linalg.inv(T_bc) @ p.T_body0_body1 @ T_bc, atol=1e-12)
    np.testing.assert_allclose(p.rel6_cam[:, :3], p.T_cam0_cam1[:, :3, 3])
    trans_m, rot_deg = _errors(seq.groundtruth, p.t0_ns, p.t1_ns, p.T_body0_body1)
    assert trans_m < 5e-4 and rot_deg < 0.02                # 50 ms windows: measured 0.06 mm, 0.005°


def test_vio_start_proxies_and_their_printed_error(euroc_micro, tmp_path, capsys):
    # the default start states: the project's own VIO on the full image (no ground truth read)
    out = tmp_path / "v.csv"
    assert main(["proxies", "--dataset", "euroc", "--path", str(euroc_micro), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    t0, t1, T = _read_csv(out)
    seq = open_sequence("euroc", euroc_micro)
    assert np.all(t0 == seq.images.t_ns[:-1]) and np.all(t1 == seq.images.t_ns[1:])
    trans_m, rot_deg = _errors(seq.groundtruth, t0, t1, T)
    assert trans_m <= 1e-3 and rot_deg <= 0.02, (trans_m, rot_deg)   # measured 0.38 mm, 0.0065° (GT start: 0.06 mm)
    assert f"translation mean {trans_m * 100:.3f} cm" in printed and f"rotation mean {rot_deg:.4f} deg" in printed


def _rewrite_imu(seq_dir: Path, keep):
    csv = seq_dir / "mav0" / "imu0" / "data.csv"
    lines = csv.read_text().splitlines()
    header, rows = lines[0], lines[1:]
    csv.write_text("\n".join([header] + [r for i, r in enumerate(rows) if keep(i, len(rows))]) + "\n")


def _run_bad(seq_dir, tmp_path, capsys, *extra):
    out = tmp_path / "bad.csv"
    rc = main(["proxies", "--dataset", "euroc", "--path", str(seq_dir), "--out", str(out), "--init", "estimate", *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and not out.exists()
    assert len(err) == 1 and err[0].startswith("error: ")
    return err[0]


def test_imu_not_covering_the_images_is_an_error(tiny_euroc, tmp_path, capsys):
    seq = tiny_euroc(n_frames=5)
    _rewrite_imu(seq, lambda i, n: i < n - 40)               # IMU ends 200 ms early
    msg = _run_bad(seq, tmp_path, capsys)
    assert "imu0/data.csv" in msg and "does not cover the image span" in msg


def test_imu_gap_is_an_error(tiny_euroc, tmp_path, capsys):
    seq = tiny_euroc(n_frames=5)
    _rewrite_imu(seq, lambda i, n: not 20 <= i < 30)         # 55 ms hole
    msg = _run_bad(seq, tmp_path, capsys)
    assert "imu0/data.csv" in msg and "gap" in msg


def test_groundtruth_init_without_groundtruth_is_an_error(tiny_euroc, tmp_path, capsys):
    seq = tiny_euroc(n_frames=5, groundtruth=False)
    msg = _run_bad(seq, tmp_path, capsys, "--init", "groundtruth")
    assert "no ground truth" in msg


def test_estimate_init_needs_no_groundtruth(tiny_euroc):
    # tiny_euroc: the body spins in place about world z at 0.1 rad/s, specific force = gravity only
    seq = open_sequence("euroc", tiny_euroc(n_frames=5, groundtruth=False))
    p = sequence_proxies(seq, init="estimate")
    assert len(p) == 4
    dt = (p.t1_ns - p.t0_ns) * 1e-9
    np.testing.assert_allclose(p.rel6_cam[:, 3:] @ seq.camera.T_body_cam[:3, :3].T,   # camera → body axes
                               np.outer(0.1 * dt, [0, 0, 1]), atol=1e-7)
    np.testing.assert_allclose(p.T_body0_body1[:, :3, 3], 0, atol=1e-7)
