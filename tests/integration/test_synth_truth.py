"""Generator truth checks (issue 2 acceptance): the IMU integrates to the ground truth with GTSAM, and
warping a frame with its depth and the ground-truth poses reproduces the next frame."""

from __future__ import annotations

import numpy as np
import pytest

from ldyno.data import open_sequence
from ldyno.data.synthetic.config import SynthConfig
from ldyno.data.synthetic.generate import generate
from ldyno.data.synthetic.motion import simulate_motion

gtsam = pytest.importorskip("gtsam")


def _preintegrate(imu, gt, i0: int, n: int, substeps: int):
    """Relative pose error (mm, deg) of GTSAM preintegration over samples i0..i0+n from the GT state.

    ``substeps`` > 1 integrates each 5 ms interval in that many steps with linearly interpolated
    samples (a higher-order use of the same samples); 1 is GTSAM's plain piecewise-constant use.
    """
    p = gtsam.PreintegrationParams.MakeSharedU(9.81)
    p.setAccelerometerCovariance(np.eye(3) * 1e-6)
    p.setGyroscopeCovariance(np.eye(3) * 1e-8)
    p.setIntegrationCovariance(np.eye(3) * 1e-10)
    bias = gtsam.imuBias.ConstantBias()
    pim = gtsam.PreintegratedImuMeasurements(p, bias)
    dt = (imu.t_ns[1] - imu.t_ns[0]) * 1e-9
    for k in range(i0, i0 + n):
        for j in range(substeps):
            s = (j + 0.5) / substeps if substeps > 1 else 0.0
            acc = (1 - s) * imu.accel_m_s2[k] + s * imu.accel_m_s2[k + 1]
            gyr = (1 - s) * imu.gyro_rad_s[k] + s * imu.gyro_rad_s[k + 1]
            pim.integrateMeasurement(acc, gyr, dt / substeps)
    T0, T1 = gt.T_world_body(i0), gt.T_world_body(i0 + n)
    state = gtsam.NavState(gtsam.Rot3(T0[:3, :3]), T0[:3, 3], gt.velocity_m_s[i0])
    T_pred = pim.predict(state, bias).pose().matrix()
    E = np.linalg.inv(np.linalg.inv(T0) @ T1) @ (np.linalg.inv(T0) @ T_pred)
    ang = np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1)))
    return 1000 * np.linalg.norm(E[:3, 3]), ang


def test_imu_integrates_to_groundtruth_with_gtsam():
    m = simulate_motion(SynthConfig(seed=0, duration_s=14.0, imu_noise="none"))
    starts = [0, 300, 500, 800, 1300, 2000, 2600]      # still, ramp, free flight
    fine = np.array([_preintegrate(m.imu, m.groundtruth, i, 100, substeps=8) for i in starts])
    plain = np.array([_preintegrate(m.imu, m.groundtruth, i, 100, substeps=1) for i in starts])
    assert fine[:, 0].max() <= 1.0 and fine[:, 1].max() <= 0.01, fine
    # plain GTSAM use of the 200 Hz samples: the first-order integration error of a real 200 Hz IMU
    assert plain[:, 0].max() <= 1.0 and plain[:, 1].max() <= 0.05, plain


def test_imu_with_true_biases_integrates_to_groundtruth():
    """With noise, subtracting the recorded true biases and the white noise-free part leaves noise only:
    the error over 0.5 s is then at the level the densities predict (a few mm), not biased."""
    m = simulate_motion(SynthConfig(seed=1, duration_s=8.0, imu_noise="euroc"))
    imu = m.imu
    clean = type(imu)(t_ns=imu.t_ns, gyro_rad_s=imu.gyro_rad_s - m.groundtruth.gyro_bias,
                      accel_m_s2=imu.accel_m_s2 - m.groundtruth.accel_bias, noise=imu.noise, rate_hz=imu.rate_hz)
    errs = np.array([_preintegrate(clean, m.groundtruth, i, 100, substeps=1) for i in (900, 1200)])
    assert errs[:, 0].max() < 5.0 and errs[:, 1].max() < 0.1, errs


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    H, W = img.shape
    x0 = np.clip(np.floor(x).astype(int), 0, W - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, H - 2)
    fx, fy = x - x0, y - y0
    I = img.astype(np.float64)
    return (I[y0, x0] * (1 - fx) * (1 - fy) + I[y0, x0 + 1] * fx * (1 - fy)
            + I[y0 + 1, x0] * (1 - fx) * fy + I[y0 + 1, x0 + 1] * fx * fy)


