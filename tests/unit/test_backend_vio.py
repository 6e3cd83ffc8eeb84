"""backend.vio: interface, tracking failures, the IMU gate, closed-form accuracy."""

import dataclasses

import gtsam
import numpy as np
import pytest

from backend.errors import BackendError
from backend.imu import ImuNoiseDensities
from backend.scenario import ConstantTwist, so3_exp
from backend.vio import TrackObservations, TwoViewConstraint, VioConfig, VioSmoother

NOISE = ImuNoiseDensities(1.6968e-04, 1.9393e-05, 2.0e-3, 3.0e-3)
T_BC = np.eye(4)
T_BC[:3, :3] = so3_exp([0.0, np.pi / 2, 0.0])
T_BC[:3, 3] = [0.05, -0.02, 0.01]


def _setup(seconds=3.0, config=None):
    scene = ConstantTwist([0.05, -0.1, 0.4], [0.6, 0.0, 0.1])
    imu = scene.imu(np.arange(0, int((seconds + 0.5) * 1e9), 5_000_000, dtype=np.int64))
    s = VioSmoother(config or VioConfig(), NOISE, T_BC)
    s.add_imu(imu.t_ns, imu.gyro_rad_s, imu.accel_m_s2)
    s.initialize(0, scene.pose(0.0), scene.velocity(0.0), np.zeros(3), np.zeros(3))
    cam = np.arange(0, int(seconds * 1e9) + 1, 50_000_000, dtype=np.int64)
    return scene, s, cam


def _true_constraint(scene, t0, t1, n=100):
    T = np.linalg.inv(scene.pose(t0 * 1e-9) @ T_BC) @ (scene.pose(t1 * 1e-9) @ T_BC)
    return TwoViewConstraint(T[:3, :3], T[:3, 3] / np.linalg.norm(T[:3, 3]), n)


def _true_constraint_from(scene, t_ref, t1):
    """The true two-view result from the frame at ``t_ref`` (an earlier state, as the pipeline's keyframes) to
    ``t1``."""
    return dataclasses.replace(_true_constraint(scene, t_ref, t1), ref_t_ns=int(t_ref))


class _BrokenWindow:
    """A window whose every call fails (as after a numerical failure)."""

    def __getattr__(self, name):
        def fail(*a, **k):
            raise RuntimeError("IndeterminantLinearSystemException")
        return fail


@pytest.mark.parametrize("smoother,prior", [("isam2", "diagonal"), ("fixed_lag", "diagonal"),
                                            ("windowed", "diagonal"), ("windowed", "joint")])
def test_exact_constraints_track_the_closed_form_motion(smoother, prior):
    """Windowed: 1 s windows over 3 s, two restarts (with either prior)."""
    scene, s, cam = _setup(config=VioConfig(smoother=smoother, lag_s=1.0, window_s=1.0, window_prior=prior))
    for k in range(1, len(cam)):
        s.add_frame(int(cam[k]), _true_constraint(scene, cam[k - 1], cam[k]))
    est = s.estimate()
    assert len(est) == len(cam) and s.tracking_failures == 0
    err = [np.linalg.norm(est.T_world_body[k, :3, 3] - scene.pose(t * 1e-9)[:3, 3]) for k, t in enumerate(cam)]
    assert max(err) < 2e-3


def test_missing_weak_and_wrong_two_view_results_add_no_factor_and_are_counted():
    scene, s, cam = _setup(seconds=1.0)
    s.add_frame(int(cam[1]), None)                                            # no result
    s.add_frame(int(cam[2]), _true_constraint(scene, cam[1], cam[2], n=3))    # too few inliers
    bad = _true_constraint(scene, cam[2], cam[3])
    s.add_frame(int(cam[3]), TwoViewConstraint(bad.R_cam0_cam1 @ so3_exp([0.5, 0, 0]), bad.t_dir_cam0, 200))
    s.add_frame(int(cam[4]), _true_constraint(scene, cam[3], cam[4]))         # good
    assert s.tracking_failures == 3 and s.gated_out == 1
    assert len(s.estimate()) == 5


