"""ROS bags with Kalibr calibration: reader (:func:`read_rosbag`) and writer (:func:`write_bag`, :func:`write_kalibr`).

Bags are read with the pure-Python ``rosbags`` package (no ROS install): a ROS1 ``.bag`` file, or a ROS2
bag folder (``metadata.yaml`` + sqlite3 ``.db3`` or ``.mcap``). Messages: ``sensor_msgs/Image`` (``mono8``/
``8UC1``; ``bgr8``, ``rgb8``, ``bgra8``, ``rgba8`` converted to grey), ``sensor_msgs/CompressedImage`` (any
format OpenCV decodes) and ``sensor_msgs/Imu``. Every time is the message's header stamp, never the bag's
receipt time.

Streaming: opening a bag reads it once, message by message, keeping the IMU samples and, per image, its
header stamp and its position in the bag; pixels are decoded on :meth:`BagImageStream.load`, which reads
that one message (a forward cursor over the image topic, so a frame-by-frame loop reads the bag once more).
Memory therefore stays at the IMU arrays plus a few frames (and one ROS1 chunk), whatever the bag's size.

Calibration in Kalibr's own files:

- ``camchain-imucam.yaml``, section ``cam0``: ``T_cam_imu`` (4×4; the project's ``T_body_cam`` is its
  inverse, body = IMU), ``camera_model`` (pinhole), ``intrinsics`` [fu, fv, pu, pv], ``distortion_model``
  (radtan | equidistant | none), ``distortion_coeffs``, ``resolution`` [w, h], ``timeshift_cam_imu`` (s,
  optional, Kalibr's convention ``t_imu = t_cam + timeshift_cam_imu``: stored as
  :attr:`Sequence.cam_imu_offset_ns`, not applied to any timestamp here) and ``rostopic`` (optional: the
  default image topic).
- ``imu.yaml`` (flat, as Kalibr takes it, or under ``imu0:`` as Kalibr writes it):
  ``accelerometer_noise_density``, ``accelerometer_random_walk``, ``gyroscope_noise_density``,
  ``gyroscope_random_walk``, ``update_rate`` (Hz) and ``rostopic`` (optional: the default IMU topic).

Topics: ``--image-topic``/``--imu-topic``, else the calibration's ``rostopic``, else EuRoC's
``/cam0/image_raw`` and ``/imu0``. Ground truth (optional, ``--groundtruth``): an EuRoC
``state_groundtruth_estimate0/data.csv`` (17 columns with velocity and biases, or 8 with the pose only)
or a TUM file.

Bad input raises :class:`~ldyno.errors.InputError` naming the file: a missing topic (the message lists
the bag's topics), a topic of the wrong type, an unknown encoding, images whose size is not the
calibration's ``resolution``, an IMU slower than the camera, repeated header stamps, IMU gaps.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import tempfile
import threading
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Optional

import cv2
import numpy as np
import yaml

from ldyno.data.euroc import (_matrix, _number, camera_intrinsics, check_imu_gaps, check_rigid,
                              read_text)
from ldyno.data.sequence import (CameraModel, GroundTruth, ImageStream, ImuData, ImuNoise, Sequence,
                                 _imdecode_quiet)
from ldyno.errors import InputError

DEFAULT_IMAGE_TOPIC = "/cam0/image_raw"   # EuRoC's bag topics
DEFAULT_IMU_TOPIC = "/imu0"
IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
IMU_TYPE = "sensor_msgs/msg/Imu"
GREY_ENCODINGS = {  # sensor_msgs/Image encoding → (channels, cv2 conversion to grey or None)
    "mono8": (1, None), "8UC1": (1, None),
    "bgr8": (3, cv2.COLOR_BGR2GRAY), "rgb8": (3, cv2.COLOR_RGB2GRAY),
    "bgra8": (4, cv2.COLOR_BGRA2GRAY), "rgba8": (4, cv2.COLOR_RGBA2GRAY),
}
STORAGES = ("ros1", "sqlite3", "mcap")   # what write_bag writes: a ROS1 .bag, or a ROS2 folder of either storage


# ------------------------------------------------------------------------------------------ config

@dataclass(frozen=True)
class BagConfig:
    """Where a ROS bag's calibration and streams are (``--dataset rosbag``); every field None otherwise."""

    calib: Optional[str] = None        # Kalibr camchain-imucam.yaml (cam0: T_cam_imu, intrinsics, distortion…)
    imu_calib: Optional[str] = None    # Kalibr imu.yaml (noise densities, random walks, update_rate)
    image_topic: Optional[str] = None  # Image/CompressedImage topic; None: camchain's rostopic, else /cam0/image_raw
    imu_topic: Optional[str] = None    # Imu topic; None: imu.yaml's rostopic, else /imu0
    groundtruth: Optional[str] = None  # optional ground-truth file: EuRoC data.csv or TUM

    def given(self) -> list[str]:
        """Flag names of the fields that are set (``--calib``, …)."""
        return ["--" + f.name.replace("_", "-") for f in fields(self) if getattr(self, f.name) is not None]


