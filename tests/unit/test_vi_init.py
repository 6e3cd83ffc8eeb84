"""backend.vi_init: the moving-start alignment recovers gravity, the start velocity and the gyroscope bias of a
closed-form constant-twist motion (exact IMU, points of known position), and refuses what it cannot tell."""

import numpy as np
import pytest

from backend.imu import ImuSamples
from backend.scenario import ConstantTwist, so3_exp
from backend.vi_init import MotionInitConfig, MotionInitError, motion_start

F = 458.0
T_BC = np.eye(4)
T_BC[:3, :3] = so3_exp([1.2, -1.2, 1.2])          # camera axes turned from the body's, as on a MAV
T_BC[:3, 3] = [-0.02, 0.06, 0.01]


def _scene(seed=0, omega=(0.15, -0.25, 0.3), v_b=(0.6, 0.25, -0.15), duration_s=2.0, rate_hz=20.0,
           gyro_bias=(0.01, -0.02, 0.015), pixel_noise=0.0, n_points=150, accel_scale=1.0):
    rng = np.random.default_rng(seed)
    T0 = np.eye(4)
    T0[:3, :3] = so3_exp([0.15, -0.1, 0.6])        # roll, pitch and yaw away from the world's axes
    T0[:3, 3] = [1.0, -2.0, 0.5]
    motion = ConstantTwist(omega, v_b, T0)
    t_imu = np.arange(0, int(duration_s * 1e9) + 1, 5_000_000, dtype=np.int64)       # 200 Hz
    imu = motion.imu(t_imu)
    imu = ImuSamples(imu.t_ns, imu.gyro_rad_s + np.asarray(gyro_bias), imu.accel_m_s2 * accel_scale)
    t_cam = np.arange(0, int(duration_s * 1e9) + 1, int(1e9 / rate_hz), dtype=np.int64) + 2_500_000  # off-sample
    t_cam = t_cam[t_cam <= t_imu[-1]]
    xy = rng.uniform(-0.6, 0.6, (n_points, 2))
    z = rng.uniform(2.0, 6.0, n_points)
    p_cam0 = np.c_[xy * z[:, None], z]
    T_wc0 = motion.pose(t_cam[0] * 1e-9) @ T_BC
    p_w = p_cam0 @ T_wc0[:3, :3].T + T_wc0[:3, 3]
    tracks = []
    for t in t_cam:
        T_wc = motion.pose(t * 1e-9) @ T_BC
        pc = (p_w - T_wc[:3, 3]) @ T_wc[:3, :3]
        ok = pc[:, 2] > 0.2
        uv = pc[:, :2] / pc[:, 2:3] + rng.normal(0, pixel_noise / F, (n_points, 2))
        ok &= np.all(np.abs(uv) < 0.8, axis=1)
        tracks.append((np.nonzero(ok)[0].astype(np.int64), uv[ok]))
    return motion, imu, t_cam, tracks


def _errors(res, motion, t0_ns, gyro_bias):
    R_true = motion.rotation(t0_ns * 1e-9)
    g_body_true = R_true.T @ np.array([0, 0, -9.81])
    R_est = res.start.T_world_body[:3, :3]
    g_body_est = R_est.T @ np.array([0, 0, -9.81])
    tilt_deg = np.rad2deg(np.arccos(np.clip(g_body_true @ g_body_est / 9.81 ** 2, -1, 1)))
    v_err = np.linalg.norm(R_est.T @ res.start.v_world - R_true.T @ motion.velocity(t0_ns * 1e-9))
    bg_err = np.linalg.norm(res.start.gyro_bias - np.asarray(gyro_bias))
    return tilt_deg, v_err, bg_err


def test_exact_data_give_the_true_gravity_velocity_and_gyro_bias():
    motion, imu, t_cam, tracks = _scene()
    res = motion_start(imu, t_cam, tracks, T_BC, F)
    tilt, v_err, bg_err = _errors(res, motion, int(t_cam[0]), (0.01, -0.02, 0.015))
    assert tilt < 0.05 and v_err < 5e-3 and bg_err < 1e-3
    assert abs(res.gravity_free_m_s2 - 9.81) < 0.02 and res.residual_deg < 0.01
    assert res.start.t_ns == t_cam[0] and np.allclose(res.start.T_world_body[:3, 3], 0)


def test_pixel_noise_and_moving_points_keep_it_within_a_degree_and_centimetres_per_second():
    motion, imu, t_cam, tracks = _scene(seed=1, pixel_noise=0.5)
    # a tenth of the tracks on an object moving 0.3 m/s across the view: their rays miss, they must be dropped
    movers = np.arange(0, 150, 10)
    moved = []
    for k, (ids, uv) in enumerate(tracks):
        uv = uv.copy()
        uv[np.isin(ids, movers), 0] += 0.3 * k / 20.0 / 4.0
        moved.append((ids, uv))
    res = motion_start(imu, t_cam, moved, T_BC, F)
    tilt, v_err, bg_err = _errors(res, motion, int(t_cam[0]), (0.01, -0.02, 0.015))
    assert tilt < 0.5 and v_err < 0.05 and bg_err < 0.01
    assert res.features <= 150 - len(movers) + 2


def test_too_few_tracks_or_an_inconsistent_imu_is_refused():
    motion, imu, t_cam, tracks = _scene(n_points=8)
    with pytest.raises(MotionInitError, match="feature tracks"):
        motion_start(imu, t_cam, tracks, T_BC, F)
    motion, imu, t_cam, tracks = _scene(accel_scale=0.7)      # the accelerometer reads 30 % low
    with pytest.raises(MotionInitError):
        motion_start(imu, t_cam, tracks, T_BC, F)
    with pytest.raises(Exception):
        MotionInitConfig(max_gravity_error=1.5)