def test_bad_use_is_an_error():
    s = VioSmoother(VioConfig(), NOISE, T_BC)
    with pytest.raises(BackendError, match="before initialize"):
        s.add_frame(1, None)
    s.add_imu(np.arange(0, 100_000_001, 5_000_000, dtype=np.int64), np.zeros((21, 3)), np.tile([0, 0, 9.81], (21, 1)))
    s.initialize(0, np.eye(4), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(BackendError, match="does not cover"):
        s.add_frame(200_000_000, None)
    with pytest.raises(BackendError, match="out of order"):
        s.add_imu(np.array([0]), np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(BackendError, match="lag_s"):
        VioConfig(lag_s=0)


def test_still_start_initialisation_levels_the_body():
    R = so3_exp([0.1, -0.2, 0.0])
    f = R.T @ np.array([0, 0, 9.81])
    t = np.arange(0, 1_500_000_001, 5_000_000, dtype=np.int64)
    s = VioSmoother(VioConfig(), NOISE, T_BC)
    s.add_imu(t, np.zeros((len(t), 3)), np.tile(f, (len(t), 1)))
    s.initialize_still(0)
    for k in range(1, 11):
        s.add_frame(k * 50_000_000, None)
    est = s.estimate()
    np.testing.assert_allclose(est.T_world_body[-1, :3, :3] @ f, [0, 0, 9.81], atol=1e-3)
    assert np.linalg.norm(est.T_world_body[-1, :3, 3]) < 1e-3 and s.tracking_failures == 10


def test_rotation_only_results_add_a_factor_and_are_not_failures():
    scene, s, cam = _setup(seconds=1.0)
    for k in range(1, len(cam)):
        c = _true_constraint(scene, cam[k - 1], cam[k])
        s.add_frame(int(cam[k]), TwoViewConstraint(c.R_cam0_cam1, None, 100))
    assert s.tracking_failures == 0
    est = s.estimate()
    R_err = est.T_world_body[-1, :3, :3].T @ scene.pose(cam[-1] * 1e-9)[:3, :3]
    assert np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1, 1)) < 1e-3
    # a wrong rotation-only result is gated out like any other
    s2 = _setup(seconds=1.0)[1]
    c = _true_constraint(scene, cam[0], cam[1])
    s2.add_frame(int(cam[1]), TwoViewConstraint(c.R_cam0_cam1 @ so3_exp([0, 0.4, 0]), None, 100))
    assert s2.gated_out == 1 and s2.tracking_failures == 1


def test_imu_noise_and_walk_scales_multiply_the_data_densities():
    s = VioSmoother(VioConfig(gyro_noise_scale=20, accel_noise_scale=40, gyro_walk_scale=10, accel_walk_scale=0.5),
                    NOISE, T_BC)
    n = s.noise
    assert n.gyro_noise_density == pytest.approx(20 * NOISE.gyro_noise_density, rel=1e-12)
    assert n.accel_noise_density == pytest.approx(40 * NOISE.accel_noise_density, rel=1e-12)
    assert n.gyro_random_walk == pytest.approx(10 * NOISE.gyro_random_walk, rel=1e-12)
    assert n.accel_random_walk == pytest.approx(0.5 * NOISE.accel_random_walk, rel=1e-12)
    with pytest.raises(BackendError, match="window_prior"):
        VioConfig(window_prior="full")
    with pytest.raises(BackendError, match="still_average"):
        VioConfig(still_average="trimmed")


def test_wildfire_threshold_reaches_isam2():
    from backend.vio import _isam2_params
    for cfg, shown in ((VioConfig(), "wildfireThreshold: 0.001\n"), (VioConfig(wildfire_threshold=0.01),
                                                                      "wildfireThreshold: 0.01\n")):
        for factorization in ("CHOLESKY", "QR"):     # (the QR parameters a failed Cholesky window is solved with)
            assert shown in str(_isam2_params(cfg, factorization))
    with pytest.raises(BackendError, match="wildfire_threshold"):
        VioConfig(wildfire_threshold=-1e-3)


@pytest.mark.parametrize("smoother,prior", [("isam2", "diagonal"), ("fixed_lag", "diagonal"),
                                            ("windowed", "diagonal"), ("windowed", "joint")])
