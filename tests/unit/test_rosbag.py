"""ROS bags (``--dataset rosbag``): bags written with rosbags' own writers from small EuRoC folders read back
to the same frames, IMU and calibration; Kalibr files; every bad input is one ``error:`` line with exit 2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ldyno.cli import main
from ldyno.data import open_sequence
from ldyno.data.rosbag import BagConfig, read_kalibr_camchain, read_kalibr_imu, write_bag, write_kalibr
from ldyno.errors import InputError


def _bag_name(storage: str) -> str:
    return "seq.bag" if storage == "ros1" else f"seq_{storage}"


@pytest.fixture
def folder(tiny_euroc) -> Path:
    return tiny_euroc(n_frames=6, width=40, height=30)


@pytest.fixture
def asl(folder):
    return open_sequence("euroc", folder)


@pytest.fixture
def calib(asl, tmp_path):
    return write_kalibr(tmp_path / "kalibr", asl)


def _open(bag: Path, calib, **kw):
    return open_sequence("rosbag", bag, BagConfig(calib=str(calib[0]), imu_calib=str(calib[1]), **kw))


@pytest.mark.parametrize("storage,encoding", [("ros1", "mono8"), ("ros1", "bgr8"), ("sqlite3", "rgb8"),
                                              ("sqlite3", "mono8"), ("mcap", "png"), ("mcap", "bgra8")])
def test_bag_reads_back_the_folder(asl, calib, tmp_path, storage, encoding):
    bag = write_bag(asl, tmp_path / _bag_name(storage), storage=storage, encoding=encoding,
                    receipt_delay_ns=3_000_000, imu_margin_s=10.0)
    seq = _open(bag, calib)
    assert seq.dataset == "rosbag" and seq.cam_imu_offset_ns == 0
    assert np.array_equal(seq.images.t_ns, asl.images.t_ns)      # header stamps, not the 3 ms later receipt
    for i in (0, 3, 4, 5, 1, 2):                                   # forward, then behind the cursor
        assert np.array_equal(seq.images.load(i), asl.images.load(i)), i
    assert np.array_equal(seq.imu.t_ns, asl.imu.t_ns)
    assert np.array_equal(seq.imu.gyro_rad_s, asl.imu.gyro_rad_s)
    assert np.array_equal(seq.imu.accel_m_s2, asl.imu.accel_m_s2)
    assert seq.imu.noise == asl.imu.noise and seq.imu.rate_hz == asl.imu.rate_hz
    c, a = seq.camera, asl.camera
    assert (c.width, c.height, c.distortion_model) == (a.width, a.height, a.distortion_model)
    assert np.array_equal(c.K, a.K) and np.array_equal(c.distortion, a.distortion)
    np.testing.assert_allclose(c.T_body_cam, a.T_body_cam, atol=1e-15)
    assert c.rate_hz == pytest.approx(20.0, rel=1e-6)
    with seq.images.prefetch(range(6)) as pf:                    # the pipeline's loader
        assert all(np.array_equal(pf.load(i), asl.images.load(i)) for i in range(6))


def test_the_db3_file_of_a_ros2_folder_opens_the_folder(asl, calib, tmp_path):
    bag = write_bag(asl, tmp_path / "r2", storage="sqlite3")
    seq = _open(bag / "r2.db3", calib)
    assert seq.path == bag and len(seq.images) == 6


def test_frames_are_read_one_message_at_a_time(asl, calib, tmp_path, monkeypatch):
    """Lazy: opening reads no pixels into the sequence; a forward loop reads each image message once."""
    bag = write_bag(asl, tmp_path / "seq.bag")
    seq = _open(bag, calib)
    reads = []
    frames = seq.images.frames
    original = frames._raw
    monkeypatch.setattr(frames, "_raw", lambda k: reads.append(k) or original(k))
    for i in range(6):
        seq.images.load(i)
    assert reads == list(range(6))


def test_kalibr_files_hand_written(asl, tmp_path):
    """Kalibr's own layout (nested T_cam_imu rows, imu0 section) maps onto the project's frames and units."""
    T_body_cam = asl.camera.T_body_cam
    T_cam_imu = np.linalg.inv(T_body_cam)
    rows = "\n".join(f"  - [{', '.join(f'{v:.17g}' for v in r)}]" for r in T_cam_imu)
    cam = tmp_path / "camchain-imucam.yaml"
    cam.write_text(f"cam0:\n  T_cam_imu:\n{rows}\n  cam_overlaps: []\n  camera_model: pinhole\n"
                   "  distortion_coeffs: [0.01, -0.02, 0.003, -0.004]\n  distortion_model: equidistant\n"
                   "  intrinsics: [30.0, 31.0, 20.0, 15.0]\n  resolution: [40, 30]\n"
                   "  rostopic: /cam0/image_raw\n  timeshift_cam_imu: -0.0021\n")
    imu = tmp_path / "imu.yaml"
    imu.write_text("imu0:\n  accelerometer_noise_density: 0.002\n  accelerometer_random_walk: 0.003\n"
                   "  gyroscope_noise_density: 1.6968e-04\n  gyroscope_random_walk: 1.9393e-05\n"
                   "  rostopic: /imu0\n  update_rate: 200.0\n")
    k = read_kalibr_camchain(cam)
    np.testing.assert_allclose(k.T_body_cam, T_body_cam, atol=1e-15)
    assert k.distortion_model == "equidistant" and k.cam_imu_offset_ns == -2_100_000
    assert np.array_equal(k.K, [[30, 0, 20], [0, 31, 15], [0, 0, 1]]) and (k.width, k.height) == (40, 30)
    noise, rate, topic = read_kalibr_imu(imu)
    assert (noise.gyro_noise_density, noise.accel_random_walk, rate, topic) == (1.6968e-04, 0.003, 200.0, "/imu0")
    bag = write_bag(asl, tmp_path / "seq.bag")
    seq = _open(bag, (cam, imu))
    assert seq.cam_imu_offset_ns == -2_100_000 and seq.camera.distortion_model == "equidistant"
    assert np.array_equal(seq.images.t_ns, asl.images.t_ns)       # the offset is recorded, not applied


def test_ground_truth_euroc_csv_and_tum(asl, folder, calib, tmp_path):
    from ldyno.evaluation.trajectories import write_tum
    bag = write_bag(asl, tmp_path / "seq.bag")
    csv = folder / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    gt = _open(bag, calib, groundtruth=str(csv)).groundtruth
    assert np.array_equal(gt.t_ns, asl.groundtruth.t_ns) and np.array_equal(gt.velocity_m_s, asl.groundtruth.velocity_m_s)
    tum = write_tum(tmp_path / "gt.tum", asl.groundtruth.t_ns, asl.groundtruth.poses())
    gt2 = _open(bag, calib, groundtruth=str(tum)).groundtruth
    assert np.array_equal(gt2.t_ns, asl.groundtruth.t_ns) and np.isnan(gt2.velocity_m_s).all()
    np.testing.assert_allclose(gt2.positions_xyz, asl.groundtruth.positions_xyz, atol=1e-9)
    assert _open(bag, calib).groundtruth is None


def test_write_bag_refuses_an_existing_path(asl, tmp_path):
    (tmp_path / "bags").mkdir()
    bag = write_bag(asl, tmp_path / "bags" / "seq.bag")
    with pytest.raises(InputError, match="already exists"):
        write_bag(asl, bag)
    assert write_bag(asl, bag, force=True, max_frames=2) == bag
    assert [p.name for p in (tmp_path / "bags").iterdir()] == ["seq.bag"]   # no temporary left behind


# ------------------------------------------------------------------------------------------ bad input

def _cli(capsys, *argv):
    rc = main([*map(str, argv)])
    return rc, capsys.readouterr().err


def _info(capsys, bag, calib, *extra):
    return _cli(capsys, "info", "--dataset", "rosbag", "--path", bag, "--calib", calib[0], "--imu-calib", calib[1],
                *extra)


def test_missing_topic_names_the_topics_the_bag_has(asl, calib, tmp_path, capsys):
    bag = write_bag(asl, tmp_path / "seq.bag", image_topic="/camera/left", imu_topic="/imu")
    rc, err = _info(capsys, bag, calib, "--image-topic", "/camera/left")
    assert rc == 2 and err.count("\n") == 1
    assert err == (f"error: {bag}: no topic '/imu0' (--imu-topic); the bag has: /camera/left "
                   f"[sensor_msgs/msg/Image, 6], /imu [sensor_msgs/msg/Imu, {len(asl.imu)}]\n")
    rc, err = _info(capsys, bag, calib, "--imu-topic", "/imu")       # camchain's rostopic is /cam0/image_raw
    assert rc == 2 and "no topic '/cam0/image_raw' (--image-topic)" in err
    rc, err = _info(capsys, bag, calib, "--image-topic", "/imu", "--imu-topic", "/imu")
    assert rc == 2 and err.startswith(f"error: {bag}: topic '/imu' is sensor_msgs/msg/Imu, expected "
                                      "sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage")
    assert _info(capsys, bag, calib, "--image-topic", "/camera/left", "--imu-topic", "/imu")[0] == 0


def test_unknown_encoding_is_an_error(asl, calib, tmp_path, capsys):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    bag = tmp_path / "mono16.bag"

    def header(t):
        return T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=int(t) // 10**9,
                                        nanosec=int(t) % 10**9), frame_id="cam0")
    vec, z9 = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=9.81), np.zeros(9)
    with Writer(bag) as w:
        c = w.add_connection("/cam0/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        c_imu = w.add_connection("/imu0", "sensor_msgs/msg/Imu", typestore=ts)
        for t in asl.imu.t_ns:
            msg = T["sensor_msgs/msg/Imu"](header=header(t), orientation=T["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=z9, angular_velocity=vec,
                angular_velocity_covariance=z9, linear_acceleration=vec, linear_acceleration_covariance=z9)
            w.write(c_imu, int(t), ts.serialize_ros1(msg, "sensor_msgs/msg/Imu"))
        for t in asl.images.t_ns[:2]:
            msg = T["sensor_msgs/msg/Image"](header=header(t), height=30, width=40, encoding="mono16",
                                             is_bigendian=0, step=80, data=np.zeros(2400, np.uint8))
            w.write(c, int(t), ts.serialize_ros1(msg, "sensor_msgs/msg/Image"))
    rc, err = _info(capsys, bag, calib)
    t0 = asl.images.t_ns[0]
    assert rc == 2 and err == (f"error: {bag}: /cam0/image_raw frame at t={t0}: unknown image encoding 'mono16' "
                               "(supported: mono8, 8UC1, bgr8, rgb8, bgra8, rgba8)\n")


@pytest.mark.parametrize("encoding", ["mono8", "png"])
def test_calibration_not_matching_the_image_size(asl, calib, tmp_path, capsys, encoding):
    bag = write_bag(asl, tmp_path / "seq.bag", encoding=encoding)
    bad = tmp_path / "camchain-640.yaml"
    bad.write_text(calib[0].read_text().replace("resolution: [40, 30]", "resolution: [640, 480]"))
    rc, err = _info(capsys, bag, (bad, calib[1]))
    assert rc == 2 and err == (f"error: {bag}: /cam0/image_raw frame at t={asl.images.t_ns[0]} is 40x30 but the "
                               f"calibration {bad} says 640x480 (resolution)\n")


def test_imu_slower_than_the_camera(tiny_euroc, tmp_path, capsys):
    slow = open_sequence("euroc", tiny_euroc("slow", n_frames=8, imu_rate_hz=10.0))
    calib = write_kalibr(tmp_path / "k", slow)
    bag = write_bag(slow, tmp_path / "slow.bag")
    rc, err = _info(capsys, bag, calib)
    assert rc == 2 and err == (f"error: {bag}: IMU topic /imu0 runs at 10 Hz, slower than the camera topic "
                               "/cam0/image_raw at 20 Hz (VIO needs several IMU samples per frame)\n")


def test_other_bag_refusals(asl, calib, tmp_path, capsys):
    bag = write_bag(asl, tmp_path / "seq.bag")
    rc, err = _cli(capsys, "info", "--dataset", "rosbag", "--path", bag, "--imu-calib", calib[1])
    assert rc == 2 and err == (f"error: {bag}: --dataset rosbag needs --calib camchain-imucam.yaml and "
                               "--imu-calib imu.yaml\n")
    rc, err = _cli(capsys, "info", "--dataset", "euroc", "--path", tmp_path, "--calib", calib[0])
    assert rc == 2 and err == "error: --calib only with --dataset rosbag (not euroc)\n"
    rc, err = _cli(capsys, "run", "--dataset", "rosbag", "--calib", calib[0], "--imu-calib", calib[1],
                   "--out", tmp_path / "out")
    assert rc == 2 and err == "error: --dataset rosbag needs --path BAG (a ROS1 .bag file or a ROS2 bag folder)\n"
    rc, err = _info(capsys, tmp_path / "nope.bag", calib)
    assert rc == 2 and err == f"error: {tmp_path / 'nope.bag'}: bag does not exist\n"
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    rc, err = _info(capsys, junk, calib)
    assert rc == 2 and err.startswith(f"error: {junk}: cannot read bag (") and err.count("\n") == 1
    cut = tmp_path / "cut.bag"                                      # truncated: its index is gone
    cut.write_bytes(bag.read_bytes()[: bag.stat().st_size // 2])
    rc, err = _info(capsys, cut, calib)
    assert rc == 2 and err.startswith(f"error: {cut}: cannot read bag (") and err.count("\n") == 1
    cam_only = tmp_path / "camchain.yaml"
    cam_only.write_text("\n".join(ln for ln in calib[0].read_text().splitlines() if "T_cam_imu" not in ln
                                  and not ln.startswith("  - [")) + "\n")
    rc, err = _info(capsys, bag, (cam_only, calib[1]))
    assert rc == 2 and err.startswith(f"error: {cam_only}: cam0: missing 'T_cam_imu'")
    no_rate = tmp_path / "imu-no-rate.yaml"
    no_rate.write_text("".join(ln + "\n" for ln in calib[1].read_text().splitlines() if "update_rate" not in ln))
    rc, err = _info(capsys, bag, (calib[0], no_rate))
    assert rc == 2 and err == f"error: {no_rate}: missing 'update_rate'\n"


def test_repeated_header_stamps_are_an_error(asl, calib, tmp_path, capsys):
    import dataclasses
    t = asl.images.t_ns.copy()
    t[3] = t[2]
    dup = dataclasses.replace(asl, images=dataclasses.replace(asl.images, t_ns=t))
    bag = write_bag(dup, tmp_path / "dup.bag")
    rc, err = _info(capsys, bag, calib)
    assert rc == 2 and err == f"error: {bag}: /cam0/image_raw: header stamp {t[2]} appears twice (1 repeated stamp(s))\n"
