"""Shared pytest fixtures. Append new fixtures at the end; do not rewrite others' fixtures."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``<repo>/../shared/data`` (read-only real test data); skips when absent (e.g. a user's clone)."""
    path = (REPO_ROOT / ".." / "shared" / "data").resolve()
    if not path.is_dir():
        pytest.skip(f"shared test data not found at {path} (CI has it; a plain clone does not)")
    return path


def _shared_subdir(shared_data: Path, name: str, marker: str, what: str) -> Path:
    """``shared_data / name`` if it holds ``marker``; otherwise skip, naming ``what`` is missing."""
    path = shared_data / name
    if not (path / marker).exists():
        pytest.skip(f"{what} not found at {path}")
    return path


@pytest.fixture(scope="session")
def euroc_micro(shared_data: Path) -> Path:
    """The EuRoC V1_01_easy slice (95 cam0 frames, full IMU and ground truth); skips when absent."""
    return _shared_subdir(shared_data, "euroc_V1_01_easy_micro", "mav0", "EuRoC micro slice")


@pytest.fixture(scope="session")
def kitti00(shared_data: Path) -> Path:
    """KITTI 00 ground truth and an ORB-SLAM2 estimate (evo's test data); skips when absent."""
    return _shared_subdir(shared_data, "kitti00_orb_evo", "KITTI_00_gt.txt", "KITTI 00 / ORB files")


def _tiny_euroc_sequence(root: Path, *, n_frames: int = 5, width: int = 32, height: int = 24,
                         cam_rate_hz: float = 20.0, imu_rate_hz: float = 200.0, cam: bool = True,
                         groundtruth: bool = True, extras: bool = False, t0_ns: int = 1_000_000_000) -> Path:
    """Write a small EuRoC folder with :func:`ldyno.data.euroc.write_euroc_skeleton` and return ``root``.

    Motion: constant yaw rate 0.1 rad/s about z at rest position, gravity-only specific force;
    images are seeded noise (uint8 ``height``×``width``); extras: depth 2 m everywhere, empty masks.
    """
    from ldyno.data.euroc import image_name, write_euroc_skeleton
    from ldyno.data.sequence import EUROC_ADIS16448_NOISE, CameraModel, GroundTruth, ImuData

    duration_ns = int(round((n_frames - 1) / cam_rate_hz * 1e9)) + 100_000_000
    imu_period_ns = int(round(1e9 / imu_rate_hz))
    t_imu = t0_ns - 50_000_000 + np.arange(0, duration_ns + 1, imu_period_ns, dtype=np.int64)
    n = len(t_imu)
    gyro = np.tile([0.0, 0.0, 0.1], (n, 1))
    accel = np.tile([0.0, 0.0, 9.81], (n, 1))
    T_body_imu = np.eye(4)
    imu = ImuData(t_ns=t_imu, gyro_rad_s=gyro, accel_m_s2=accel, noise=EUROC_ADIS16448_NOISE,
                  rate_hz=imu_rate_hz, T_body_imu=T_body_imu)
    T_body_cam = np.eye(4)
    T_body_cam[:3, 3] = [-0.0216, -0.0647, 0.0098]
    camera = CameraModel(width=width, height=height,
                         K=np.array([[30.0, 0, width / 2], [0, 30.0, height / 2], [0, 0, 1]]),
                         distortion_model="radtan", distortion=np.array([-0.28, 0.07, 2e-4, 2e-5]),
                         T_body_cam=T_body_cam, rate_hz=cam_rate_hz)
    cam_t = t0_ns + np.round(np.arange(n_frames) * 1e9 / cam_rate_hz).astype(np.int64)
    gt = None
    if groundtruth:
        yaw = 0.1 * (t_imu - t_imu[0]) / 1e9
        q = np.stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)], axis=1)
        gt = GroundTruth(t_ns=t_imu.copy(), positions_xyz=np.zeros((n, 3)), quat_wxyz=q,
                         velocity_m_s=np.zeros((n, 3)), gyro_bias=np.zeros((n, 3)), accel_bias=np.zeros((n, 3)))
    cam_dir = write_euroc_skeleton(root, imu, camera if cam else None, cam_t if cam else None, gt)
    if cam:
        rng = np.random.default_rng(0)
        for t in cam_t:
            cv2.imwrite(str(cam_dir / "data" / image_name(t)), rng.integers(0, 256, (height, width), dtype=np.uint8))
        if extras:
            (cam_dir / "depth").mkdir()
            (cam_dir / "dynamic_mask").mkdir()
            for t in cam_t:
                cv2.imwrite(str(cam_dir / "depth" / image_name(t)), np.full((height, width), 2000, np.uint16))
                cv2.imwrite(str(cam_dir / "dynamic_mask" / image_name(t)), np.zeros((height, width), np.uint8))
    return root


@pytest.fixture
def tiny_euroc(tmp_path: Path) -> Callable[..., Path]:
    """Factory: ``tiny_euroc(name="seq", **kw)`` writes a small valid EuRoC folder under tmp_path and returns it.

    Keywords: n_frames=5, width=32, height=24, cam_rate_hz=20, imu_rate_hz=200, cam=True, groundtruth=True,
    extras=False (depth/ and dynamic_mask/), t0_ns. Tests then break one file to exercise an error path.
    """
    def make(name: str = "seq", **kwargs) -> Path:
        return _tiny_euroc_sequence(tmp_path / name, **kwargs)
    return make


@pytest.fixture(scope="session")
def synth_short(tmp_path_factory) -> Path:
    """A rendered 4 s synthetic sequence (seed 11, 2 distractors, EuRoC IMU noise, 0.5 s still start),
    shared by the pipeline tests; seed 11 is an evaluation seed (never used for training)."""
    from ldyno.data.synthetic.config import SynthConfig
    from ldyno.data.synthetic.generate import generate
    out = tmp_path_factory.mktemp("synth") / "short"
    generate(SynthConfig(seed=11, duration_s=4.0, still_s=0.5, ramp_s=0.5), out, progress=False)
    return out


@pytest.fixture(scope="session")
def synth_fisheye_short(tmp_path_factory) -> Path:
    """A 3 s fisheye (equidistant, TUM-VI-like k1..k4) sequence rendered through ``ldyno-vio synth --camera
    equidistant`` (seed 11, 0.5 s still start): an ASL folder whose cam0/sensor.yaml is equidistant."""
    from ldyno.cli import main
    out = tmp_path_factory.mktemp("synth") / "fisheye"
    assert main(["synth", "--out", str(out), "--camera", "equidistant", "--duration-s", "3", "--seed", "11",
                 "--still-s", "0.5", "--quiet"]) == 0
    return out