def test_a_bias_per_block_of_frames_tracks_the_closed_form_motion(smoother, prior):
    """bias_every 6: one bias variable per 6 frames (61 frames over 3 s); windowed: 0.7 s windows, which end
    inside a block (a new block then starts at the window's last state, the next window's first). (Fixed lag:
    each state keeps the value its block's bias had when the state left the lag, so the values differ.)"""
    scene, s, cam = _setup(config=VioConfig(smoother=smoother, lag_s=1.0, window_s=0.7, window_prior=prior,
                                            bias_every=6))
    for k in range(1, len(cam)):
        s.add_frame(int(cam[k]), _true_constraint(scene, cam[k - 1], cam[k]))
    est = s.estimate()
    err = [np.linalg.norm(est.T_world_body[k, :3, 3] - scene.pose(t * 1e-9)[:3, 3]) for k, t in enumerate(cam)]
    assert len(est) == len(cam) and s.tracking_failures == 0 and max(err) < 2e-3
    b = np.concatenate([est.gyro_bias, est.accel_bias], axis=1)
    changes = np.flatnonzero(np.any(b[1:] != b[:-1], axis=1)) + 1      # frames whose bias differs from the last
    if smoother == "isam2":
        assert changes.tolist() == list(range(6, len(cam), 6))          # blocks of 6 frames from the first
    elif smoother == "windowed":       # windows from states 0, 14, 28, 42, 56 (0.7 s): blocks of 6 from each
        assert changes.tolist() == [6, 12, 14, 20, 26, 28, 34, 40, 42, 48, 54, 56]
    with pytest.raises(BackendError, match="bias_every"):
        VioConfig(bias_every=0)


@pytest.mark.parametrize("smoother,prior", [("isam2", "diagonal"), ("fixed_lag", "diagonal"),
                                            ("windowed", "diagonal"), ("windowed", "joint")])
def test_states_every_third_frame_track_the_closed_form_motion(smoother, prior):
    """state_every 3: states at frames 0, 3, 6, … (21 of 61 frames over 3 s), the IMU preintegrated from one to the
    next; a two-view result goes from the previous state to the new one (the pipeline's keyframes are states). The
    frames between states come from their state and the IMU, as exact as the states (measured 5e-7 m); a result at
    a frame between states is not used, and one whose reference frame is not a state adds no factor (a failure)."""
    scene, s, cam = _setup(config=VioConfig(smoother=smoother, lag_s=1.0, window_s=0.7, window_prior=prior,
                                            state_every=3, bias_every=3))
    for k in range(1, len(cam)):
        ref = k - 1 if k == 30 else k - (k - 1) % 3 - 1      # the previous state (at 30: a frame between states)
        assert s.next_is_state == (k % 3 == 0)
        s.add_frame(int(cam[k]), _true_constraint_from(scene, cam[ref], cam[k]))
    est = s.estimate()
    err = [np.linalg.norm(est.T_world_body[k, :3, 3] - scene.pose(t * 1e-9)[:3, 3]) for k, t in enumerate(cam)]
    verr = [np.linalg.norm(est.velocity[k] - scene.velocity(t * 1e-9)) for k, t in enumerate(cam)]
    assert len(est) == len(cam) and max(err) < 1e-4 and max(verr) < 1e-3, (max(err), max(verr))
    assert s.states == 21 and s.tracking_failures == 1 and s.no_visual == {"no_result": 1}
    assert s.visual_frames == 19
    with pytest.raises(BackendError, match="multiple of state_every"):
        VioConfig(state_every=4)                   # landmark_every 6
    with pytest.raises(BackendError, match="state_every"):
        VioConfig(state_every=0)


