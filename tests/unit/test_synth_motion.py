"""Synthetic world, motion only (no pixels): analytic derivatives, bounds, still start, IMU noise."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import pytest

from ldyno.data.sequence import EUROC_ADIS16448_NOISE
from ldyno.data.synthetic.config import SynthConfig, add_synth_arguments, imu_noise_scale, synth_config_from_args
from ldyno.data.synthetic.motion import GRAVITY_M_S2, simulate_motion
from ldyno.data.synthetic.scene import ROOM_MAX, ROOM_MIN, build_scene
from ldyno.errors import InputError


def _small_so3_log(R: np.ndarray) -> np.ndarray:
    """log of a rotation by a tiny angle: vee((R - R^T) / 2), exact to O(angle^3)."""
    return 0.5 * np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)


def test_derivatives_match_finite_differences():
    traj = simulate_motion(SynthConfig(seed=3, duration_s=1.0)).trajectory
    t = np.linspace(0.3, 40.0, 400)       # still start, ramp and free flight
    h = 1e-5
    s0, sp, sm = traj.state(t), traj.state(t + h), traj.state(t - h)
    np.testing.assert_allclose((sp.p - sm.p) / (2 * h), s0.v, atol=1e-7)
    np.testing.assert_allclose((sp.v - sm.v) / (2 * h), s0.a, atol=1e-6)
    # body rate: R(t-h)^T R(t+h) = exp(2h ω_b)
    w_num = _small_so3_log(np.einsum("nji,njk->nik", sm.R, sp.R)) / (2 * h)
    np.testing.assert_allclose(w_num, s0.omega_b, atol=1e-6)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", s0.R, s0.R), np.tile(np.eye(3), (len(t), 1, 1)), atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_speed_and_rate_bounds(seed):
    cfg = SynthConfig(seed=seed, duration_s=60.0)
    traj = simulate_motion(dataclasses.replace(cfg, duration_s=0.1)).trajectory
    t = np.arange(cfg.still_s + cfg.ramp_s, cfg.duration_s, 0.01)
    st = traj.state(t)
    speed = np.linalg.norm(st.v, axis=1)
    rate = np.degrees(np.linalg.norm(st.omega_b, axis=1))
    assert speed.max() <= 1.5 and np.percentile(speed, 5) >= 0.3, (speed.min(), speed.max())
    assert 0.5 <= np.median(speed) <= 1.2
    assert rate.max() <= 60.0 and np.median(rate) >= 8.0, (np.median(rate), rate.max())


def _aabb_distance(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    d = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    return np.linalg.norm(d, axis=1)


@pytest.mark.parametrize("seed", [0, 5])
def test_camera_stays_in_room_clear_of_objects(seed):
    cfg = SynthConfig(seed=seed, duration_s=60.0, distractors=4)
    m = simulate_motion(dataclasses.replace(cfg, duration_s=60.0, imu_noise="none"))
    p_body = m.groundtruth.positions_xyz
    T_wc = m.T_world_cam(m.groundtruth.t_ns[::5])
    for p in (p_body, T_wc[:, :3, 3]):
        assert np.all(p - ROOM_MIN >= 0.9) and np.all(ROOM_MAX - p >= 0.9)
    scene = build_scene(cfg)
    for obj in scene.objects[1:]:       # furniture and distractors (swept bounds)
        d = _aabb_distance(p_body, *obj.bounds)
        assert d.min() >= 0.2, (obj.name, d.min())


def test_object_bounds_hold_and_movers_do_not_collide():
    cfg = SynthConfig(seed=7, distractors=4)
    scene = build_scene(cfg)
    for obj in scene.objects:
        times = np.linspace(0, 60, 241) if obj.pose is not None else [0.0]
        lo, hi = obj.bounds
        for t in times:
            T = np.eye(4) if obj.pose is None else obj.pose(float(t))
            for s in obj.surfaces:
                c = np.array([s.origin, s.origin + s.u, s.origin + s.u + s.v, s.origin + s.v])
                cw = c @ T[:3, :3].T + T[:3, 3]
                assert np.all(cw >= lo - 1e-9) and np.all(cw <= hi + 1e-9), (obj.name, t)
    others = scene.objects[1:]
    for i, a in enumerate(others):
        for b in others[i + 1:]:
            if a.pose is None and b.pose is None:
                continue
            overlap = np.minimum(a.bounds[1], b.bounds[1]) - np.maximum(a.bounds[0], b.bounds[0])
            assert np.any(overlap <= 1e-9), (a.name, b.name, overlap)


def test_still_start_is_still_then_moves_smoothly():
    cfg = SynthConfig(seed=2, duration_s=8.0, still_s=2.0, ramp_s=2.0, imu_noise="none")
    m = simulate_motion(cfg)
    t = m.seconds(m.groundtruth.t_ns)
    still = t <= cfg.still_s
    gt = m.groundtruth
    assert still.sum() == 401
    assert np.all(gt.velocity_m_s[still] == 0.0)
    assert np.all(gt.positions_xyz[still] == gt.positions_xyz[0])
    assert np.all(m.imu.gyro_rad_s[still] == 0.0)
    np.testing.assert_allclose(np.linalg.norm(m.imu.accel_m_s2[still], axis=1), GRAVITY_M_S2, atol=1e-12)
    assert np.ptp(m.imu.accel_m_s2[still], axis=0).max() == 0.0
    # the IMU frame is EuRoC-like: body x points (about) up at rest
    assert m.imu.accel_m_s2[0, 0] > 9.0
    # moving after the ramp, with continuous acceleration (no jumps between 5 ms samples)
    assert np.linalg.norm(gt.velocity_m_s[t > cfg.still_s + cfg.ramp_s], axis=1).min() > 0.1
    assert np.abs(np.diff(m.imu.accel_m_s2, axis=0)).max() < 0.05
    assert np.abs(np.diff(m.imu.gyro_rad_s, axis=0)).max() < 0.01


def test_timestamps_and_camera():
    m = simulate_motion(SynthConfig(duration_s=30.0))
    assert len(m.imu.t_ns) == 6001 and len(m.cam_t_ns) == 601
    assert m.imu.t_ns.dtype == np.int64 and np.all(np.diff(m.imu.t_ns) == 5_000_000)
    assert np.all(np.diff(m.cam_t_ns) == 50_000_000) and np.all(np.isin(m.cam_t_ns, m.imu.t_ns))
    np.testing.assert_array_equal(m.groundtruth.t_ns, m.imu.t_ns)
    cam = m.camera
    assert (cam.width, cam.height) == (752, 480) and cam.distortion_model == "radtan"
    np.testing.assert_allclose([cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]], [458.654, 457.296, 367.215, 248.375])
    np.testing.assert_allclose(cam.T_body_cam[:3, 3], [-0.0216401454975, -0.064676986768, 0.00981073058949])
    # GT pose and camera pose agree with the analytic trajectory
    np.testing.assert_allclose(m.T_world_body(m.cam_t_ns[100])[0], m.groundtruth.T_world_body(1000), atol=1e-12)


def test_imu_noise_and_bias_statistics():
    cfg = SynthConfig(seed=4, duration_s=60.0)
    exact = simulate_motion(dataclasses.replace(cfg, imu_noise="none")).imu
    for spec, scale in (("euroc", 1.0), ("2x", 2.0)):
        m = simulate_motion(dataclasses.replace(cfg, imu_noise=spec))
        gt, imu = m.groundtruth, m.imu
        n = EUROC_ADIS16448_NOISE
        white_g = imu.gyro_rad_s - exact.gyro_rad_s - gt.gyro_bias
        white_a = imu.accel_m_s2 - exact.accel_m_s2 - gt.accel_bias
        np.testing.assert_allclose(white_g.std(), scale * n.gyro_noise_density * np.sqrt(200), rtol=0.03)
        np.testing.assert_allclose(white_a.std(), scale * n.accel_noise_density * np.sqrt(200), rtol=0.03)
        np.testing.assert_allclose(np.diff(gt.gyro_bias, axis=0).std(), scale * n.gyro_random_walk * np.sqrt(0.005), rtol=0.03)
        np.testing.assert_allclose(np.diff(gt.accel_bias, axis=0).std(), scale * n.accel_random_walk * np.sqrt(0.005), rtol=0.03)
        assert imu.noise.gyro_noise_density == pytest.approx(scale * n.gyro_noise_density)
        assert np.abs(gt.gyro_bias[0]).max() > 0       # a seeded turn-on bias
    same = simulate_motion(cfg).imu
    again = simulate_motion(cfg).imu
    np.testing.assert_array_equal(same.accel_m_s2, again.accel_m_s2)
    other = simulate_motion(dataclasses.replace(cfg, seed=5)).imu
    assert not np.array_equal(same.accel_m_s2, other.accel_m_s2)
    none = simulate_motion(dataclasses.replace(cfg, imu_noise="none")).groundtruth
    assert np.all(none.gyro_bias == 0) and np.all(none.accel_bias == 0)


def test_config_validation_and_cli_mapping():
    assert imu_noise_scale("none") == 0 and imu_noise_scale("euroc") == 1 and imu_noise_scale("0.5x") == 0.5
    for bad in ("loud", "x", "-1x", "2"):
        with pytest.raises(InputError, match="imu_noise"):
            SynthConfig(imu_noise=bad)
    with pytest.raises(InputError, match="distractors"):
        SynthConfig(distractors=5)
    with pytest.raises(InputError, match="divide"):
        SynthConfig(cam_rate_hz=30.0)
    with pytest.raises(InputError, match="two frames"):
        SynthConfig(duration_s=0.02)
    assert len(simulate_motion(SynthConfig(duration_s=0.05)).cam_t_ns) == 2
    p = argparse.ArgumentParser()
    add_synth_arguments(p)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(["--seed", "9", "--duration-s", "4", "--distractors", "3", "--imu-noise", "3x",
                         "--still-s", "1", "--format", "kitti", "--width", "376", "--height", "240", "--no-distortion"])
    cfg = synth_config_from_args(args)
    assert (cfg.seed, cfg.duration_s, cfg.distractors, cfg.imu_noise, cfg.still_s, cfg.format, cfg.width,
            cfg.height, cfg.distort) == (9, 4.0, 3, "3x", 1.0, "kitti", 376, 240, False)
    assert cfg.camera == "radtan"


def test_fisheye_camera_config_and_scaling():
    for bad in ("omni", "fisheye"):
        with pytest.raises(InputError, match=f"unknown camera '{bad}'"):
            SynthConfig(camera=bad)
    with pytest.raises(InputError, match="KITTI"):
        SynthConfig(camera="equidistant", format="kitti")
    p = argparse.ArgumentParser()
    add_synth_arguments(p)
    p.add_argument("--seed", type=int, default=0)
    cfg = synth_config_from_args(p.parse_args(["--camera", "equidistant", "--width", "376", "--height", "240"]))
    cam = simulate_motion(dataclasses.replace(cfg, duration_s=0.1)).camera
    assert cam.distortion_model == "equidistant" and (cam.width, cam.height) == (376, 240)
    # half resolution: half the focal length, pixel centres kept (c' = (c + 0.5)/2 - 0.5), k1..k4 unchanged
    np.testing.assert_allclose([cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]],
                               [175.0, 175.0, (374.46 + 0.5) / 2 - 0.5, (242.07 + 0.5) / 2 - 0.5], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(cam.distortion, [0.003482389402, 0.000715034845, -0.002053236141, 0.000202936736])
    pin = simulate_motion(dataclasses.replace(cfg, duration_s=0.1, distort=False)).camera
    assert pin.distortion_model == "none" and np.array_equal(pin.K, cam.K)


def test_other_aspect_ratios_keep_square_pixels():
    """Both focal lengths scale with the width: a KITTI-shaped render has fx ≈ fy (EuRoC cam0's 458.654 / 457.296
    ratio) and the horizontal field of view of the 752-px one; the principal point keeps its relative place."""
    from ldyno.data.synthetic.motion import EUROC_CAM0_K, synth_camera
    cam = synth_camera(SynthConfig(width=1240, height=376))
    s = 1240 / 752
    np.testing.assert_allclose([cam.K[0, 0], cam.K[1, 1]], EUROC_CAM0_K[[0, 1], [0, 1]] * s, rtol=1e-12)
    np.testing.assert_allclose([cam.K[0, 2], cam.K[1, 2]],
                               [(367.215 + 0.5) * s - 0.5, (248.375 + 0.5) * 376 / 480 - 0.5], rtol=1e-12)
    half = synth_camera(SynthConfig(width=376, height=240))    # the same aspect: a plain half-resolution scaling
    np.testing.assert_allclose(np.diag(half.K)[:2], np.diag(EUROC_CAM0_K)[:2] / 2, rtol=1e-12)
