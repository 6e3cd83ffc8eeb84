"""VIO vs the IMU-only baseline on a 30 s synthetic flight with EuRoC IMU noise.

Metric: plain position RMSE against ground truth at the camera frames (no alignment); both
estimators start from the same ground-truth state (pose, velocity, biases) at the first frame.
Two-view constraints are made from the true relative camera poses: exact, then noisy (2° rotation
noise per axis, 10° direction noise about a random axis, 10 % gross outliers: random rotation and
direction). Frames with under 1 mm of camera motion (the still start) get no constraint.
"""

import numpy as np
import pytest

from backend.imu import ImuNoiseDensities, ImuSamples
from backend.imu_only import imu_only_trajectory
from backend.scenario import so3_exp
from backend.vio import TwoViewConstraint, VioConfig, VioSmoother
from ldyno.data.synthetic.config import SynthConfig
from ldyno.data.synthetic.motion import simulate_motion
from ldyno.proxies import groundtruth_states

# the start state is the ground truth (as for the IMU-only baseline): trust it
# and no zero-velocity update from the IMU: it would estimate the accelerometer bias afresh from the 2 s still start
# (0.0030 instead of 0.0015 m/s² off at its end, seed 0), which the direction-only constraints (no scale) then integrate
# (noisy test: 0.50 m instead of 0.32 m); nor does the IMU-only baseline get one
GT_START = dict(init_accel_bias_sigma=1e-3, init_gyro_bias_sigma=1e-4, init_vel_sigma_m_s=1e-3, zupt_imu_sigmas=0.0)


@pytest.fixture(scope="module")
def flight():
    m = simulate_motion(SynthConfig(duration_s=30.0, seed=0, imu_noise="euroc"))
    n = m.imu.noise
    noise = ImuNoiseDensities(n.gyro_noise_density, n.gyro_random_walk, n.accel_noise_density, n.accel_random_walk)
    gts = groundtruth_states(m.groundtruth, m.cam_t_ns, "synthetic")
    samples = ImuSamples(m.imu.t_ns, m.imu.gyro_rad_s, m.imu.accel_m_s2)
    imu_only = imu_only_trajectory(samples, noise, gts.state(0), m.cam_t_ns)
    return m, noise, gts, samples, imu_only


def _rmse(est, gts):
    return float(np.sqrt(np.mean(np.sum((est.T_world_body[:, :3, 3] - gts.T_world_body[:, :3, 3]) ** 2, axis=1))))


def _run_vio(m, noise, gts, config, rng=None):
    T_bc = m.camera.T_body_cam
    s = VioSmoother(config, noise, T_bc)
    s.add_imu(m.imu.t_ns, m.imu.gyro_rad_s, m.imu.accel_m_s2)
    st = gts.state(0)
    s.initialize(st.t_ns, st.T_world_body, st.v_world, st.gyro_bias, st.accel_bias)
    T_cam = gts.T_world_body @ T_bc
    n_none = 0
    for k in range(1, len(gts)):
        T = np.linalg.inv(T_cam[k - 1]) @ T_cam[k]
        norm = np.linalg.norm(T[:3, 3])
        tv = None
        if norm > 1e-3:
            R, d = T[:3, :3], T[:3, 3] / norm
            if rng is not None:
                if rng.random() < 0.1:
                    R = so3_exp(rng.normal(size=3))
                    d = rng.normal(size=3)
                    d /= np.linalg.norm(d)
                else:
                    R = R @ so3_exp(rng.normal(0, np.radians(2), 3))
                    axis = np.cross(d, rng.normal(size=3))
                    d = so3_exp(axis / np.linalg.norm(axis) * rng.normal(0, np.radians(10))) @ d
            tv = TwoViewConstraint(R, d, 100)
        else:
            n_none += 1
        s.add_frame(int(gts.t_ns[k]), tv)
    return s.estimate(), s, n_none


def test_vio_with_exact_constraints_beats_imu_only_tenfold(flight):
    m, noise, gts, _, imu_only = flight
    est, s, n_none = _run_vio(m, noise, gts, VioConfig(**GT_START))
    assert len(est) == len(gts) and np.all(est.t_ns == gts.t_ns)
    base, vio = _rmse(imu_only, gts), _rmse(est, gts)
    assert base > 0.3                                  # the baseline really drifts (measured 1.08 m)
    assert vio * 10 <= base, (vio, base)               # measured 0.055 m (19x)
    assert n_none > 0 and s.tracking_failures == n_none and s.resets == 0   # the still start only


def test_cholesky_windows_fall_back_to_qr_without_losing_the_window(flight):
    """Exact two-view constraints alone (no landmarks) make windows whose Cholesky factorisation fails (measured:
    twice in 30 s, right after a new window starts); each is solved again with QR, so the default (Cholesky)
    gives QR's trajectory with no reset."""
    m, noise, gts, _, _ = flight
    chol, s_chol, _ = _run_vio(m, noise, gts, VioConfig(factorization="CHOLESKY", **GT_START))
    qr, s_qr, _ = _run_vio(m, noise, gts, VioConfig(factorization="QR", **GT_START))
    assert s_chol.refactorizations >= 1          # the fallback ran (measured 2); QR never needs it
    assert s_chol.resets == 0 and s_qr.resets == 0 and s_qr.refactorizations == 0
    diff = np.linalg.norm(chol.T_world_body[:, :3, 3] - qr.T_world_body[:, :3, 3], axis=1)
    assert diff.max() < 1e-3, diff.max()


def test_vio_with_noisy_constraints_and_outliers_beats_imu_only_threefold(flight):
    m, noise, gts, _, imu_only = flight
    cfg = VioConfig(rot_sigma_rad=np.radians(2), dir_sigma_rad=np.radians(10), **GT_START)
    est, s, _ = _run_vio(m, noise, gts, cfg, rng=np.random.default_rng(0))
    base, vio = _rmse(imu_only, gts), _rmse(est, gts)
    assert vio * 3 <= base, (vio, base)                # measured 0.25 m (4.3x)
    assert s.gated_out >= 40                           # most of the ~55 gross outliers never enter the graph