def _landmark_flight(mode: str, speed_m_s: float = 0.05, seconds: float = 3.0, **vio) -> tuple[float, dict, list]:
    """Position RMSE (m) of landmarks-only VIO (no two-view factor; the IMU's white noise weighed 30× its density, so
    the tracks carry the motion) on the constant-twist flight. 150 static points 5–9 m around the start, and (mode
    "equal" / "weighted") 60 points 3–4 m away that rise at ``speed_m_s``: a slow moving object whose tracks pass the
    triangulation checks. Observations: true projections + 0.5 px noise, 450 px focal length. "weighted": the moving
    points' observations get sigma scale 10. Also returns how many reprojection factors took each sigma scale, and
    per landmark created (its frame, the states of the observations it entered with). ``vio``: VioConfig fields."""
    scene, s, cam = _setup(seconds, VioConfig(gyro_noise_scale=30.0, accel_noise_scale=30.0, **vio))
    rng = np.random.default_rng(0)
    ang, r = rng.uniform(-1.5, 2.5, 150), rng.uniform(5, 9, 150)
    static = np.c_[r * np.cos(ang), r * np.sin(ang), rng.uniform(-1.5, 1.5, 150)]
    ang, r = rng.uniform(-0.5, 1.5, 60), rng.uniform(3, 4, 60)
    moving = np.c_[r * np.cos(ang), r * np.sin(ang), rng.uniform(-1, 1, 60)]
    noise = np.random.default_rng(1)
    scales: dict = {}
    make = s._pix_noise

    def counted(scale):
        scales[scale] = scales.get(scale, 0) + 1
        return make(scale)

    s._pix_noise = counted
    created: list = []
    step = s._landmark_factors

    def recorded(k, cam_k, obs, ts, graph, values, stamps):
        n0 = graph.size()
        n = step(k, cam_k, obs, ts, graph, values, stamps)
        new = {key for key in values.keys() if gtsam.Symbol(key).chr() == ord("l")}
        for key in new:
            created.append((k, sorted(gtsam.Symbol(c).index() for i in range(n0, graph.size())
                                      for c in graph.at(i).keys() if key in graph.at(i).keys() and c != key)))
        return n

    s._landmark_factors = recorded
    for k in range(1, len(cam)):
        t = cam[k] * 1e-9
        T_wc = scene.pose(t) @ T_BC
        P = static if mode == "static" else np.vstack([static, moving + [0.0, 0.0, speed_m_s * t]])
        ids = np.r_[np.arange(150), 1000 + np.arange(len(P) - 150)]
        pc = (P - T_wc[:3, 3]) @ T_wc[:3, :3]
        ok = (pc[:, 2] > 0.5) & (np.abs(pc[:, 0] / pc[:, 2]) < 0.8) & (np.abs(pc[:, 1] / pc[:, 2]) < 0.6)
        xy = pc[ok, :2] / pc[ok, 2:] + noise.normal(0, 0.5 / 450, (ok.sum(), 2))
        scale = np.where(ids[ok] >= 1000, 10.0, 1.0) if mode == "weighted" else None
        s.add_frame(int(cam[k]), None, tracks=TrackObservations(ids[ok], xy, sigma_scale=scale))
    est = s.estimate()
    truth = np.array([scene.pose(t * 1e-9)[:3, 3] for t in est.t_ns])
    return float(np.sqrt(np.mean(np.sum((est.T_world_body[:, :3, 3] - truth) ** 2, axis=1)))), scales, created


def test_observations_with_a_larger_sigma_scale_weigh_less():
    """The mask as a factor weight (RunConfig.track_outside_sigma_scale): a slowly rising object's tracks pull the
    equal-weight estimate off (measured 0.143 m RMSE, 0.144 before session 46's landmark_new_obs, against 0.019 m
    with the static points alone); with sigma scale 10 on its observations (as outside a keep mask) 0.013 m. (With
    landmarks every 3rd frame, up to 10 observations, before session 41: 0.135 / 0.008 / 0.029 m.)"""
    static, _, _ = _landmark_flight("static")
    equal, eq_scales, _ = _landmark_flight("equal")
    weighted, w_scales, _ = _landmark_flight("weighted")
    assert static < 0.03 and equal > 0.1, (static, equal)
    assert weighted < 0.3 * equal and weighted < 0.05, (weighted, equal)
    assert set(eq_scales) == {1.0} and w_scales.get(10.0, 0) > 100     # the moving points' factors took scale 10


def test_new_landmarks_enter_with_at_most_landmark_new_obs_recent_observations():
    """landmark_new_obs: a waiting track keeps only its latest observations, so a new landmark's factors reach at
    most (landmark_new_obs - 1) × landmark_every frames back. With 20 (the default before session 46) the flight's
    landmarks enter with up to 5 observations reaching 24 frames back (measured); with 4, with 4 reaching 18 back,
    and the flight is tracked as well (measured RMSE 0.0164 against 0.0185 m)."""
    cfg = VioConfig()
    wide, _, made_wide = _landmark_flight("static", landmark_new_obs=20)
    narrow, _, made = _landmark_flight("static", landmark_new_obs=4)
    assert made and made_wide
    assert max(len(obs) for _, obs in made) == 4 and max(len(obs) for _, obs in made_wide) > 4
    assert all(obs[-1] == k and k - obs[0] <= 3 * cfg.landmark_every for k, obs in made)
    assert max(k - obs[0] for k, obs in made_wide) > 3 * cfg.landmark_every
    assert narrow < 0.03 and wide < 0.03, (narrow, wide)
    with pytest.raises(BackendError, match="landmark_new_obs"):
        VioConfig(landmark_new_obs=2)


