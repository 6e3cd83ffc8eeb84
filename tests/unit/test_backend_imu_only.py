"""backend.imu_only: dead reckoning on closed-form motion, still-start initialisation."""

import numpy as np
import pytest

from backend.errors import BackendError
from backend.imu import ImuNoiseDensities, ImuSamples, StartState
from backend.imu_only import imu_only_trajectory, still_start
from backend.scenario import ConstantTwist, so3_exp

NOISE = ImuNoiseDensities(1.6968e-04, 1.9393e-05, 2.0e-3, 3.0e-3)


def test_noise_free_dead_reckoning_follows_the_closed_form_motion():
    scene = ConstantTwist([0.1, 0.2, -0.3], [0.5, 0.0, 0.2])
    t = np.arange(0, 3_000_000_001, 5_000_000, dtype=np.int64)
    imu = scene.imu(t)
    cam = np.arange(0, 3_000_000_001, 50_000_000, dtype=np.int64)
    start = StartState(0, scene.pose(0.0), scene.velocity(0.0), np.zeros(3), np.zeros(3))
    est = imu_only_trajectory(imu, NOISE, start, cam)
    assert len(est) == len(cam)
    for k, tk in enumerate(cam):
        truth = scene.pose(tk * 1e-9)
        assert np.linalg.norm(est.T_world_body[k, :3, 3] - truth[:3, 3]) < 1e-5
        np.testing.assert_allclose(est.velocity[k], scene.velocity(tk * 1e-9), atol=1e-5)


def test_state_times_before_the_start_are_an_error():
    imu = ConstantTwist([0, 0, 0], [0, 0, 0]).imu(np.arange(0, 1_000_000_001, 5_000_000, dtype=np.int64))
    start = StartState(100_000_000, np.eye(4), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(BackendError, match="before the start"):
        imu_only_trajectory(imu, NOISE, start, np.array([0, 200_000_000]))


def test_still_start_recovers_roll_and_pitch_from_gravity():
    R_true = so3_exp([0.2, -0.15, 1.0])
    t = np.arange(0, 1_000_000_001, 5_000_000, dtype=np.int64)
    f = R_true.T @ np.array([0.0, 0.0, 9.81])            # specific force of a still body
    imu = ImuSamples(t, np.zeros((len(t), 3)), np.tile(f, (len(t), 1)))
    s = still_start(imu, 0, 1.0)
    np.testing.assert_allclose(s.T_world_body[:3, :3] @ f, [0, 0, 9.81], atol=1e-9)   # body "up" → world z
    np.testing.assert_allclose(s.v_world, 0)
    np.testing.assert_allclose(s.accel_bias, 0)


def _still_then_turning(still_s: float, seed: int = 0) -> ImuSamples:
    """200 Hz IMU: still for ``still_s`` s (gravity + white noise at 10× EuRoC densities, rotor-like vibration of
    1 m/s² sample to sample), then a 0.3 rad/s yaw with 0.5 m/s² sideways wobble at 1 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, int(8e9) + 1, 5_000_000, dtype=np.int64)
    ts = t * 1e-9
    moving = ts >= still_s
    gyro = rng.normal(0, 1.7e-3 * np.sqrt(200), (len(t), 3)) + np.array([0.001, -0.002, 0.003])
    accel = np.tile([0.0, 0.0, 9.81], (len(t), 1)) + rng.normal(0, 0.5, (len(t), 3))
    gyro[moving, 2] += 0.3
    accel[moving, 1] += 0.5 * np.sin(2 * np.pi * ts[moving])
    return ImuSamples(t, gyro, accel)


@pytest.mark.parametrize("still_s", [0.0, 2.0, 4.5])
def test_still_duration_is_found_from_the_imu(still_s: float):
    from backend.imu_only import still_duration_s
    d = still_duration_s(_still_then_turning(still_s), 0, window_s=1.0, max_s=8.0)
    if still_s < 1.0:
        assert d == 0.0
    else:
        assert still_s - 0.25 <= d <= still_s + 0.15, d


def test_still_start_takes_the_gyro_bias_from_the_still_span():
    imu = _still_then_turning(3.0, seed=1)
    s = still_start(imu, 0, 2.5, estimate_gyro_bias=True)
    np.testing.assert_allclose(s.gyro_bias, [0.001, -0.002, 0.003], atol=4e-3)
    assert np.allclose(still_start(imu, 0, 2.5).gyro_bias, 0.0)


def test_still_duration_on_the_real_v1_01_start(euroc_micro):
    """The real MAV idles with its rotors on (≈1 m/s² vibration) and takes off about 4.5 s in."""
    from backend.imu_only import still_duration_s
    from ldyno.data import open_sequence
    from ldyno.proxies import imu_samples_of
    seq = open_sequence("euroc", euroc_micro)
    d = still_duration_s(imu_samples_of(seq), int(seq.images.t_ns[0]), window_s=1.0, max_s=10.0)
    assert 3.5 <= d <= 5.5, d
