"""``synth --replay``: the real V1_01 IMU and flight of the shared slice, cam0 rendered along it (issue 10).

Truth checks as for ``synth``: the IMU is the source's byte for byte, the ground truth is the source's moved by
one rigid motion about z (relative motions unchanged), the flight stays inside the room, frames sit on IMU
samples (or the requested offset after them), and warping a frame with its depth and the ground-truth poses
reproduces the next one. Then the estimator on it: no ground truth is read, no smoother reset, and the VIO
tracks the real take-off far better than the IMU alone.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ldyno.data import open_sequence
from ldyno.data.synthetic.replay import ReplayConfig, generate_replay
from ldyno.data.synthetic.scene import ROOM_MAX, ROOM_MIN
from test_synth_truth import _median_warp_error


@pytest.fixture(scope="module")
def replay(euroc_micro: Path, tmp_path_factory) -> Path:
    """12 s of the V1_01 flight (the still start and the take-off), 3 distractors."""
    out = tmp_path_factory.mktemp("replay") / "v101"
    return generate_replay(ReplayConfig(source=str(euroc_micro), duration_s=12.0), out, progress=False)


def test_replay_keeps_the_real_imu_and_moves_the_flight_rigidly(replay: Path, euroc_micro: Path):
    src = euroc_micro / "mav0"
    assert (replay / "mav0/imu0/data.csv").read_bytes() == (src / "imu0/data.csv").read_bytes()
    seq, ref = open_sequence("euroc", replay), open_sequence("euroc", euroc_micro)
    gt, gt0 = seq.groundtruth, ref.groundtruth
    assert np.array_equal(gt.t_ns, gt0.t_ns)
    T, T0 = gt.poses(), gt0.poses()
    rel = np.linalg.inv(T[:-1]) @ T[1:]
    rel0 = np.linalg.inv(T0[:-1]) @ T0[1:]
    assert np.abs(rel - rel0).max() < 1e-9                   # same motion, other place
    M = T[0] @ np.linalg.inv(T0[0])                          # the rigid placement: a rotation about z only
    assert abs(M[2, 2] - 1.0) < 1e-9 and np.abs(M[2, :2]).max() < 1e-9
    assert np.abs(M @ T0 - T).max() < 1e-6
    assert np.allclose(gt.gyro_bias, gt0.gyro_bias) and np.allclose(gt.accel_bias, gt0.accel_bias)
    # the rendered part of the flight stays inside the room, clear of the walls
    t_img = seq.images.t_ns
    p = T[(gt.t_ns >= t_img[0]) & (gt.t_ns <= t_img[-1]), :3, 3]
    assert np.all(p > ROOM_MIN + 0.3) and np.all(p < ROOM_MAX - 0.3)
    import yaml
    assert yaml.safe_load((replay / "synth.yaml").read_text())["fit"]["room_m"] == [8.0, 6.0, 3.0]   # the default


def _with_groundtruth(src: Path, dst: Path, edit) -> Path:
    """The slice copied to ``dst`` with its ground truth's values edited in place: ``edit(t_ns (N,), values (N,16))``
    (position, quaternion, velocity, biases; the timestamps and the IMU stay)."""
    import shutil
    shutil.copytree(src, dst)
    f = dst / "mav0/state_groundtruth_estimate0/data.csv"
    header, *rows = f.read_text().splitlines()
    t = np.array([int(r.split(",")[0]) for r in rows], np.int64)
    v = np.array([[float(x) for x in r.split(",")[1:]] for r in rows])
    edit(t, v)
    f.write_text("\n".join([header] + [",".join([r.split(",")[0]] + [repr(float(x)) for x in row])
                                        for r, row in zip(rows, v)]) + "\n")
    return dst


def _stretched_flight(src: Path, dst: Path, k: float) -> Path:
    """The slice with its ground-truth flight stretched ×k in x and y about the start (positions and velocities;
    the IMU no longer agrees with it, which rendering does not read): a flight far larger than the default room."""
    def stretch(t, v):
        v[:, :2] = v[0, :2] + k * (v[:, :2] - v[0, :2])
        v[:, 7:9] *= k
    return _with_groundtruth(src, dst, stretch)


def test_a_flight_larger_than_the_room_gets_a_larger_room(euroc_micro: Path, tmp_path: Path):
    """EuRoC's machine-hall flights do not fit in the 8 × 6 × 3 m room: the replay grows the room around the path
    (the path plus 1.5 m each side, whole metres), keeps the furniture and the distractors clear of it, records the
    room in synth.yaml, and renders frames that warp onto each other with their depth and poses."""
    import yaml
    from ldyno.data.synthetic.replay import GROWN_ROOM_PAD_M, WALL_MARGIN_M, _aabb_distance, plan_replay
    from ldyno.data.synthetic.scene import room_bounds
    src = _stretched_flight(euroc_micro, tmp_path / "big", 10.0)
    cfg = ReplayConfig(source=str(src), duration_s=12.0)
    _, motion, fit, scene = plan_replay(cfg)
    lo, hi = room_bounds(fit.room_m)
    t = motion.cam_t_ns
    path = motion.T_world_cam(t)[:, :3, 3]
    ext = path.max(0) - path.min(0)
    assert fit.room_m[0] > 8.0 and fit.room_m[2] == 3.0
    assert max(ext[:2]) > 12.0                                  # the stretched take-off: over 12 m in 12 s
    assert np.all(path - lo >= WALL_MARGIN_M) and np.all(hi - path >= WALL_MARGIN_M)
    pad = min((path[:, :2] - lo[:2]).min(), (hi[:2] - path[:, :2]).min())
    assert pad >= GROWN_ROOM_PAD_M - 0.05                       # (frame poses are interpolated between samples)
    for o in scene.objects:
        if o.name == "room":
            continue
        assert np.all(o.bounds[0] >= lo - 1e-9) and np.all(o.bounds[1] <= hi + 1e-9), o.name
        assert _aabb_distance(path, *o.bounds) >= cfg.clearance_m, o.name
    assert len(scene.distractors) == 3
    out = generate_replay(cfg, tmp_path / "r", progress=False)
    assert yaml.safe_load((out / "synth.yaml").read_text())["fit"]["room_m"] == list(fit.room_m)
    seq = open_sequence("euroc", out)
    for k in (120, 200):                                     # take-off, flight
        assert _median_warp_error(seq, k, k + 1) <= 3.0, k
    assert _median_warp_error(seq, 200, 206) > 3.0           # a wrong pose does not warp


def test_replay_frames_sit_on_imu_samples_at_20_hz(replay: Path, euroc_micro: Path, tmp_path: Path):
    seq = open_sequence("euroc", replay)
    t = seq.images.t_ns
    assert len(t) == 241 and np.all(np.isin(t, seq.imu.t_ns))
    assert np.all(np.abs(np.diff(t) - 50_000_000) < 1_000)
    off = generate_replay(ReplayConfig(source=str(euroc_micro), duration_s=0.5, cam_offset_ms=2.5),
                          tmp_path / "off", progress=False)
    t_off = open_sequence("euroc", off).images.t_ns
    assert np.array_equal(t_off, t[:len(t_off)] + 2_500_000)


def test_replay_warp_truth(replay: Path):
    seq = open_sequence("euroc", replay)
    for k in (30, 120, 200):                                 # still, take-off, flight
        assert _median_warp_error(seq, k, k + 1) <= 3.0, k
    assert _median_warp_error(seq, 200, 206) > 3.0           # a wrong pose does not warp


def _run(*args: str) -> dict:
    subprocess.run([sys.executable, "-m", "ldyno.cli", "run", "--quiet", *args], check=True, capture_output=True)
    out = Path(args[args.index("--out") + 1])
    return json.loads((out / "metrics.json").read_text())


def test_vio_tracks_the_replayed_takeoff_without_groundtruth(replay: Path, tmp_path: Path):
    """Default run (learned mask, init auto): a still start found in the IMU, no smoother reset, every frame
    estimated, and centimetres where the IMU alone drifts by metres. The same run without the ground-truth
    folder writes the same trajectory bytes."""
    rec = _run("--dataset", "euroc", "--path", str(replay), "--out", str(tmp_path / "vio"))
    imu = _run("--dataset", "euroc", "--path", str(replay), "--backend", "imu", "--out", str(tmp_path / "imu"))
    print("replay 12 s: vio", rec["ate_rmse_m"], "imu", imu["ate_rmse_m"], rec["frames_without_visual_factor"])
    assert rec["init"] == "still" and imu["init"] == "still"
    assert rec["smoother_resets"] == 0
    assert 0 < rec["backend_ms_p99"] <= rec["backend_ms_max"]
    assert rec["frames"] == 241 and len((tmp_path / "vio/trajectory.tum").read_text().splitlines()) == 242
    assert rec["ate_rmse_m"] < 0.10 and imu["ate_rmse_m"] > 1.0
    assert rec["visual_factors"] > 50          # of ~140 frames after the 5 s still start (checkpoint of issue 11: 65)


def test_run_output_does_not_depend_on_groundtruth_beside_the_data(euroc_micro: Path, tmp_path: Path):
    """The shared slice with and without state_groundtruth_estimate0: the same trajectory bytes, a row per frame."""
    import shutil
    bare = tmp_path / "bare"
    shutil.copytree(euroc_micro, bare, ignore=shutil.ignore_patterns("state_groundtruth_estimate0"))
    args = ["--max-frames", "40"]
    with_gt = _run("--dataset", "euroc", "--path", str(euroc_micro), "--out", str(tmp_path / "a"), *args)
    without = _run("--dataset", "euroc", "--path", str(bare), "--out", str(tmp_path / "b"), *args)
    a, b = (tmp_path / "a/trajectory.tum").read_bytes(), (tmp_path / "b/trajectory.tum").read_bytes()
    assert a == b and len(a.splitlines()) == 41     # header + one row per frame
    assert with_gt["init"] == without["init"] == "still"
    assert with_gt["ate_rmse_m"] is not None and without["ate_rmse_m"] is None


def test_init_groundtruth_without_groundtruth_is_an_error(euroc_micro: Path, tmp_path: Path):
    import shutil
    bare = tmp_path / "bare"
    shutil.copytree(euroc_micro / "mav0", bare / "mav0", ignore=shutil.ignore_patterns("state_groundtruth_estimate0"))
    r = subprocess.run([sys.executable, "-m", "ldyno.cli", "run", "--quiet", "--dataset", "euroc", "--path", str(bare),
                        "--init", "groundtruth", "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1].startswith("error: ") and "--init groundtruth needs" in r.stderr


def test_a_moving_start_is_aligned_visually_and_a_hopeless_one_is_a_clear_error(replay: Path, tmp_path: Path):
    """init auto from a frame in flight (8 s: after the take-off): no still start in the IMU, so the KLT tracks of
    the first 2 s are aligned with the IMU (init "motion"): gravity within 3 deg and the velocity within 0.3 m/s
    of the truth, and the run tracks as well as one started from the true state. An alignment that cannot be
    trusted (here: more tracks demanded than the image has) is an error (exit 2) that names --first-frame and
    --init groundtruth, and nothing is written."""
    from ldyno.pipeline import RunConfig, frame_times_imu, motion_start_state
    from ldyno.proxies import groundtruth_states, imu_samples_of
    seq = open_sequence("euroc", replay)
    cfg = RunConfig(dataset="euroc", path=str(replay))
    t0 = int(frame_times_imu(seq.images.t_ns, cfg, seq)[160])
    est = motion_start_state(seq, cfg, imu_samples_of(seq), t0)
    gt = groundtruth_states(seq.groundtruth, np.array([t0]), seq.path).state(0)
    R_gt, R_est = gt.T_world_body[:3, :3], est.T_world_body[:3, :3]
    tilt_deg = np.degrees(np.arccos(np.clip((R_gt.T @ [0, 0, 1]) @ (R_est.T @ [0, 0, 1]), -1, 1)))
    v_err = np.linalg.norm(R_gt.T @ gt.v_world - R_est.T @ est.v_world)
    print(f"moving start at 8 s: tilt {tilt_deg:.2f} deg, velocity error {v_err:.3f} m/s "
          f"(speed {np.linalg.norm(gt.v_world):.2f})")
    assert tilt_deg < 3.0 and v_err < 0.3
    args = ["--dataset", "euroc", "--path", str(replay), "--first-frame", "160", "--max-frames", "80"]
    moving = _run(*args, "--out", str(tmp_path / "m"))
    truth = _run(*args, "--init", "groundtruth", "--out", str(tmp_path / "gt"))
    print("4 s from a moving start: ATE", moving["ate_rmse_m"], "from the true state", truth["ate_rmse_m"])
    assert moving["init"] == "motion" and moving["frames"] == 80 and moving["smoother_resets"] == 0
    assert moving["ate_rmse_m"] < max(0.10, 2.0 * truth["ate_rmse_m"])
    (tmp_path / "strict.yaml").write_text("motion_init:\n  min_features: 100000\n")
    r = subprocess.run([sys.executable, "-m", "ldyno.cli", "run", "--quiet", *args, "--config",
                        str(tmp_path / "strict.yaml"), "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr[-500:]
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: ") and "no still start" in last and "visual-inertial start failed" in last
    assert "--first-frame" in last and "--init groundtruth" in last
    assert not (tmp_path / "o").exists()


def test_the_motion_start_runs_on_the_real_slice_and_refuses_a_still_camera(euroc_micro: Path, replay: Path,
                                                                              tmp_path: Path):
    """Real EuRoC images and IMU (the shared slice's hover): --init motion aligns and tracks (measured 4.3 mm ATE,
    7.2 mm from the still start). The replay's first frames are still: --init motion refuses them, naming the
    parallax it lacked."""
    rec = _run("--dataset", "euroc", "--path", str(euroc_micro), "--init", "motion", "--out", str(tmp_path / "m"))
    assert rec["init"] == "motion" and rec["frames"] == 95 and rec["smoother_resets"] == 0
    assert rec["ate_rmse_m"] < 0.02
    r = subprocess.run([sys.executable, "-m", "ldyno.cli", "run", "--quiet", "--dataset", "euroc", "--path",
                        str(replay), "--init", "motion", "--max-frames", "20", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "barely moves" in r.stderr.strip().splitlines()[-1]


def _gliding_start(src: Path, dst: Path, v_xyz) -> Path:
    """The slice with its ground truth turned into a straight glide at the constant velocity ``v_xyz`` (m/s, from the
    first ground-truth position; orientations and biases kept). The IMU is unchanged: it reads the MAV idling on
    the ground, which is what an IMU reads at constant velocity too (no acceleration, no turn)."""
    def glide(t, v):
        v[:, 0:3] = v[0, 0:3] + np.outer((t - t[0]) * 1e-9, v_xyz)
        v[:, 7:10] = v_xyz
    return _with_groundtruth(src, dst, glide)


def test_a_constant_velocity_start_is_not_taken_as_still(euroc_micro: Path, replay: Path, tmp_path: Path):
    """init auto asks the images before it takes a still start from the IMU. A 0.5 m/s glide rendered along the
    slice's idling IMU (3 s): the IMU reads still for 5.2 s, but the tracks of the first second move (lower quartile
    measured 21 px; the still replay's first second about 1 px, 1.3 px in this test's 12 s replay), so the still start is refused. The moving start
    cannot tell a constant velocity either (no acceleration: measured velocity sigma 0.79 m/s), so the run stops
    with a clear error (exit 2) that says why and names --init groundtruth, and writes nothing. Taking the start as
    still anyway (--init still, what auto did before) runs 1.09 m off in 3 s (measured; the true start 0.011 m)."""
    from ldyno.config import merge
    from ldyno.errors import InputError
    from ldyno.pipeline import RunConfig, frame_times_imu, start_disparity_px, start_state
    from ldyno.proxies import imu_samples_of
    glide = generate_replay(ReplayConfig(source=str(_gliding_start(euroc_micro, tmp_path / "src", [0.5, 0.0, 0.0])),
                                         duration_s=3.0), tmp_path / "glide", progress=False)
    for path, still_px in ((replay, True), (glide, False)):
        seq = open_sequence("euroc", path)
        cfg = RunConfig(dataset="euroc", path=str(path))
        t0 = int(frame_times_imu(seq.images.t_ns, cfg, seq)[0])
        d = start_disparity_px(seq, cfg, t0, 1.0)
        print(path.name, "disparity over the first second", d)
        assert (d < 3.0) if still_px else (d > 15.0), d
        if still_px:
            assert start_state(seq, cfg, imu_samples_of(seq), t0)[1] == "still"
        else:
            with pytest.raises(InputError, match="images move.*visual-inertial start failed"):
                start_state(seq, cfg, imu_samples_of(seq), t0)
            imu_alone = merge(cfg, {"init_still_max_disparity_px": float("inf")})     # the IMU alone: still
            assert start_state(seq, imu_alone, imu_samples_of(seq), t0)[1] == "still"
    r = subprocess.run([sys.executable, "-m", "ldyno.cli", "run", "--quiet", "--dataset", "euroc", "--path",
                        str(glide), "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr[-500:]
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: ") and "IMU reads still" in last and "images move" in last
    assert "--init groundtruth" in last and not (tmp_path / "o").exists()
    still = _run("--dataset", "euroc", "--path", str(glide), "--init", "still", "--out", str(tmp_path / "s"))
    assert still["init"] == "still" and still["ate_rmse_m"] > 0.5


def test_a_larger_room_can_be_asked_for(euroc_micro: Path, tmp_path: Path):
    """--room-m L W H: V1_01 in a 20 × 16 × 4 m hall (walls far out, as in EuRoC's machine hall); smaller than the
    default or on the synthetic loop it is an error."""
    from ldyno.data.synthetic.replay import plan_replay
    from ldyno.data.synthetic.scene import room_bounds
    _, motion, fit, scene = plan_replay(ReplayConfig(source=str(euroc_micro), room_m=(20, 16, 4)))
    lo, hi = room_bounds(fit.room_m)
    assert fit.room_m == (20.0, 16.0, 4.0) and np.allclose(scene.objects[0].bounds, (lo, hi))
    p = motion.T_world_cam(motion.cam_t_ns)[:, :3, 3]
    assert np.all(p > lo + 0.3) and np.all(p < hi - 0.3)
    for bad in (["--replay", str(euroc_micro), "--room-m", "7", "6", "3"], ["--room-m", "20", "16", "4"]):
        r = subprocess.run([sys.executable, "-m", "ldyno.cli", "synth", "--quiet", *bad, "--out", str(tmp_path / "o")],
                           capture_output=True, text=True)
        assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith("error: ") and "room" in r.stderr
        assert not (tmp_path / "o").exists()