def test_batched_triangulation_recovers_known_points_and_rejects_bad_ones():
    """Noise-free views of known points, grouped 3 and 5 views at a time: recovered to 1e-9 m; a point whose rays
    span under landmark_min_parallax_deg, one beyond landmark_depth_m and one with a 5 px wrong view: None."""
    _, s, _ = _setup(seconds=0.2)
    s._focal_px = 460.0
    rng = np.random.default_rng(3)
    T_wc = [np.eye(4) for _ in range(5)]
    for i, T in enumerate(T_wc):
        T[:3, :3] = so3_exp([0.0, 0.02 * i, 0.01 * i])
        T[:3, 3] = [0.15 * i, 0.02 * i, 0.0]

    def views(p, cams):
        pc = np.array([np.linalg.inv(T)[:3, :3] @ p + np.linalg.inv(T)[:3, 3] for T in cams])
        return pc[:, :2] / pc[:, 2:]

    pts = [np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(3, 6)]) for _ in range(6)]
    cams = [T_wc[:3] if j % 2 else T_wc for j in range(6)]                   # 3 and 5 views
    xys = [views(p, c) for p, c in zip(pts, cams)]
    close = [np.eye(4), np.eye(4), np.eye(4)]
    for i, T in enumerate(close):
        T[:3, 3] = [0.005 * i, 0.0, 0.0]
    far = np.array([0.0, 0.0, 60.0])
    wrong = views(pts[0], T_wc)
    wrong[2] += [5.0 / 460.0, 0.0]
    out = s._triangulate_many([np.array(c) for c in cams] + [np.array(close), np.array(T_wc), np.array(T_wc)],
                              xys + [views(pts[1], close), views(far, T_wc), wrong])
    for p, q in zip(pts, out[:6]):
        assert q is not None and np.linalg.norm(q - p) < 1e-9
    assert out[6] is None and out[7] is None and out[8] is None



