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


@pytest.mark.parametrize("window_s", [1.0, 0.3])
@pytest.mark.parametrize("still_s", [0.0, 2.0, 4.5])
def test_still_duration_is_found_from_the_imu(still_s: float, window_s: float):
    """Also with init auto's short fallback windows (0.3 s): there the 1 Hz wobble barely moves the block means, and
    only the gyro's mean (0.3 rad/s) tells the steady turn from a still body (before: 8 s of it read as still)."""
    from backend.imu_only import still_duration_s
    d = still_duration_s(_still_then_turning(still_s), 0, window_s=window_s, max_s=8.0)
    if still_s < window_s:
        assert d == 0.0
    else:
        assert still_s - 0.25 <= d <= still_s + 0.15, d


def test_a_steady_turn_is_not_still():
    """A constant 0.3 rad/s yaw with no other motion: every block mean is the same, so the spread tests alone call
    it still; its gyro mean (the norm, above STILL_GYRO_MEAN_RAD_S) does not. A still body with a gyro bias of
    0.05 rad/s (about 3 °/s, within a MEMS IMU's zero-rate offset) stays still."""
    from backend.imu_only import still_duration_s
    t = np.arange(0, int(3e9) + 1, 5_000_000, dtype=np.int64)
    rng = np.random.default_rng(3)
    accel = np.tile([0.0, 0.0, 9.81], (len(t), 1)) + rng.normal(0, 0.5, (len(t), 3))
    gyro = rng.normal(0, 0.024, (len(t), 3))
    for window_s in (1.0, 0.3):
        assert still_duration_s(ImuSamples(t, gyro + [0.0, 0.0, 0.3], accel), 0, window_s, 3.0) == 0.0
        assert still_duration_s(ImuSamples(t, gyro + [0.03, -0.04, 0.0], accel), 0, window_s, 3.0) == 3.0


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


def test_the_median_still_start_ignores_the_motion_at_the_end_of_the_span():
    """A still span that runs 0.3 s into a 0.3 rad/s turn (as a span found by a sliding window can): the mean of
    every sample takes 0.3 · 0.3 / 3.3 ≈ 27 mrad/s of the turn into the z bias, the median of the 0.1 s block means
    (3 of 33 blocks moving) stays at the true bias (block-mean noise 5 mrad/s / √33 per axis)."""
    imu = _still_then_turning(3.0, seed=2)
    bias_true = np.array([0.001, -0.002, 0.003])
    mean = still_start(imu, 0, 3.3, estimate_gyro_bias=True)
    median = still_start(imu, 0, 3.3, estimate_gyro_bias=True, average="median")
    assert mean.gyro_bias[2] - bias_true[2] > 0.02                       # the turn leaks into the mean
    np.testing.assert_allclose(median.gyro_bias, bias_true, atol=4e-3)
    up = median.T_world_body[:3, :3] @ np.array([0.0, 0.0, 1.0])          # body z is up in this IMU
    assert np.degrees(np.arccos(np.clip(up[2], -1, 1))) < 0.5             # roll/pitch from the median force
    # a span of fewer than 3 whole blocks falls back to the mean; an unknown average is an error
    np.testing.assert_allclose(still_start(imu, 0, 0.25, estimate_gyro_bias=True, average="median").gyro_bias,
                               still_start(imu, 0, 0.25, estimate_gyro_bias=True).gyro_bias)
    with pytest.raises(BackendError, match="average"):
        still_start(imu, 0, 1.0, average="mode")


def test_the_median_still_start_is_nearer_the_real_v1_01_bias(euroc_micro):
    """The real V1_01 start (rotors idling, take-off about 5 s in): over the still span that ``init: auto`` finds,
    the median of the block means is nearer the ground truth's gyro bias (OpenVINS' re-optimised estimate) than the
    mean, which takes in the take-off's first 0.2 s (measured: 2.0 → 1.1 mrad/s off, x axis 1.0 → 0.1)."""
    from ldyno.config import merge
    from ldyno.data import open_sequence
    from ldyno.pipeline import RunConfig, start_state
    from ldyno.proxies import imu_samples_of
    seq = open_sequence("euroc", euroc_micro)
    t0 = int(seq.images.t_ns[0])
    truth = seq.groundtruth.gyro_bias[0]
    errs = {}
    for average in ("mean", "median"):
        cfg = merge(RunConfig(), {"dataset": "euroc", "path": str(euroc_micro), "vio": {"still_average": average}})
        start, used = start_state(seq, cfg, imu_samples_of(seq), t0)
        assert used == "still"
        errs[average] = np.abs(start.gyro_bias - truth)
    assert np.linalg.norm(errs["median"]) < 0.7 * np.linalg.norm(errs["mean"]), errs
    assert errs["median"][0] < 0.5e-3 < errs["mean"][0], errs