def add_bag_arguments(p: argparse.ArgumentParser) -> None:
    """The ``--dataset rosbag`` flags, shared by run, train, info, proxies and bench."""
    g = p.add_argument_group("ROS bags (--dataset rosbag; --path is the .bag file or the ROS2 bag folder)")
    g.add_argument("--calib", default=None, help="Kalibr camchain-imucam.yaml (cam0)")
    g.add_argument("--imu-calib", default=None, help="Kalibr imu.yaml (noise densities, update_rate)")
    g.add_argument("--image-topic", default=None,
                   help=f"sensor_msgs/Image or CompressedImage topic (default: the camchain's rostopic, "
                        f"else {DEFAULT_IMAGE_TOPIC})")
    g.add_argument("--imu-topic", default=None,
                   help=f"sensor_msgs/Imu topic (default: imu.yaml's rostopic, else {DEFAULT_IMU_TOPIC})")
    g.add_argument("--groundtruth", default=None,
                   help="ground truth for scoring: EuRoC state_groundtruth_estimate0/data.csv or a TUM file")


def bag_config_from_args(args: argparse.Namespace) -> BagConfig:
    return BagConfig(**{f.name: getattr(args, f.name, None) for f in fields(BagConfig)})


# ------------------------------------------------------------------------------------- calibration

@dataclass(frozen=True)
class KalibrCamera:
    """cam0 of a Kalibr camchain: the camera model but its rate (a bag's images give that)."""

    width: int                  # resolution, pixels
    height: int
    K: np.ndarray               # 3×3 intrinsics
    distortion_model: str       # radtan | equidistant | none
    distortion: np.ndarray      # (4,) coefficients
    T_body_cam: np.ndarray      # inv(T_cam_imu): camera in the body (= IMU) frame
    cam_imu_offset_ns: int      # timeshift_cam_imu in ns: t_imu = t_cam + offset
    rostopic: Optional[str]     # the camchain's topic, if it names one


def _read_yaml(path: Path) -> dict:
    try:
        data = yaml.safe_load(read_text(path))
    except yaml.YAMLError as exc:
        raise InputError(f"malformed YAML ({str(exc).splitlines()[0]})", path) from None
    if not isinstance(data, dict):
        raise InputError("malformed YAML (top level is not a mapping)", path)
    return data