@pytest.fixture(scope="module", params=["radtan", "equidistant"])
def rendered(request, tmp_path_factory):
    """1 s rendered with the EuRoC cam0 lens (radtan) and with the fisheye (equidistant); the checks below
    hold for both with the same tolerances."""
    out = tmp_path_factory.mktemp("synth") / "seq"
    generate(SynthConfig(seed=0, duration_s=1.0, still_s=0.0, distractors=2, camera=request.param), out,
             progress=False)
    seq = open_sequence("synthetic", out)
    assert seq.camera.distortion_model == request.param
    return seq


def test_warp_with_depth_and_groundtruth_reproduces_next_frame(rendered):
    seq = rendered
    cam, imgs, gt = seq.camera, seq.images, seq.groundtruth
    H, W = cam.height, cam.width
    us, vs = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    px = np.stack([us.ravel(), vs.ravel()], 1)
    norm_all = cam.undistort_points(px)
    results = []
    for k in (0, 9, 19):
        T_wc = [gt.interpolate_pose(int(imgs.t_ns[j])) @ cam.T_body_cam for j in (k, k + 1)]
        T_1k = np.linalg.inv(T_wc[1]) @ T_wc[0]
        I0, I1 = imgs.load(k), imgs.load(k + 1)
        z0, z1 = imgs.load_depth_m(k).ravel().astype(float), imgs.load_depth_m(k + 1)
        dyn0, dyn1 = imgs.load_dynamic_mask(k).ravel(), imgs.load_dynamic_mask(k + 1)
        ok = (z0 > 0) & ~dyn0
        X = np.concatenate([norm_all[ok] * z0[ok, None], z0[ok, None]], 1) @ T_1k[:3, :3].T + T_1k[:3, 3]
        front = X[:, 2] > 0.1
        p1 = np.full((len(X), 2), -1.0)
        p1[front] = cam.distort_normalized(X[front, :2] / X[front, 2:3])
        inside = front & (p1[:, 0] >= 0) & (p1[:, 0] <= W - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= H - 1)
        r, c = np.rint(p1[inside, 1]).astype(int), np.rint(p1[inside, 0]).astype(int)
        visible = (np.abs(z1[r, c] - X[inside, 2]) < 0.02 * X[inside, 2] + 0.01) & ~dyn1[r, c]
        pred = _bilinear(I1, p1[inside, 0], p1[inside, 1])[visible]
        err = np.abs(pred - I0.ravel()[ok][inside][visible])
        results.append((np.median(err), visible.sum() / (H * W), dyn0.mean()))
    results = np.array(results)
    print("warp truth check (median |err| grey levels, checked fraction, dynamic fraction):", results.round(3).tolist())
    assert results[:, 0].max() <= 3.0, results        # median |error| <= 3 grey levels of 255
    assert results[:, 1].min() >= 0.5, results        # on most of the image
    assert results[:, 2].max() > 0.01                 # with distractors in view (excluded)


def test_warp_fails_with_wrong_poses(rendered):
    """The check above can fail: with the relative pose of frames k, k+6 it exceeds 3 grey levels."""
    seq = rendered
    right = _median_warp_error(seq, 9, 10)
    wrong = _median_warp_error(seq, 9, 15)
    assert right <= 3.0 < wrong and wrong > 2.5 * right, (right, wrong)


def _median_warp_error(seq, k: int, pose_of: int) -> float:
    """Median |I_k+1(warp(p)) - I_k(p)| over all pixels with depth, using the pose of frame ``pose_of``."""
    cam, imgs, gt = seq.camera, seq.images, seq.groundtruth
    H, W = cam.height, cam.width
    T_wc = [gt.interpolate_pose(int(imgs.t_ns[j])) @ cam.T_body_cam for j in (k, pose_of)]
    T_1k = np.linalg.inv(T_wc[1]) @ T_wc[0]
    I0, I1 = imgs.load(k), imgs.load(k + 1)
    z0 = imgs.load_depth_m(k).ravel().astype(float)
    us, vs = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    norm = cam.undistort_points(np.stack([us.ravel(), vs.ravel()], 1))
    X = np.concatenate([norm * z0[:, None], z0[:, None]], 1) @ T_1k[:3, :3].T + T_1k[:3, 3]
    p1 = cam.distort_normalized(X[:, :2] / X[:, 2:3])
    inside = (X[:, 2] > 0.1) & (p1[:, 0] >= 0) & (p1[:, 0] <= W - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= H - 1)
    err = np.abs(_bilinear(I1, p1[inside, 0], p1[inside, 1]) - I0.ravel()[inside])
    return float(np.median(err))