def _still_imu(seed: int, vibration: float = 1.0):
    """3 s of 200 Hz IMU samples of a body at rest: white noise at the data's densities (× ``vibration``) on gravity."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, 3_000_000_001, 5_000_000, dtype=np.int64)
    rate = 200.0
    gyro = rng.normal(0, NOISE.gyro_noise_density * np.sqrt(rate) * vibration, (len(t), 3))
    accel = rng.normal(0, NOISE.accel_noise_density * np.sqrt(rate) * vibration, (len(t), 3)) + [0, 0, 9.81]
    return t, gyro, accel


def _still_started(sigmas: float, t, gyro, accel) -> VioSmoother:
    """A smoother with those samples, started from the still start at t = 0."""
    s = VioSmoother(VioConfig(zupt_imu_sigmas=sigmas), NOISE, T_BC)
    s.add_imu(t, gyro, accel)
    s.initialize_still(0)
    return s


@pytest.mark.parametrize("sigmas,vibration,expect", [(2.0, 1.0, 33), (0.0, 1.0, 0), (2.0, 20.0, 0)])
def test_imu_stillness_gives_zero_velocity_updates_exactly_while_still(sigmas, vibration, expect):
    """White noise at the data's densities for 2 s, then a turn: with zupt_imu_sigmas 2 the frames at 0.4–2.0 s
    (the 0.5 s span must be 80 % covered; 33 frames at 20 Hz) are still, none after; off or under a vibration of 20×
    the datasheet noise (a flying rotorcraft), none. The steady turn is caught by its mean rate."""
    t, gyro, accel = _still_imu(3, vibration)
    gyro[t > 2_000_000_000, 2] += 0.05             # a steady turn: after 0.5 s its variance is the noise's again
    s = _still_started(sigmas, t, gyro, accel)
    for k in range(1, 60):
        s.add_frame(k * 50_000_000, None)
    assert s.zupts == expect
    if expect:
        assert np.linalg.norm(s.estimate().velocity[8:41], axis=1).max() < 5e-3


def test_imu_stillness_ends_at_a_gentle_take_off():
    """Still for 2 s, then a constant horizontal acceleration of 0.12 m/s² (a gentle take-off). Its spread comes
    back to the noise's once the 0.5 s span is all motion, and the force's magnitude changes by 0.7 mm/s², so only
    the vector test against the predicted attitude's gravity sees it: zero-velocity updates on the 33 still frames
    (0.4–2.0 s) and on none of the 20 moving ones. The magnitude test of session 21 let 14 of them through (2.05,
    2.1 and 2.45–3.0 s), at true speeds up to 0.12 m/s: each update held the estimate below the 0.1 m/s cut-off."""
    t, gyro, accel = _still_imu(4)
    accel[t > 2_000_000_000, 0] += 0.12
    s = _still_started(2.0, t, gyro, accel)
    zupts = []
    for k in range(1, 61):
        before = s.zupts
        s.add_frame(k * 50_000_000, None)
        zupts.append(s.zupts > before)
    frames_s = np.arange(1, 61) * 0.05
    assert sum(zupts) == 33
    assert not any(z for z, f in zip(zupts, frames_s) if f > 2.0 + 1e-9)


@pytest.mark.parametrize("rot_sigma", [0.0, 1e-4])
def test_zero_rotation_factors_give_a_still_body_its_gyro_bias(rot_sigma):
    """A body at rest for 2.5 s whose gyro reads a bias of (2, -1, 3) mrad/s (white noise at the data's density),
    started with a bias off by 2 mrad/s on each axis (sigma 10 mrad/s), every frame stationary, no visual factor.
    The zero-velocity updates make the horizontal axes' bias observable through the tilt; the vertical axis's only
    the zero-rotation factors (``zupt_rot_sigma_rad``) reach: off, its error stays at the start's 2 mrad/s and the
    heading turns by 2 mrad/s × 2.5 s; on, the bias comes out of the still readings to 0.3 mrad/s and the heading
    stays within 0.01°."""
    t, gyro, accel = _still_imu(5)
    bias = np.array([0.002, -0.001, 0.003])
    s = VioSmoother(VioConfig(zupt_rot_sigma_rad=rot_sigma, zupt_imu_sigmas=0.0), NOISE, T_BC)
    s.add_imu(t, gyro + bias, accel)
    s.initialize(0, np.eye(4), np.zeros(3), bias + 0.002, np.zeros(3), gyro_bias_sigma=1e-2)
    for k in range(1, 51):
        s.add_frame(k * 50_000_000, None, stationary=True)
    est = s.estimate()
    assert s.zupts == 50
    err = np.abs(est.gyro_bias[-1] - bias)
    R = est.T_world_body[-1, :3, :3]
    heading_deg = np.degrees(abs(np.arctan2(R[1, 0], R[0, 0])))
    if rot_sigma:
        assert err.max() < 3e-4, err
        assert heading_deg < 0.01, heading_deg
    else:
        assert err[2] > 1.5e-3, err
        assert heading_deg > 0.2, heading_deg
    with pytest.raises(BackendError, match="zupt_rot_sigma_rad"):
        VioConfig(zupt_rot_sigma_rad=-1.0)


def test_a_new_window_starts_from_each_variables_own_marginal_covariance():
    """The diagonal window prior: every state and landmark carried into a new window gets the old window's marginal
    covariance of that variable (computed here one variable at a time from the old iSAM2, GTSAM's own
    marginalCovariance; the smoother takes the diagonal blocks of one joint marginal)."""
    scene, s, cam = _setup(2.5, VioConfig(window_s=1.0, gyro_noise_scale=30.0, accel_noise_scale=30.0))
    rng = np.random.default_rng(0)
    ang, r = rng.uniform(-1.5, 2.5, 150), rng.uniform(5, 9, 150)
    P = np.c_[r * np.cos(ang), r * np.sin(ang), rng.uniform(-1.5, 1.5, 150)]
    checked = []
    start = s._start_window

    def check(k, ts, nav, b, priors, landmarks=(), landmark_priors=()):
        isam = s._smoother._isam                    # still the old window
        for f in list(priors) + list(landmark_priors):
            key = f.keys()[0]
            want = isam.marginalCovariance(key)
            got = f.noiseModel().covariance()
            assert np.allclose(got, want, rtol=1e-6, atol=1e-9 * np.abs(want).max()), gtsam.Symbol(key)
            checked.append(key)
        return start(k, ts, nav, b, priors, landmarks, landmark_priors)

    s._start_window = check
    noise = np.random.default_rng(1)
    for k in range(1, len(cam)):
        T_wc = scene.pose(cam[k] * 1e-9) @ T_BC
        pc = (P - T_wc[:3, 3]) @ T_wc[:3, :3]
        ok = (pc[:, 2] > 0.5) & (np.abs(pc[:, 0] / pc[:, 2]) < 0.8) & (np.abs(pc[:, 1] / pc[:, 2]) < 0.6)
        xy = pc[ok, :2] / pc[ok, 2:] + noise.normal(0, 0.5 / 450, (ok.sum(), 2))
        s.add_frame(int(cam[k]), None, tracks=TrackObservations(np.arange(150)[ok], xy))
        if s._pending is not None and k + 1 < len(cam):   # a window ended here and opens at the next frame:
            assert s.predict_T_cam0_cam1(int(cam[k - 1]), int(cam[k + 1])) is None      # earlier states are gone
            assert s.predict_T_cam0_cam1(int(cam[k]), int(cam[k + 1])) is not None
        assert len(s._retired) <= 1                         # an old window is freed within a few frames
    n_landmarks = sum(1 for key in checked if chr(gtsam.Symbol(key).chr()) == "l")
    assert len(checked) >= 2 * 3 + 20 and n_landmarks >= 20 and s.resets == 0
    est = s.estimate()
    truth = np.array([scene.pose(t * 1e-9)[:3, 3] for t in est.t_ns])
    assert len(est) == len(cam) and np.abs(est.T_world_body[:, :3, 3] - truth).max() < 0.05


def test_a_failed_window_restarts_from_the_prediction_and_keeps_every_state():
    """A window whose update fails, and whose QR re-solve fails too, restarts from the IMU prediction (one reset):
    the states of the broken window keep their values from when they were newest, and the run goes on."""
    scene, s, cam = _setup(2.0)

    for k in range(1, len(cam)):
        if k == 20:
            newest = dict(s._newest)
            s._smoother = _BrokenWindow()
        s.add_frame(int(cam[k]), _true_constraint(scene, cam[k - 1], cam[k]))
    est = s.estimate()
    assert s.resets == 1 and len(est) == len(cam) and sorted(newest) == list(range(20))
    for i in range(20):                    # the broken window's states: their values when they were newest
        assert np.array_equal(est.T_world_body[i], newest[i][0]) and np.array_equal(est.velocity[i], newest[i][1])
    err = [np.linalg.norm(est.T_world_body[k, :3, 3] - scene.pose(t * 1e-9)[:3, 3]) for k, t in enumerate(cam)]
    assert max(err) < 0.02, max(err)


def test_a_window_that_fails_between_states_restarts_at_its_last_state():
    """state_every 3, 0.7 s windows: the first window ends at state 15 (the first state at or after 0.7 s) and the
    next window is prepared at frame 16, between states. A window that fails there (and whose QR re-solve fails
    too) restarts at state 15 from its value: one reset, every frame keeps a pose, the states of the broken window
    their values from when they were newest, and the frames after it go on from state 15."""
    scene, s, cam = _setup(2.0, VioConfig(window_s=0.7, state_every=3, bias_every=3))

    for k in range(1, len(cam)):
        if k == 16:
            assert s._rewindow_due is not None and s._rewindow_due[0] == 15
            newest = dict(s._newest)
            s._smoother = _BrokenWindow()
        ref = k - (k - 1) % 3 - 1
        s.add_frame(int(cam[k]), _true_constraint_from(scene, cam[ref], cam[k]))
    est = s.estimate()
    assert s.resets == 1 and len(est) == len(cam) and sorted(newest) == [0, 3, 6, 9, 12, 15]
    for i in (0, 3, 6, 9, 12):             # the broken window's states: their values when they were newest
        assert np.array_equal(est.T_world_body[i], newest[i][0]) and np.array_equal(est.velocity[i], newest[i][1])
    err = [np.linalg.norm(est.T_world_body[k, :3, 3] - scene.pose(t * 1e-9)[:3, 3]) for k, t in enumerate(cam)]
    assert max(err) < 0.02, max(err)