def read_kalibr_camchain(path: str | Path) -> KalibrCamera:
    """``camchain-imucam.yaml`` → :class:`KalibrCamera` of ``cam0``."""
    path = Path(path)
    doc = _read_yaml(path)
    cam = doc.get("cam0")
    if not isinstance(cam, dict):
        raise InputError("no 'cam0' section (expected Kalibr's camchain-imucam.yaml)", path)
    width, height, K, dist_model, dist = camera_intrinsics(cam, path, where="cam0: ", coeffs_key="distortion_coeffs",
                                                           model_names="radtan, equidistant or none")
    if "T_cam_imu" not in cam:
        raise InputError("cam0: missing 'T_cam_imu' (a camchain-imucam.yaml from kalibr_calibrate_imu_camera "
                         "has it; a camera-only camchain.yaml does not)", path)
    T_cam_imu = check_rigid(_matrix(cam, "T_cam_imu", path), "T_cam_imu", path)
    shift = cam.get("timeshift_cam_imu", 0.0)
    if isinstance(shift, bool) or not isinstance(shift, (int, float)) or not math.isfinite(shift):
        raise InputError(f"cam0: 'timeshift_cam_imu' is not a number of seconds: {shift!r}", path)
    topic = cam.get("rostopic")
    return KalibrCamera(width=width, height=height, K=K, distortion_model=dist_model, distortion=dist, T_body_cam=np.linalg.inv(T_cam_imu),
                        cam_imu_offset_ns=int(round(float(shift) * 1e9)),
                        rostopic=str(topic) if topic else None)


def read_kalibr_imu(path: str | Path) -> tuple[ImuNoise, float, Optional[str]]:
    """Kalibr ``imu.yaml`` (flat, or under ``imu0:``) → (noise, ``update_rate`` Hz, ``rostopic`` or None)."""
    path = Path(path)
    doc = _read_yaml(path)
    data = doc["imu0"] if isinstance(doc.get("imu0"), dict) else doc
    noise = ImuNoise(
        gyro_noise_density=_number(data, "gyroscope_noise_density", path),
        gyro_random_walk=_number(data, "gyroscope_random_walk", path),
        accel_noise_density=_number(data, "accelerometer_noise_density", path),
        accel_random_walk=_number(data, "accelerometer_random_walk", path),
    )
    topic = data.get("rostopic")
    return noise, _number(data, "update_rate", path, positive=True), str(topic) if topic else None


# ---------------------------------------------------------------------------------------- the bag

def _bag_path(path: str | Path) -> Path:
    """The path ``rosbags`` opens: a ``.bag`` file, or a ROS2 folder (its ``.db3``/``.mcap`` file works too)."""
    path = Path(path)
    if not path.exists():
        raise InputError("bag does not exist", path)
    if path.is_file() and path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        return path.parent
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise InputError("not a ROS2 bag folder (no metadata.yaml); a ROS1 bag is a .bag file", path)
        return path
    if path.suffix != ".bag":
        raise InputError("not a ROS bag: expected a ROS1 .bag file or a ROS2 bag folder with metadata.yaml", path)
    return path


def _bag_errors() -> tuple[type[BaseException], ...]:
    """What ``rosbags`` raises on a broken or truncated bag (and the OS on an unreadable one)."""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    return AnyReaderError, Reader1Error, Reader2Error, OSError, ValueError, KeyError, EOFError


