"""The real EuRoC V1_01 slice as ROS1 and ROS2 bags with Kalibr files (issue 12): ``run`` gives the ASL folder's
trajectory, ``info`` lists the topics, ``proxies`` and ``bench`` read the bag, ``train`` trains on it."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import yaml

from ldyno.cli import main
from ldyno.data import open_sequence
from ldyno.data.euroc import read_sensor_yaml
from ldyno.data.rosbag import write_bag
from ldyno.evaluation.trajectories import read_tum
from ldyno.pipeline import START_SEARCH_S

N_FRAMES = 24      # frames in the bags (1.15 s of the hover: a few seconds per run)
RUN_FRAMES = 20    # frames each `run` uses
IMU_MARGIN_S = START_SEARCH_S   # IMU in the bags around the frames: as far past them as init auto looks for its
                                # still start, so that the bags hold the same data the folder runs read


def _kalibr_from_sensor_yaml(euroc, out):
    """Kalibr's two files written from the slice's own sensor.yaml values (T_cam_imu = inv(T_BS))."""
    cam = read_sensor_yaml(euroc / "mav0" / "cam0" / "sensor.yaml")
    imu = read_sensor_yaml(euroc / "mav0" / "imu0" / "sensor.yaml")
    T_cam_imu = np.linalg.inv(np.asarray(cam["T_BS"]["data"], float).reshape(4, 4))
    camchain = out / "camchain-imucam.yaml"
    camchain.write_text(yaml.safe_dump({"cam0": {
        "T_cam_imu": T_cam_imu.tolist(), "cam_overlaps": [], "camera_model": "pinhole",
        "distortion_coeffs": cam["distortion_coefficients"], "distortion_model": "radtan",
        "intrinsics": cam["intrinsics"], "resolution": cam["resolution"], "rostopic": "/cam0/image_raw",
        "timeshift_cam_imu": 0.0}}))
    imu_yaml = out / "imu.yaml"
    imu_yaml.write_text(yaml.safe_dump({k: imu[k] for k in ("accelerometer_noise_density", "accelerometer_random_walk",
                                                             "gyroscope_noise_density", "gyroscope_random_walk")}
                                       | {"rostopic": "/imu0", "update_rate": imu["rate_hz"]}))
    return camchain, imu_yaml


@pytest.fixture(scope="module")
def bags(euroc_micro, tmp_path_factory):
    out = tmp_path_factory.mktemp("bags")
    seq = open_sequence("euroc", euroc_micro)
    calib = _kalibr_from_sensor_yaml(euroc_micro, out)
    imu = {"imu_margin_s": IMU_MARGIN_S}
    ros1 = write_bag(seq, out / "V1_01.bag", storage="ros1", max_frames=N_FRAMES, receipt_delay_ns=2_000_000, **imu)
    ros2 = write_bag(seq, out / "V1_01_ros2", storage="sqlite3", max_frames=N_FRAMES, encoding="bgr8", **imu)
    mcap = write_bag(seq, out / "V1_01_mcap", storage="mcap", max_frames=N_FRAMES, encoding="png", **imu)
    gt = euroc_micro / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    return {"ros1": ros1, "sqlite3": ros2, "mcap": mcap, "calib": calib, "gt": gt, "seq": seq}


def _bag_args(bags, kind):
    return ["--dataset", "rosbag", "--path", str(bags[kind]), "--calib", str(bags["calib"][0]),
            "--imu-calib", str(bags["calib"][1]), "--groundtruth", str(bags["gt"])]


def _run(capsys, argv):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    assert rc == 0, out.err
    return out.out


def test_run_on_bags_gives_the_folder_trajectory(bags, euroc_micro, tmp_path, capsys):
    common = ["--mask", "none", "--backend", "vio", "--max-frames", RUN_FRAMES, "--quiet"]
    _run(capsys, ["run", "--dataset", "euroc", "--path", euroc_micro, *common, "--out", tmp_path / "asl"])
    ref = read_tum(tmp_path / "asl" / "trajectory.tum")
    ref_metrics = json.loads((tmp_path / "asl" / "metrics.json").read_text())
    assert len(ref) == RUN_FRAMES
    for kind in ("ros1", "sqlite3", "mcap"):
        out = tmp_path / kind
        _run(capsys, ["run", *_bag_args(bags, kind), *common, "--out", out])
        est = read_tum(out / "trajectory.tum")
        assert np.array_equal(est.t_ns, ref.t_ns), kind
        diff_m = np.abs(est.T_world_body[:, :3, 3] - ref.T_world_body[:, :3, 3]).max()
        assert diff_m <= 1e-6, (kind, diff_m)
        m = json.loads((out / "metrics.json").read_text())
        for key in ("inliers_mean", "outliers_mean", "reproj_error_px", "rot_err_median_deg"):   # same pixels
            assert m[key] == pytest.approx(ref_metrics[key], rel=1e-9, abs=1e-12), (kind, key)
        assert m["dataset"] == "rosbag" and m["ate_rmse_m"] == pytest.approx(ref_metrics["ate_rmse_m"], abs=1e-6)
        cfg = yaml.safe_load((out / "config.yaml").read_text())
        assert cfg["rosbag"]["calib"] == str(bags["calib"][0])


def test_info_lists_topics_counts_and_rates(bags, capsys):
    seq = bags["seq"]
    margin_ns = int(IMU_MARGIN_S * 1e9)
    t0, t1 = seq.images.t_ns[0] - margin_ns, seq.images.t_ns[N_FRAMES - 1] + margin_ns
    n_imu = int(np.count_nonzero((seq.imu.t_ns >= t0) & (seq.imu.t_ns <= t1)))
    for kind in ("ros1", "sqlite3"):
        info = json.loads(_run(capsys, ["info", *_bag_args(bags, kind), "--json"]))
        topics = {t["topic"]: t for t in info["topics"]}
        assert set(topics) == {"/cam0/image_raw", "/imu0"}
        assert topics["/cam0/image_raw"]["count"] == N_FRAMES and topics["/imu0"]["count"] == n_imu
        assert topics["/cam0/image_raw"]["rate_hz"] == pytest.approx(20.0, abs=0.01)
        assert topics["/imu0"]["rate_hz"] == pytest.approx(200.0, abs=0.1)
        assert info["cam0"]["count"] == N_FRAMES and info["imu"]["count"] == n_imu
        assert info["cam0"]["cam_imu_offset_ns"] == 0 and info["groundtruth"]["count"] == len(seq.groundtruth)
    text = _run(capsys, ["info", *_bag_args(bags, "ros1")])
    assert "topic /cam0/image_raw" in text and "sensor_msgs/msg/Image" in text and f"{N_FRAMES} messages at 20 Hz" in text


def test_proxies_and_bench_read_the_bag(bags, euroc_micro, tmp_path, capsys):
    """Proxies start from the VIO's own smoothed states, which depend on every frame the run sees: so the folder
    is cut to the bag's frames (cam0/data.csv rows) to compare like with like."""
    import shutil
    cut = tmp_path / "cut"
    shutil.copytree(euroc_micro, cut)
    rows = (cut / "mav0/cam0/data.csv").read_text().splitlines(keepends=True)
    (cut / "mav0/cam0/data.csv").write_text("".join(rows[:1 + N_FRAMES]))
    _run(capsys, ["proxies", *_bag_args(bags, "ros1"), "--out", tmp_path / "bag.csv"])
    _run(capsys, ["proxies", "--dataset", "euroc", "--path", cut, "--out", tmp_path / "asl.csv"])
    bag_rows = (tmp_path / "bag.csv").read_text().splitlines()
    asl_rows = (tmp_path / "asl.csv").read_text().splitlines()
    assert len(bag_rows) == N_FRAMES and bag_rows == asl_rows[:N_FRAMES]     # header + consecutive camera pairs
    _run(capsys, ["bench", *_bag_args(bags, "sqlite3"), "--detectors", "orb", "--masks", "none",
                  "--backend", "vo", "--max-frames", 8, "--quiet", "--out", tmp_path / "bench"])
    records = json.loads((tmp_path / "bench" / "bench.json").read_text())
    records = records if isinstance(records, list) else records["records"]
    assert [(r["dataset"], r["frames"]) for r in records] == [("rosbag", 8)]


def test_train_on_a_bag_matches_the_same_frames_as_a_folder(bags, tmp_path, capsys):
    """A few steps of tiny-model training on the ROS1 bag give bit-identical weights to training on an ASL
    folder holding the same frames and IMU samples."""
    from ldyno.data.euroc import image_name, write_euroc_skeleton
    from ldyno.model.checkpoint import load_checkpoint, model_from_checkpoint, weights_sha256
    bag_seq = open_sequence("rosbag", bags["ros1"], _cfg_of(bags))
    folder = tmp_path / "asl"
    cam_dir = write_euroc_skeleton(folder, bag_seq.imu, bags["seq"].camera, bag_seq.images.t_ns, None)
    for i, t in enumerate(bag_seq.images.t_ns):
        shutil.copy(bags["seq"].images.paths[i], cam_dir / "data" / image_name(t))
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump({"model": {"input_width": 32, "input_height": 24, "encoder_channels": [8, 8], "stride": 8,
                                             "feature_channels": 16, "attention_heads": 2, "attention_ff": 32,
                                             "descriptor_dim": 16, "lstm_hidden": 16},
                                   "window": 3, "batch_size": 2}))
    common = ["--epochs", 1, "--config", cfg, "--device", "cpu", "--quiet"]
    bag_args = [a for a in _bag_args(bags, "ros1") if a not in ("--groundtruth", str(bags["gt"]))]
    assert "trained 1 epochs" in _run(capsys, ["train", *bag_args, *common, "--out", tmp_path / "bag_run"])
    _run(capsys, ["train", "--dataset", "euroc", "--path", folder, *common, "--out", tmp_path / "asl_run"])
    shas = [weights_sha256(model_from_checkpoint(load_checkpoint(tmp_path / r / "checkpoint.pt"), tmp_path / r))
            for r in ("bag_run", "asl_run")]
    assert shas[0] == shas[1]


def _cfg_of(bags):
    from ldyno.data.rosbag import BagConfig
    return BagConfig(calib=str(bags["calib"][0]), imu_calib=str(bags["calib"][1]))