def _open_reader(path: Path):
    """An opened ``rosbags`` AnyReader; its errors become InputError."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except _bag_errors() as exc:
        raise InputError(f"cannot read bag ({exc})", path) from None
    return reader


def _topics_text(topics: dict) -> str:
    return ", ".join(f"{name} [{info.msgtype}, {info.msgcount}]" for name, info in sorted(topics.items())) or "none"


def _topic(reader, topic: str, types: tuple[str, ...], path: Path, flag: str) -> list:
    topics = reader.topics
    if topic not in topics:
        raise InputError(f"no topic '{topic}' ({flag}); the bag has: {_topics_text(topics)}", path)
    info = topics[topic]
    if info.msgtype not in types:
        raise InputError(f"topic '{topic}' is {info.msgtype}, expected {' or '.join(types)} ({flag})", path)
    if info.msgcount == 0:
        raise InputError(f"topic '{topic}' has no messages", path)
    return list(info.connections)


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _grey(msg, msgtype: str, what: str, path: Path) -> np.ndarray:
    """The uint8 H×W grey image of an Image/CompressedImage message (InputError naming ``what`` otherwise)."""
    if msgtype == COMPRESSED_TYPE:
        img = _imdecode_quiet(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_UNCHANGED) if len(msg.data) else None
        if img is None:
            raise InputError(f"{what}: compressed image ({msg.format!r}) fails to decode", path)
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
        if img.dtype != np.uint8:
            raise InputError(f"{what}: compressed image decodes to {img.dtype}, expected 8-bit", path)
        return img
    channels, code = _encoding(msg.encoding, what, path)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < w * channels or len(data) < h * step:
        raise InputError(f"{what}: {len(data)} bytes do not hold {w}x{h} {msg.encoding} (step {step})", path)
    rows = data[:h * step].reshape(h, step)[:, :w * channels]
    if code is None:
        return np.ascontiguousarray(rows)
    return cv2.cvtColor(np.ascontiguousarray(rows).reshape(h, w, channels), code)


def _encoding(encoding: str, what: str, path: Path) -> tuple[int, Optional[int]]:
    if encoding not in GREY_ENCODINGS:
        raise InputError(f"{what}: unknown image encoding '{encoding}' (supported: {', '.join(GREY_ENCODINGS)})",
                         path)
    return GREY_ENCODINGS[encoding]


class BagFrames:
    """Reads single image messages of one topic by their ordinal in the bag (0 = first message of the topic).

    A forward cursor over the topic serves increasing ordinals without re-reading; an ordinal behind the
    cursor (or far ahead) restarts it at that message's receipt time. The reader opens on first use; one
    lock serialises reads (the frame prefetcher's thread and the caller). Pickling drops the open reader.
    """

    SKIP_MAX = 16   # read ahead at most this many messages to reach an ordinal; further: restart at its time

    def __init__(self, path: Path, topic: str, bag_t_ns: np.ndarray, width: int, height: int):
        self.path, self.topic, self.width, self.height = path, topic, width, height
        self.bag_t_ns = np.asarray(bag_t_ns, dtype=np.int64)   # receipt time per ordinal (non-decreasing)
        self._lock = threading.Lock()
        self._reader = self._types = self._cursor = None
        self._next = 0                                          # ordinal the cursor yields next

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.update(_lock=None, _reader=None, _types=None, _cursor=None, _next=0)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def _raw(self, ordinal: int):
        if self._reader is None:
            self._reader = _open_reader(self.path)
            self._conns = self._reader.topics[self.topic].connections
        if self._cursor is None or ordinal < self._next or ordinal - self._next > self.SKIP_MAX:
            start = int(self.bag_t_ns[ordinal])
            self._cursor = self._reader.messages(self._conns, start=start)
            self._next = int(np.searchsorted(self.bag_t_ns, start, side="left"))
        try:
            while True:
                conn, _, raw = next(self._cursor)
                self._next += 1
                if self._next - 1 == ordinal:
                    return self._reader.deserialize(raw, conn.msgtype), conn.msgtype
        except StopIteration:
            self._cursor = None
            raise InputError(f"{self.topic}: image message {ordinal} is missing (bag changed since it was opened?)",
                             self.path) from None

    def image(self, ordinal: int, t_ns: int) -> np.ndarray:
        """uint8 H×W grey image of message ``ordinal`` (header stamp ``t_ns``, for messages)."""
        what = f"{self.topic} frame at t={int(t_ns)}"
        with self._lock:
            try:
                msg, msgtype = self._raw(int(ordinal))
            except _bag_errors() as exc:
                self._cursor = None
                raise InputError(f"{what}: cannot read the message ({exc})", self.path) from None
        img = _grey(msg, msgtype, what, self.path)
        if img.shape != (self.height, self.width):
            raise InputError(f"{what} is {img.shape[1]}x{img.shape[0]}, expected {self.width}x{self.height}",
                             self.path)
        return img

    def close(self) -> None:
        with self._lock:
            if self._reader is not None:
                self._reader.close()
            self._reader = self._cursor = None


@dataclass(frozen=True)
class BagImageStream(ImageStream):
    """cam0 frames of a bag: header stamps in ``t_ns`` (sorted), pixels read by :meth:`load` from the bag
    (``paths`` is empty: there are no files). No depth or dynamic-mask extras."""

    frames: Optional[BagFrames] = None        # the image topic's reader
    ordinals: Optional[np.ndarray] = None     # (N,) frame i is message ordinals[i] of the topic

    def load(self, i: int) -> np.ndarray:
        return self.frames.image(int(self.ordinals[i]), int(self.t_ns[i]))


def _strictly_increasing(t_ns: np.ndarray, what: str, path: Path) -> None:
    d = np.diff(t_ns)
    bad = np.flatnonzero(d <= 0)
    if len(bad):
        i = int(bad[0])
        raise InputError(f"{what}: header stamp {int(t_ns[i])} appears twice ({len(bad)} repeated stamp(s))", path)


def _rate_hz(t_ns: np.ndarray) -> float:
    return float(1e9 / np.median(np.diff(t_ns))) if len(t_ns) > 1 else 0.0


def read_rosbag(path: str | Path, bag: BagConfig) -> Sequence:
    """Read a ROS1/ROS2 bag with Kalibr calibration into a :class:`Sequence` (images lazy)."""
    raw_path = Path(path)
    if bag.calib is None or bag.imu_calib is None:
        raise InputError("--dataset rosbag needs --calib camchain-imucam.yaml and --imu-calib imu.yaml", raw_path)
    cam = read_kalibr_camchain(bag.calib)
    noise, imu_rate_hz, imu_rostopic = read_kalibr_imu(bag.imu_calib)
    path = _bag_path(raw_path)
    image_topic = bag.image_topic or cam.rostopic or DEFAULT_IMAGE_TOPIC
    imu_topic = bag.imu_topic or imu_rostopic or DEFAULT_IMU_TOPIC
    gt = read_groundtruth(bag.groundtruth) if bag.groundtruth else None

    reader = _open_reader(path)
    try:
        img_conns = _topic(reader, image_topic, (IMAGE_TYPE, COMPRESSED_TYPE), path, "--image-topic")
        imu_conns = _topic(reader, imu_topic, (IMU_TYPE,), path, "--imu-topic")
        img_stamp, img_bag_t, imu_stamp, imu_vals = [], [], [], []
        compressed_checked = False
        for conn, t_bag, raw in reader.messages(img_conns + imu_conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = _stamp_ns(msg)
            if conn.topic == imu_topic:
                w, a = msg.angular_velocity, msg.linear_acceleration
                imu_stamp.append(stamp)
                imu_vals.append((w.x, w.y, w.z, a.x, a.y, a.z))
                continue
            what = f"{image_topic} frame at t={stamp}"
            if conn.msgtype == IMAGE_TYPE:       # size and encoding from the message header, no decoding
                _encoding(msg.encoding, what, path)
                size = (int(msg.width), int(msg.height))
            elif not compressed_checked:          # compressed: decode the first to learn the size
                size = _grey(msg, conn.msgtype, what, path).shape[::-1]
                compressed_checked = True
            else:
                size = (cam.width, cam.height)
            if size != (cam.width, cam.height):
                raise InputError(f"{what} is {size[0]}x{size[1]} but the calibration {bag.calib} says "
                                 f"{cam.width}x{cam.height} (resolution)", path)
            img_stamp.append(stamp)
            img_bag_t.append(t_bag)
    except _bag_errors() as exc:
        raise InputError(f"cannot read bag ({exc})", path) from None
    finally:
        reader.close()

    t_img = np.asarray(img_stamp, dtype=np.int64)
    order = np.argsort(t_img, kind="stable")
    t_img = t_img[order]
    _strictly_increasing(t_img, image_topic, path)
    t_imu = np.asarray(imu_stamp, dtype=np.int64)
    iorder = np.argsort(t_imu, kind="stable")
    t_imu = t_imu[iorder]
    _strictly_increasing(t_imu, imu_topic, path)
    vals = np.asarray(imu_vals, dtype=np.float64).reshape(-1, 6)[iorder]
    if len(t_imu) < 2:
        raise InputError(f"{imu_topic}: {len(t_imu)} IMU message(s), need at least 2", path)
    cam_rate, imu_rate = _rate_hz(t_img), _rate_hz(t_imu)
    if imu_rate < cam_rate:
        raise InputError(f"IMU topic {imu_topic} runs at {imu_rate:.3g} Hz, slower than the camera topic "
                         f"{image_topic} at {cam_rate:.3g} Hz (VIO needs several IMU samples per frame)", path)
    check_imu_gaps(t_imu, imu_rate_hz, path)

    camera = CameraModel(width=cam.width, height=cam.height, K=cam.K, distortion_model=cam.distortion_model,
                         distortion=cam.distortion, T_body_cam=cam.T_body_cam, rate_hz=cam_rate)
    frames = BagFrames(path, image_topic, np.asarray(img_bag_t, dtype=np.int64), cam.width, cam.height)
    images = BagImageStream(t_ns=t_img, paths=(), width=cam.width, height=cam.height, frames=frames,
                            ordinals=order.astype(np.int64))
    imu = ImuData(t_ns=t_imu, gyro_rad_s=vals[:, 0:3].copy(), accel_m_s2=vals[:, 3:6].copy(), noise=noise,
                  rate_hz=imu_rate_hz, T_body_imu=np.eye(4))
    name = path.stem if path.is_file() else path.resolve().name
    return Sequence(name=name, dataset="rosbag", path=path, imu=imu, camera=camera, images=images,
                    groundtruth=gt, cam_imu_offset_ns=cam.cam_imu_offset_ns)


def read_groundtruth(path: str | Path) -> GroundTruth:
    """EuRoC ``data.csv`` (17 columns: pose, velocity, biases; or 8: pose only) or TUM → GroundTruth
    (NaN where the file has no velocity or biases)."""
    from ldyno.data.euroc import _read_groundtruth_csv
    from ldyno.evaluation.trajectories import read_trajectory   # the project's trajectory file readers
    path = Path(path)
    if not path.is_file():
        raise InputError("ground-truth file does not exist", path)
    if path.suffix.lower() == ".csv":
        first = next((ln for ln in read_text(path).splitlines() if ln.strip() and not ln.startswith("#")), "")
        if len(first.split(",")) == 17:
            return _read_groundtruth_csv(path)
        traj = read_trajectory(path, "euroc")
    else:
        traj = read_trajectory(path, "tum")
    from ldyno.data.sequence import matrix_to_quat_wxyz
    T = traj.T_world_body
    nan = np.full((len(T), 3), np.nan)
    return GroundTruth(t_ns=traj.t_ns, positions_xyz=T[:, :3, 3].copy(), quat_wxyz=matrix_to_quat_wxyz(T[:, :3, :3]),
                       velocity_m_s=nan, gyro_bias=nan.copy(), accel_bias=nan.copy())


def topic_table(path: str | Path) -> list[dict[str, Any]]:
    """Every topic of the bag: type, message count and receipt rate (median interval), one pass, no decoding."""
    path = _bag_path(path)
    reader = _open_reader(path)
    try:
        topics = reader.topics
        times: dict[str, list[int]] = {name: [] for name in topics}
        for conn, t_bag, _ in reader.messages():
            times[conn.topic].append(t_bag)
    except _bag_errors() as exc:
        raise InputError(f"cannot read bag ({exc})", path) from None
    finally:
        reader.close()
    rows = []
    for name in sorted(topics):
        t = np.sort(np.asarray(times[name], dtype=np.int64))
        rows.append({"topic": name, "type": topics[name].msgtype, "count": len(t),
                     "rate_hz": round(_rate_hz(t), 3) if len(t) > 1 else None,
                     "duration_s": float((t[-1] - t[0]) / 1e9) if len(t) else 0.0})
    return rows


# ------------------------------------------------------------------------------------------- writer

def write_kalibr(folder: str | Path, seq: Sequence, *, image_topic: str = DEFAULT_IMAGE_TOPIC,
                 imu_topic: str = DEFAULT_IMU_TOPIC) -> tuple[Path, Path]:
    """Write ``seq``'s cam0 and IMU calibration as Kalibr's ``camchain-imucam.yaml`` and ``imu.yaml`` in
    ``folder``; returns both paths. Needs ``T_body_imu`` = identity (Kalibr's body is the IMU)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    c = seq.camera
    if c is None:
        raise InputError("sequence has no cam0 to calibrate", seq.path)
    if not np.allclose(seq.imu.T_body_imu, np.eye(4)):
        raise InputError("T_body_imu is not identity; Kalibr's files need body = IMU", seq.path)
    T_cam_imu = np.linalg.inv(c.T_body_cam)
    camchain = {"cam0": {
        "T_cam_imu": [[float(v) for v in row] for row in T_cam_imu],
        "cam_overlaps": [],
        "camera_model": "pinhole",
        "distortion_coeffs": [float(v) for v in c.distortion],
        "distortion_model": c.distortion_model,
        "intrinsics": [float(c.K[0, 0]), float(c.K[1, 1]), float(c.K[0, 2]), float(c.K[1, 2])],
        "resolution": [int(c.width), int(c.height)],
        "rostopic": image_topic,
        "timeshift_cam_imu": float(seq.cam_imu_offset_ns) / 1e9,
    }}
    n = seq.imu.noise
    imu = {"accelerometer_noise_density": n.accel_noise_density, "accelerometer_random_walk": n.accel_random_walk,
           "gyroscope_noise_density": n.gyro_noise_density, "gyroscope_random_walk": n.gyro_random_walk,
           "rostopic": imu_topic, "update_rate": float(seq.imu.rate_hz)}
    cam_path, imu_path = folder / "camchain-imucam.yaml", folder / "imu.yaml"
    cam_path.write_text(yaml.safe_dump(camchain, sort_keys=False, default_flow_style=None))
    imu_path.write_text(yaml.safe_dump(imu, sort_keys=False))
    return cam_path, imu_path


def _typestore(storage: str):
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS1_NOETIC if storage == "ros1" else Stores.ROS2_HUMBLE)


def write_bag(seq: Sequence, out: str | Path, *, storage: str = "ros1", encoding: str = "mono8",
              first_frame: int = 0, max_frames: int | None = None, imu_margin_s: float = 1.0,
              receipt_delay_ns: int = 0, image_topic: str = DEFAULT_IMAGE_TOPIC,
              imu_topic: str = DEFAULT_IMU_TOPIC, force: bool = False) -> Path:
    """Write ``seq``'s cam0 frames and IMU into a bag at ``out`` (a ``.bag`` file for ``storage='ros1'``, a
    ROS2 folder for ``'sqlite3'``/``'mcap'``) and return ``out``.

    Frames ``first_frame … first_frame + max_frames - 1``; IMU samples from ``imu_margin_s`` before the first
    to ``imu_margin_s`` after the last frame. ``encoding``: an Image encoding (``mono8``, ``bgr8``, ``rgb8``,
    …) or ``png``/``jpeg`` for CompressedImage. Header stamps are the sequence's times; receipt times add
    ``receipt_delay_ns`` (to tell the two apart). Streams frame by frame; written under a temporary name and
    renamed into place.
    """
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    if storage not in STORAGES:
        raise InputError(f"unknown bag storage '{storage}' (one of {', '.join(STORAGES)})")
    if encoding not in GREY_ENCODINGS and encoding not in ("png", "jpeg"):
        raise InputError(f"unknown encoding '{encoding}' ({', '.join(GREY_ENCODINGS)}, png or jpeg)")
    out = Path(out)
    if out.exists() and not force:
        raise InputError("already exists (use force=True to replace it)", out)
    images = seq.require_images()
    stop = len(images) if max_frames is None else min(len(images), first_frame + max_frames)
    frames = range(first_frame, stop)
    if not len(frames):
        raise InputError(f"no frames from {first_frame}", seq.path)
    lo = int(images.t_ns[first_frame]) - int(imu_margin_s * 1e9)
    hi = int(images.t_ns[stop - 1]) + int(imu_margin_s * 1e9)
    imu_idx = np.flatnonzero((seq.imu.t_ns >= lo) & (seq.imu.t_ns <= hi))

    ts = _typestore(storage)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    header_kw = {"seq": 0} if storage == "ros1" else {}

    def header(t_ns: int, frame_id: str):
        return Header(stamp=Time(sec=int(t_ns) // 1_000_000_000, nanosec=int(t_ns) % 1_000_000_000),
                      frame_id=frame_id, **header_kw)

    def image_msg(i: int):
        img = images.load(i)
        h = header(images.t_ns[i], "cam0")
        if encoding in ("png", "jpeg"):
            ok, buf = cv2.imencode("." + ("png" if encoding == "png" else "jpg"), img)
            assert ok
            return T[COMPRESSED_TYPE](header=h, format=f"mono8; {encoding} compressed mono8",
                                      data=buf.reshape(-1).astype(np.uint8)), COMPRESSED_TYPE
        channels, _ = GREY_ENCODINGS[encoding]
        pix = img if channels == 1 else np.repeat(img[:, :, None], channels, axis=2)
        return T[IMAGE_TYPE](header=h, height=img.shape[0], width=img.shape[1], encoding=encoding,
                             is_bigendian=0, step=img.shape[1] * channels,
                             data=np.ascontiguousarray(pix).reshape(-1)), IMAGE_TYPE

    Vec, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    zero9 = np.zeros(9)

    def imu_msg(j: int):
        g, a = seq.imu.gyro_rad_s[j], seq.imu.accel_m_s2[j]
        return T[IMU_TYPE](header=header(seq.imu.t_ns[j], "imu0"), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                           orientation_covariance=np.array([-1.0, *zero9[1:]]),   # -1: no orientation
                           angular_velocity=Vec(x=float(g[0]), y=float(g[1]), z=float(g[2])),
                           angular_velocity_covariance=zero9.copy(),
                           linear_acceleration=Vec(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                           linear_acceleration_covariance=zero9.copy())

    # messages in receipt-time order: the IMU samples and frames merged by time
    events = sorted([(int(seq.imu.t_ns[j]), 0, int(j)) for j in imu_idx] +
                    [(int(images.t_ns[i]), 1, int(i)) for i in frames])
    tmp_root = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    tmp = tmp_root / out.name
    try:
        writer = Writer1(tmp) if storage == "ros1" else Writer2(
            tmp, version=9, storage_plugin=StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP)
        with writer:
            img_type = COMPRESSED_TYPE if encoding in ("png", "jpeg") else IMAGE_TYPE
            c_img = writer.add_connection(image_topic, img_type, typestore=ts)
            c_imu = writer.add_connection(imu_topic, IMU_TYPE, typestore=ts)
            serialize = ts.serialize_ros1 if storage == "ros1" else ts.serialize_cdr
            for t, kind, k in events:
                msg, msgtype = image_msg(k) if kind else (imu_msg(k), IMU_TYPE)
                writer.write(c_img if kind else c_imu, t + int(receipt_delay_ns), serialize(msg, msgtype))
        if out.exists():
            shutil.rmtree(out) if out.is_dir() else out.unlink()
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
    return out
