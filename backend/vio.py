"""Visual-inertial smoother: IMU factor chain + two-view (essential-matrix) constraints, GTSAM iSAM2.

State per camera frame k: body pose ``X(k)`` (T_world_body), velocity ``V(k)`` and a camera pose ``C(k)``
(T_world_cam) tied to ``X(k)`` by a fixed, tight ``BetweenFactorPose3(T_body_cam)`` (so the essential-matrix
factor, which acts on Pose3 keys, sees camera poses exactly, lever arm included); an IMU bias ``B(i)`` per
``bias_every`` frames (frame i starts a bias block; 1 = a bias per frame). Between consecutive frames: an
``ImuFactor`` with the bias of the earlier frame's block, and where a new block starts a
``BetweenFactorConstantBias`` from the previous block's bias (random walk, sigma σ_rw·√Δt over the block) and,
when the frontend produced a usable two-view result, an ``EssentialMatrixConstraint`` on ``C(k-1), C(k)`` built
from ``R_cam0_cam1`` and the unit direction ``t_dir_cam0`` (``T_cam0_cam1`` up to scale), with a Huber-robust
diagonal noise [rotation (3), direction (2)] whose sigmas scale as ``√(ref_inliers / n_inliers)``. Before it
enters the graph a two-view result is gated against the IMU-predicted relative camera pose (gyro over one frame
is far more precise than any two-view rotation); rejected, missing or weak results add no visual factor and
count as ``tracking_failures`` — the run never stops for them. A result without a translation direction
(``t_dir_cam0=None``: too little parallax) adds a rotation-only relative-pose factor instead.

Landmarks (``VioConfig.landmarks``, default on): feature tracks (``TrackObservations``; the pipeline feeds KLT
tracks, ``frontend/tracking.py``) become 3-D points ``L(j)`` with Huber-robust ``GenericProjectionFactorCal3_S2``
reprojection factors on ``C(k)`` every ``landmark_every`` frames, once a track has ``landmark_min_obs`` observations
with enough parallax; a landmark enters with at most its track's latest ``landmark_new_obs`` observations (how far
back a landmark frame's update reaches into the Bayes tree) and takes at most ``landmark_max_obs`` in all (bounded
cliques).

Smoothers (``VioConfig.smoother``):
- ``"windowed"`` (default): iSAM2 over a window of ``window_s`` seconds, restarted from its newest state and live
  landmarks with priors (``window_prior``): the cost per frame stays bounded over any sequence length. A restart's
  work is spread over three frames: the priors' marginal covariances (one joint marginal of the variables carried
  over) at the frame that ends the window, the new iSAM2 at the next, and the old one is freed at the next frame
  without landmark work (freeing it takes 6-12 ms).
- ``"isam2"``: iSAM2 over the whole trajectory, no marginalisation (cost grows with the sequence).
- ``"fixed_lag"``: GTSAM ``IncrementalFixedLagSmoother`` with lag ``lag_s``; states that leave the
  window keep their last smoothed value. Less accurate here: the direction factor is very nonlinear at
  frame-to-frame baselines of a few centimetres and marginals freeze its linearisation.
Factorisation (``VioConfig.factorization``): Cholesky by default (half the time of QR per frame). Cholesky squares
condition numbers and can raise IndeterminantLinearSystem (weakly observed global position/yaw next to
5e10-information bias links); the iSAM2 window is then solved again with QR, every factor kept, and goes on with QR
until the next window (``refactorizations``). Should QR fail too (or the fixed-lag smoother fail), the window
restarts from the IMU prediction (``resets``).

IMU noise: the data's densities (EuRoC ``sensor.yaml``) times ``gyro_noise_scale`` / ``accel_noise_scale`` and
the walks times ``gyro_walk_scale`` / ``accel_walk_scale`` (all 1 by default: inflating the white noise 20×/40×,
to what V1_01's in-flight vibration measures, made the V1_01 replay worse: 0.57 m instead of 0.19 m).

Use::

    s = VioSmoother(VioConfig(), noise, T_body_cam)
    s.add_imu(t_ns, gyro, accel)                 # any time, any chunking, increasing times
    s.initialize(t0, T_world_body, v, bg, ba)    # or s.initialize_still(t0) once the IMU covers the still span
    for each later frame: s.add_frame(t_ns, TwoViewConstraint(R, t_dir, n_inliers) or None)
    est = s.estimate()                           # NavStateArrays; s.tracking_failures, s.frame_ms
"""

from __future__ import annotations

import bisect
import collections
import dataclasses
import logging
import time
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, C, L, V, X

from backend.errors import BackendError
from backend.imu import (DEFAULT_MAX_GAP_NS, ImuNoiseDensities, ImuSamples, NavStateArrays, bias, check_pose,
                         bias_between_sigmas, integrate, make_params, navstate)
from backend.imu_only import still_start

log = logging.getLogger(__name__)

ROTATION_ONLY_TRANSLATION_SIGMA_M = 1e3  # translation sigma of a rotation-only two-view factor (no information)
STILL_ROT_TRANSLATION_SIGMA_M = 1.0      # translation sigma of the zero-rotation factor (the velocity prior and the
                                         #   IMU factor hold the position of a still body)


@dataclass(frozen=True)
class VioConfig:
    """Settings of :class:`VioSmoother`."""

    smoother: str = "windowed"            # "windowed": iSAM2 over a window of window_s seconds, restarted from its
                                          #   newest state and live landmarks with their marginal covariances as
                                          #   priors (cost bounded, no fill-in from marginalising landmarks);
                                          #   "isam2": incremental smoothing of the whole trajectory (no marginalisation);
                                          #   "fixed_lag": GTSAM IncrementalFixedLagSmoother with lag_s (see module doc)
    lag_s: float = 2.0                    # fixed_lag: window of the smoother, seconds (isam2: unused)
    window_s: float = 8.0                 # windowed: length of one iSAM2 window, seconds. 12 (session 40, learned
                                          #   mask): better on all ten validation replays 230-239 (median 0.058 vs
                                          #   0.069 m; the full image gains as much), worse on the 20 s synthetic
                                          #   validation seeds 200-209 (median 0.042 vs 0.036 m; +36-47 mm on three
                                          #   with 4 moving objects): not default
    window_prior: str = "diagonal"        # windowed: what a new window starts from: "joint" (the old window
                                          #   marginalised onto the newest state and live landmarks, correlations
                                          #   kept) | "diagonal" (each variable's marginal covariance on its own).
                                          #   Validation replays 200-204, learned mask (session 34): joint
                                          #   0.068/0.070/0.048/0.065/0.077 vs diagonal 0.066/0.067/0.066/0.064/0.080
    window_marginals: str = "joint"       # windowed, diagonal prior: the marginal covariances of the variables carried
                                          #   over: "joint" (the diagonal blocks of one joint marginal of them all:
                                          #   2-12 ms a restart on the V1_01 replay) | "each" (GTSAM's
                                          #   marginalCovariance per variable, as before session 39: the same
                                          #   covariances to ~1e-10 relative, 10-250 ms a restart)
    factorization: str = "CHOLESKY"       # iSAM2 factorisation: "CHOLESKY" (half the time of QR per frame on the
                                          #   validation replay, same trajectory, no reset there) or "QR" (more
                                          #   robust on near-singular systems; a failure restarts the window)
    rot_sigma_rad: float = 0.02           # two-view rotation sigma (per axis) at ref_inliers inliers
    dir_sigma_rad: float = 0.05           # two-view translation-direction sigma (per tangent axis) at ref_inliers
    ref_inliers: int = 100                # inlier count at which the two sigmas above apply (sigma ∝ √(ref/n) below it)
    max_sigma_scale: float = 4.0          # cap on √(ref/n) (few inliers never make a constraint vanish)
    min_inliers: int = 12                 # fewer inliers → no visual factor for that frame (a tracking failure)
    robust_kernel: str = "geman_mcclure"  # robust loss of the two-view factor: huber | cauchy | geman_mcclure | tukey
                                          #   (redescending: the long tail of two-view directions must not add up)
    huber_k: float = 1.0                  # threshold (in sigmas) of that loss
    gate_rot_rad: float = 0.15            # reject a two-view rotation further than this from the IMU-predicted one
    gate_dir_rad: float = 0.7             # reject a direction further than this from the IMU-predicted one
    gate_min_translation_m: float = 0.005 # the direction gate applies only above this predicted camera motion
    ref_parallax_px: float = 10.0         # parallax at which dir_sigma_rad applies: direction sigma ∝ ref/parallax
                                          #   (the direction of a 1 px-parallax pair is barely constrained)
    max_parallax_scale: float = 10.0      # cap on ref_parallax_px / parallax
    direction_only_rot_sigma_rad: float = 0.5  # rotation sigma of a direction-only constraint (no rotation information)
    zupt_sigma_m_s: float = 0.01          # zero-velocity update: velocity prior sigma when a frame is stationary
    zupt_rot_sigma_rad: float = 0.0       # … and, if > 0, a zero-rotation factor (body pose k-1 → k, this sigma per
                                          #   axis, translation loose: 1 m) on the same frames: a still body does not
                                          #   turn either, which ties the gyro bias to the still frames' own gyro
                                          #   readings (as OpenVINS' zero-velocity update and Kimera-VIO's
                                          #   no-motion factor, noMotionRotationSigma 1e-4); 0 = off. 1e-4 on
                                          #   validation replays 200-205, learned mask (session 35): worse on 5 of 6
                                          #   (0.0681 / 0.0657 / 0.0689 / 0.0646 / 0.0804 / 0.0619 vs 0.0662 /
                                          #   0.0666 / 0.0661 / 0.0643 / 0.0799 / 0.0591 m): not default
    zupt_max_speed_m_s: float = 0.1       # … applied only while the predicted speed is below this
    zupt_imu_sigmas: float = 2.0          # > 0: a frame is also stationary when, over the last zupt_imu_window_s, every
                                          #   gyro and accel axis varies (std) by less than this many white-noise sigmas
                                          #   (noise density · √rate): the IMU alone says "still", whatever moves in
                                          #   the image (V1_01's real IMU never comes below 3.6); 0 = off. Chosen on
                                          #   validation seeds 200-202 (docs/results-history.md "Zero-velocity updates
                                          #   from the IMU")
    zupt_imu_window_s: float = 0.5        # … the span of IMU samples that test looks at; a still body also turns slower
    zupt_imu_max_rate_rad_s: float = 0.01 #   than this (mean gyro − bias estimate: a steady turn has little variance)
    zupt_imu_max_accel_m_s2: float = 0.1  #   and the newest frame interval's mean specific force is within this of the
                                          #   gravity vector the predicted attitude expects (a magnitude test over the
                                          #   span, before session 22, let gentle take-offs through for 3 frames)
    extrinsic_sigma: float = 1e-4         # sigma (rad, m) of the fixed body→camera link X(k)–C(k)
    init_rot_sigma_rad: float = 1e-3      # prior on the first orientation
    init_pos_sigma_m: float = 1e-3        # prior on the first position
    init_vel_sigma_m_s: float = 1e-2      # prior on the first velocity
    init_gyro_bias_sigma: float = 1e-3    # prior on the first gyroscope bias, rad/s (1e-2, Kimera-VIO's: validation
                                          #   replays 200-209, learned mask, median 0.0673 vs 0.0676 m, session 35)
    init_accel_bias_sigma: float = 5e-2   # prior on the first accelerometer bias, m/s²
    still_s: float = 1.0                  # still interval used by initialize_still, seconds
    still_average: str = "mean"           # a still start's gyro bias and gravity direction: "mean" over every IMU
                                          #   sample of the still span, or "median" of its 0.1 s block means (robust
                                          #   to the motion at the end of a span found in the IMU; backend.imu_only).
                                          #   median on validation replays 200-209, learned mask (session 35): better
                                          #   on 8, median 0.0672 vs 0.0676 m (with init_gyro_bias_sigma 1e-2 too:
                                          #   better on 9, 0.0669), short of the 3 mm asked: not default
    reset_rot_sigma_rad: float = 1e-2     # prior on the orientation when the window is restarted after a failure
    reset_pos_sigma_m: float = 1e-2       # prior on the position at a restart
    reset_vel_sigma_m_s: float = 5e-2     # prior on the velocity at a restart
    relinearize_threshold: float = 0.1    # iSAM2 relinearisation threshold (GTSAM's default; 1e-3 with landmarks
                                          #   relinearised hundreds of variables at once: 20-40 ms spikes)
    relinearize_skip: int = 1             # iSAM2: check for relinearisation every this many updates (every update:
                                          #   a few variables at a time instead of a burst every 10th frame)
    partial_relinearization_check: bool = True  # iSAM2: check only the variables the update touched (cheaper)
    wildfire_threshold: float = 0.001     # iSAM2 back-substitution stops where the solution changes by less than this
                                          #   (GTSAM's default). 0.01 (session 43): p99 4-13 % lower on the recorded
                                          #   V1_01 calls; validation replays 230-239, learned mask: median 0.0433 vs
                                          #   0.0427 m, none worse by > 1 mm; whole runs of replay 230 in turn, p99
                                          #   15.70 / 15.44 / 14.59 vs 17.54 / 15.55 / 15.37 ms (0.1 ms in the median,
                                          #   0.8 asked): not default
    extra_iterations: int = 0             # extra iSAM2 iterations (empty updates) after each frame
    max_imu_gap_ns: int = DEFAULT_MAX_GAP_NS  # an IMU spacing above this between two frames is an error
    gyro_noise_scale: float = 1.0         # the gyroscope white-noise density is multiplied by this
    accel_noise_scale: float = 1.0        # the accelerometer white-noise density is multiplied by this
    gyro_walk_scale: float = 1.0          # the gyroscope bias random walk is multiplied by this
    accel_walk_scale: float = 1.0         # the accelerometer bias random walk is multiplied by this
    landmarks: bool = True                # projection factors on feature tracks (3-D landmarks, as Kimera-VIO / OKVIS)
                                          #   beside the two-view factors; they carry the scale and tie far frames
    pixel_sigma_px: float = 1.0           # landmark reprojection sigma, pixels
    landmark_huber_k: float = 1.345       # Huber threshold of the reprojection factors, in sigmas
    landmark_min_obs: int = 3             # a track is triangulated once it has this many observations in the window
    landmark_min_parallax_deg: float = 1.0   # … and its first and last rays differ by at least this angle
    landmark_max_reproj_px: float = 2.0   # … and it reprojects within this into every observing frame
    landmark_depth_m: tuple = (0.2, 40.0) # … at a depth in this range in every observing frame
    landmark_gate_px: float = 10.0        # a new observation of a landmark further than this from its prediction is
                                          #   dropped (and ends the track's landmark)
    landmark_every: int = 6               # landmark observations enter the graph every this many frames (3.3 Hz for
                                          #   a 20 Hz camera; tracks are followed through every frame)
    landmark_max_obs: int = 20            # a landmark takes at most this many observations (with landmark_every 6:
                                          #   6 s of a track); a track that goes on starts a new one (KLT tracks
                                          #   last hundreds of frames: one landmark over them all ties every state
                                          #   it saw into one dense clique). 6 / 20 instead of 3 / 10 (session 41,
                                          #   README "Longer landmarks"): validation replays 230-239, learned mask,
                                          #   better on 10 of 10 (median 0.043 vs 0.069 m); synthetic validation
                                          #   seeds 200-209 median 0.027 vs 0.036 m; backend p99 no higher
                                          #   (3 / 30: as accurate on two probes, p99 +5 ms)
    landmark_new_obs: int = 6             # a track that becomes a landmark enters with at most its latest this many
                                          #   observations (older ones are dropped while it waits; landmark_max_obs
                                          #   caps it). Its oldest observation sets how far back the update must
                                          #   re-eliminate the Bayes tree: on the recorded calls of validation
                                          #   replay 230 the landmark frames' update took 1.5 ms in the median when
                                          #   no new factor reached beyond 12 frames back, 4.6 ms at 49-96 frames.
                                          #   6 instead of 20 (session 46, rule N, README "New landmarks from their
                                          #   recent observations"): validation replays 230-239, learned mask,
                                          #   median 0.0382 vs 0.0425 m (worse by > 5 mm on 1 of 10); synthetic
                                          #   validation seeds 200-209 median 0.0305 vs 0.0276 m; whole runs of
                                          #   replay 230 in turn, backend p99 14.58 vs 18.18 ms in the median
    max_landmarks: int = 60               # at most this many landmarks are tracked at once … (validation replay,
                                          #   full image: 120 → 0.137 m ATE, 60 ms backend p99 with QR; 60 →
                                          #   0.116 m, 20 ms with QR, 12 ms with Cholesky; 40 → 0.24 m, a reset)
    bias_every: int = 6                   # frames per IMU-bias variable: the bias is one variable over each block of
                                          #   this many frames (counted from the window's first state), a random
                                          #   walk between blocks (as keyframe-based VIO keeps a bias per keyframe);
                                          #   1 = a bias per frame (before session 44). 6 instead of 1 (session 44,
                                          #   rule B06): validation replays 230-239, learned mask, median 0.0425 vs
                                          #   0.0427 m (-0.4 to +0.2 mm each); synthetic validation seeds 200-209
                                          #   median 0.0276 vs 0.0265 m; whole runs of replay 230 in turn, backend
                                          #   p99 16.60 / 16.24 / 19.31 vs 16.84 / 18.29 / 18.30 ms (a slow hour)
    state_every: int = 1                  # frames per smoother state: only every this-th frame (counted from the
                                          #   first) gets a pose, velocity and camera variable; the IMU is
                                          #   preintegrated from one state to the next, and a frame between states
                                          #   takes its pose from its state's smoothed value and the IMU (keyframe
                                          #   states, as OKVIS and Kimera-VIO keep). Two-view results count on
                                          #   states only (landmark_every must be a multiple of it); 1 = a state
                                          #   per frame. 6 (session 45, rule S06): backend median 0.4 instead of
                                          #   2.4 ms a frame, but the landmark frames' iSAM2 update is as slow
                                          #   (3.1 vs 2.9 ms median) and validation replays 230-239, learned mask,
                                          #   median 0.0480 vs 0.0425 m (worse by > 5 mm on 3 of 10): not default
    max_new_landmarks: int = 25           # … and at most this many created per keyframe (longest tracks first;
                                          #   15 starved the ramp-in of a 3 s fisheye test sequence: it diverged)

    def __post_init__(self) -> None:
        if not self.lag_s > 0:
            raise BackendError(f"VioConfig.lag_s must be > 0, got {self.lag_s}")
        for name in ("rot_sigma_rad", "dir_sigma_rad", "extrinsic_sigma", "huber_k", "max_sigma_scale",
                     "gate_rot_rad", "gate_dir_rad", "gyro_noise_scale", "accel_noise_scale", "gyro_walk_scale",
                     "accel_walk_scale"):
            if not getattr(self, name) > 0:
                raise BackendError(f"VioConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("wildfire_threshold", "zupt_rot_sigma_rad"):
            if not getattr(self, name) >= 0:
                raise BackendError(f"VioConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.still_average not in ("mean", "median"):
            raise BackendError(f"VioConfig.still_average must be mean or median, got {self.still_average!r}")
        if self.robust_kernel not in ("huber", "cauchy", "geman_mcclure", "tukey"):
            raise BackendError(f"VioConfig.robust_kernel must be huber, cauchy, geman_mcclure or tukey, "
                               f"got {self.robust_kernel!r}")
        if self.smoother not in ("windowed", "isam2", "fixed_lag"):
            raise BackendError(f"VioConfig.smoother must be 'windowed', 'isam2' or 'fixed_lag', got {self.smoother!r}")
        if self.window_marginals not in ("joint", "each"):
            raise BackendError(f"VioConfig.window_marginals must be 'joint' or 'each', got {self.window_marginals!r}")
        if self.window_prior not in ("joint", "diagonal"):
            raise BackendError(f"VioConfig.window_prior must be 'joint' or 'diagonal', got {self.window_prior!r}")
        if not self.window_s > 0:
            raise BackendError(f"VioConfig.window_s must be > 0, got {self.window_s}")
        if self.factorization not in ("QR", "CHOLESKY"):
            raise BackendError(f"VioConfig.factorization must be 'QR' or 'CHOLESKY', got {self.factorization!r}")
        if self.landmarks and not (self.pixel_sigma_px > 0 and self.landmark_min_obs >= 2):
            raise BackendError("VioConfig.pixel_sigma_px must be > 0 and landmark_min_obs >= 2")
        if self.landmarks and self.landmark_new_obs < self.landmark_min_obs:
            raise BackendError(f"VioConfig.landmark_new_obs ({self.landmark_new_obs}) must be >= landmark_min_obs "
                               f"({self.landmark_min_obs}): no track could become a landmark")
        if self.bias_every < 1:
            raise BackendError(f"VioConfig.bias_every must be >= 1, got {self.bias_every}")
        if self.state_every < 1:
            raise BackendError(f"VioConfig.state_every must be >= 1, got {self.state_every}")
        if self.landmarks and max(self.landmark_every, 1) % self.state_every:
            raise BackendError(f"VioConfig.landmark_every ({self.landmark_every}) must be a multiple of state_every "
                               f"({self.state_every}): landmarks are observed on states")
        if self.ref_inliers < 1 or self.min_inliers < 0:
            raise BackendError("VioConfig.ref_inliers must be >= 1 and min_inliers >= 0")


@dataclass(frozen=True)
class TwoViewConstraint:
    """Two-view result between an earlier frame (cam0: the previous frame, or the keyframe at ``ref_t_ns``)
    and the frame being added (cam1)."""

    R_cam0_cam1: np.ndarray             # 3×3 rotation of cam1 in cam0
    t_dir_cam0: np.ndarray | None       # (3,) unit direction of cam1's origin in cam0; None = unobservable
                                        #   (low parallax): a rotation-only factor is added instead
    n_inliers: int                      # RANSAC inlier count (sets the constraint's sigma)
    ref_t_ns: int | None = None         # time of the cam0 frame (an earlier state); None = the previous frame
    parallax_px: float | None = None    # rotation-compensated median parallax of the inliers (px); None = unknown
    direction_only: bool = False        # R_cam0_cam1 is the smoother's own prediction (IMU-aided two-view): the
                                        #   factor constrains the direction only (rotation sigma direction_only_rot_sigma_rad)


@dataclass(frozen=True)
class TrackObservations:
    """Feature-track observations of one frame, in normalised (undistorted, z = 1) camera coordinates."""

    track_id: np.ndarray               # (M,) int64 track ids (a track = one scene point followed across frames)
    xy_norm: np.ndarray                # (M,2) observations in the frame being added
    sigma_scale: np.ndarray | None = None  # (M,) factor on VioConfig.pixel_sigma_px per observation (None: all 1)


class VioSmoother:
    """Fixed-lag visual-inertial smoother (see the module docstring)."""

    def __init__(self, config: VioConfig, noise: ImuNoiseDensities, T_body_cam: np.ndarray,
                 T_body_imu: np.ndarray | None = None, focal_px: float = 450.0):
        self.config = config
        self._focal_px = float(focal_px)     # converts pixel sigmas/gates into normalised coordinates
        self._Kn = gtsam.Cal3_S2(1.0, 1.0, 0.0, 0.0, 0.0)
        self._pix_noises: dict[float, gtsam.noiseModel.Base] = {}   # sigma scale → robust reprojection noise
        self._tracks: dict[int, list] = {}    # track id → [(state number, xy_norm (2,), sigma scale)] not yet in the
                                              #   graph
        self._lm: dict[int, tuple] = {}       # track id → (landmark number, time (s) it was last observed,
                                              #   observations in the graph)
        self._n_lm = 0
        self._lm_point: dict[int, np.ndarray] = {}   # landmark number → its estimate, cached within one frame
        self.landmark_factors = 0             # reprojection factors added
        self.landmarks_created = 0
        self.noise = noise = dataclasses.replace(
            noise, gyro_noise_density=noise.gyro_noise_density * config.gyro_noise_scale,
            accel_noise_density=noise.accel_noise_density * config.accel_noise_scale,
            gyro_random_walk=noise.gyro_random_walk * config.gyro_walk_scale,
            accel_random_walk=noise.accel_random_walk * config.accel_walk_scale)
        self._T_bc = gtsam.Pose3(check_pose(T_body_cam, "T_body_cam"))
        self._R_body_imu = np.eye(3) if T_body_imu is None else np.asarray(T_body_imu, float)[:3, :3]
        params = make_params(noise, T_body_imu)
        self._pim = gtsam.PreintegratedImuMeasurements(params, gtsam.imuBias.ConstantBias())   # newest state → frame
        self._pim_pred = gtsam.PreintegratedImuMeasurements(params, gtsam.imuBias.ConstantBias())  # predictions
        self._isam_params = _isam2_params(config, config.factorization)
        self._qr_params = _isam2_params(config, "QR")   # what a failed Cholesky window is solved again with
        self._fixed_lag = config.smoother == "fixed_lag"
        self._smoother = self._new_smoother()
        self._link_noise = gtsam.noiseModel.Isotropic.Sigma(6, config.extrinsic_sigma)
        self._still_rot_noise = None if not config.zupt_rot_sigma_rad > 0 else gtsam.noiseModel.Diagonal.Sigmas(
            np.array([config.zupt_rot_sigma_rad] * 3 + [STILL_ROT_TRANSLATION_SIGMA_M] * 3))
        kernels = {"huber": gtsam.noiseModel.mEstimator.Huber, "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
                   "geman_mcclure": gtsam.noiseModel.mEstimator.GemanMcClure,
                   "tukey": gtsam.noiseModel.mEstimator.Tukey}
        self._huber = kernels[config.robust_kernel].Create(config.huber_k)
        self._imu_t = np.zeros(0, dtype=np.int64)
        self._imu_g = np.zeros((0, 3))
        self._imu_a = np.zeros((0, 3))
        self._t: list[int] = []               # state times, index = state number
        self._done: dict[int, tuple] = {}     # state number → (pose 4×4, v, bg, ba) once it left the window
        self._done_values: list[tuple] = []   # (first, end, gtsam.Values): states first..end-1 left a window with
                                              #   these last smoothed values (read out when the estimate is asked for)
        self._retired: list = []              # (state number, old window): freed at the next frame without landmark
                                              #   work (freeing an 8 s iSAM2 takes 6-12 ms: not on top of a restart or
                                              #   a keyframe), or landmark_every + 2 frames later at the latest
        self._rewindow_due: tuple | None = None   # (state number, nav, bias, ts) of a window end whose new window
                                                  #   the next frame prepares (state_every > 1: a frame between states)
        self._pending: tuple | None = None    # (state number, ts, nav, bias, open): a new window that open() starts
                                              #   at the next frame. A restart's marginals are taken at the frame that
                                              #   ends a window, its priors and new iSAM2 are built at the next (its
                                              #   work split over two frames; the same windows, the same values)
        self._oldest = 0                      # first state number still inside the window
        self._t0_ns = 0                       # time origin of the smoother's float timestamps
        self._last: tuple | None = None       # latest (NavState, bias) estimate of the newest state
        self.tracking_failures = 0            # frames added without a visual factor (any reason)
        self.no_visual: dict[str, int] = {}   # frames without a visual factor, by reason (low_parallax,
                                              #   too_few_inliers, gated, no_result)
        self._reason = "no_result"
        self.gated_out = 0                    # of those, two-view results rejected by the IMU gate
        self.resets = 0                       # numerical failures of the smoother (window restarted)
        self.refactorizations = 0             # Cholesky failures solved again with QR (nothing lost, no reset)
        self.zupts = 0                        # frames that received a zero-velocity update
        self._imu_stats: collections.deque = collections.deque()   # (t_prev, t_ns, n, Σx, Σx²) per frame interval
        self._window_t0 = 0.0                 # start time (s) of the current window
        self._newest: dict[int, tuple] = {}   # state number → its value right after it was added
        self.frame_ms: list[float] = []       # wall time of each add_frame, ms
        self._between: dict[int, tuple] = {}  # frame number of a frame between states (state_every > 1) → (its
                                              #   state's number, the IMU preintegrated from that state to it)
        self._anchor: tuple | None = None     # (number, NavState, bias) of the newest state, the IMU's start
        self._bias_of: dict[int, int] = {}    # state number → the state number whose B(.) is its IMU bias (the first
                                              #   frame of its bias block)

    # ------------------------------------------------------------------------------------- input
    def add_imu(self, t_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> None:
        """Append IMU samples (IMU frame): t_ns (N,) int64 increasing, gyro (N,3) rad/s, accel (N,3) m/s²."""
        s = ImuSamples(np.asarray(t_ns), gyro, accel)
        if len(s) == 0:
            return
        if len(self._imu_t) and s.t_ns[0] <= self._imu_t[-1]:
            raise BackendError(f"IMU samples out of order: {s.t_ns[0]} after {self._imu_t[-1]}")
        self._imu_t = np.concatenate([self._imu_t, s.t_ns])
        self._imu_g = np.concatenate([self._imu_g, s.gyro_rad_s])
        self._imu_a = np.concatenate([self._imu_a, s.accel_m_s2])

    def initialize(self, t_ns: int, T_world_body: np.ndarray, v_world: np.ndarray, gyro_bias: np.ndarray,
                   accel_bias: np.ndarray, *, rot_sigma_rad: float | None = None, vel_sigma_m_s: float | None = None,
                   gyro_bias_sigma: float | None = None) -> None:
        """First state (e.g. the first ground-truth state) at the first camera frame ``t_ns``. The three sigmas
        override the config's ``init_*`` priors (a start from a moving alignment is less certain)."""
        if self._t:
            raise BackendError("VioSmoother is already initialised")
        cfg = self.config
        x = navstate(check_pose(T_world_body, "initial T_world_body"), v_world)
        b = bias(gyro_bias, accel_bias)
        graph = gtsam.NonlinearFactorGraph()
        rot_sig = cfg.init_rot_sigma_rad if rot_sigma_rad is None else rot_sigma_rad
        sig = np.array([rot_sig] * 3 + [cfg.init_pos_sigma_m] * 3)
        graph.add(gtsam.PriorFactorPose3(X(0), x.pose(), gtsam.noiseModel.Diagonal.Sigmas(sig)))
        graph.add(gtsam.PriorFactorVector(V(0), x.velocity(), gtsam.noiseModel.Isotropic.Sigma(
            3, cfg.init_vel_sigma_m_s if vel_sigma_m_s is None else vel_sigma_m_s)))
        bsig = np.array([cfg.init_accel_bias_sigma] * 3 +
                        [cfg.init_gyro_bias_sigma if gyro_bias_sigma is None else gyro_bias_sigma] * 3)
        graph.add(gtsam.PriorFactorConstantBias(B(0), b, gtsam.noiseModel.Diagonal.Sigmas(bsig)))
        graph.add(gtsam.BetweenFactorPose3(X(0), C(0), self._T_bc, self._link_noise))
        values = gtsam.Values()
        values.insert(X(0), x.pose())
        values.insert(V(0), x.velocity())
        values.insert(B(0), b)
        values.insert(C(0), x.pose().compose(self._T_bc))
        self._t0_ns = int(t_ns)
        self._t.append(int(t_ns))
        stamps = {X(0): 0.0, V(0): 0.0, B(0): 0.0, C(0): 0.0}
        self._smoother.update(graph, values, stamps)
        self._bias_of[0] = 0
        self._last = (x, b)
        self._newest[0] = _state_arrays(x, b)

    def initialize_still(self, t_ns: int) -> None:
        """First state from a still start over ``[t_ns, t_ns + still_s]`` (IMU must already cover it):
        gravity direction from the mean specific force, yaw 0, position 0, zero velocity and biases."""
        s = still_start(self._samples(), int(t_ns), self.config.still_s, self.noise.gravity_m_s2,
                        average=self.config.still_average)
        self.initialize(s.t_ns, s.T_world_body, s.v_world, s.gyro_bias, s.accel_bias)

    def add_frame(self, t_ns: int, two_view: TwoViewConstraint | None, stationary: bool = False,
                  tracks: TrackObservations | None = None, no_view_reason: str = "no_result") -> None:
        """A new camera frame at ``t_ns``; ``two_view`` relates an earlier frame (by default the previous one)
        to this one (None = no result, for ``no_view_reason``). ``stationary``: the images show no parallax since
        the previous frame; a zero-velocity update is added if the predicted speed is below ``zupt_max_speed_m_s``.
        ``tracks``: feature-track observations of this frame (landmark factors, when ``config.landmarks``). A frame
        between states (``state_every`` > 1, :attr:`next_is_state` false) takes none of the three: only the IMU."""
        start = time.perf_counter()
        if not self._t:
            raise BackendError("VioSmoother.add_frame before initialize")
        t_ns = int(t_ns)
        t_prev = self._t[-1]
        if t_ns <= t_prev:
            raise BackendError(f"frame time {t_ns} is not after the previous frame {t_prev}")
        opened = self._open_pending_window()
        k = len(self._t)
        x_prev, b_prev = self._last
        if k - 1 not in self._between:       # the previous frame is a state: the IMU is integrated from it afresh
            self._anchor = (k - 1, x_prev, b_prev)
            self._pim.resetIntegrationAndSetBias(b_prev)
        a, x_a, b_a = self._anchor
        integrate(self._pim, self._samples(), t_prev, t_ns, self.config.max_imu_gap_ns,
                  gyro_bias=b_a.gyroscope(), accel_bias=b_a.accelerometer())
        x_pred = self._pim.predict(x_a, b_a)
        ts = (t_ns - self._t0_ns) * 1e-9
        if k % self.config.state_every:
            self._between_states(k, t_prev, t_ns, x_pred, b_a, opened, start)
            return
        ends_window = self.config.smoother == "windowed" and ts - self._window_t0 >= self.config.window_s
        graph = gtsam.NonlinearFactorGraph()
        b_of_prev = self._bias_of[a]
        graph.add(gtsam.ImuFactor(X(a), V(a), X(k), V(k), B(b_of_prev), self._pim))
        # a new bias block once the last one has bias_every frames (and always at a window's last state, which the
        # next window starts from)
        new_bias = k - b_of_prev >= self.config.bias_every or ends_window
        if new_bias:
            graph.add(gtsam.BetweenFactorConstantBias(
                B(b_of_prev), B(k), gtsam.imuBias.ConstantBias(),
                gtsam.noiseModel.Diagonal.Sigmas(bias_between_sigmas(self.noise,
                                                                     (t_ns - self._t[b_of_prev]) * 1e-9))))
        self._bias_of[k] = k if new_bias else b_of_prev
        graph.add(gtsam.BetweenFactorPose3(X(k), C(k), self._T_bc, self._link_noise))
        if self.config.zupt_imu_sigmas > 0:
            stationary = self._imu_still(t_prev, t_ns, b_a, x_pred.pose().rotation().matrix()) or stationary
        ref, x_ref = a, x_a                  # the previous state (the previous frame unless states are sparser)
        if two_view is not None:
            ref_t = t_prev if two_view.ref_t_ns is None else int(two_view.ref_t_ns)
            if ref_t != self._t[a]:
                ref = self._state_index(ref_t)
                x_ref = self._read(ref)[0] if ref is not None else None
        factor = None
        self._reason = no_view_reason if two_view is None else "no_result"
        if ref is not None:
            T_pred = self._T_bc.inverse().compose(x_ref.pose().between(x_pred.pose())).compose(self._T_bc)
            factor = self._visual_factor(ref, k, two_view, T_pred.matrix())
        if factor is not None:
            graph.add(factor)
        if self._fixed_lag:
            self._retire(ts)
        values = gtsam.Values()
        stamps = {X(k): ts, V(k): ts, B(self._bias_of[k]): ts, C(k): ts}
        n_lm = 0
        if self.config.landmarks and tracks is not None and k % max(self.config.landmark_every, 1) == 0:
            n_lm = self._landmark_factors(k, x_pred.pose().compose(self._T_bc), tracks, ts, graph, values, stamps)
        if factor is None and n_lm == 0:
            self.tracking_failures += 1
            self.no_visual[self._reason] = self.no_visual.get(self._reason, 0) + 1
        if stationary and np.linalg.norm(x_pred.velocity()) < self.config.zupt_max_speed_m_s:
            graph.add(gtsam.PriorFactorVector(V(k), np.zeros(3),
                                              gtsam.noiseModel.Isotropic.Sigma(3, self.config.zupt_sigma_m_s)))
            if self._still_rot_noise is not None:
                graph.add(gtsam.BetweenFactorPose3(X(a), X(k), gtsam.Pose3(), self._still_rot_noise))
            self.zupts += 1
        values.insert(X(k), x_pred.pose())
        values.insert(V(k), x_pred.velocity())
        if new_bias:
            values.insert(B(k), b_a)
        values.insert(C(k), x_pred.pose().compose(self._T_bc))
        self._t.append(t_ns)
        try:
            self._smoother.update(graph, values, stamps)
            for _ in range(self.config.extra_iterations):
                self._smoother.update()
            nav, b = self._read(k)
        except RuntimeError as exc:  # gtsam's IndeterminantLinearSystemException: QR, else restart the window
            nav, b = self._recover(k, x_pred, b_a, ts, exc)
        else:
            if ends_window and self.config.state_every > 1:
                self._rewindow_due = (k, nav, b, ts)   # prepared at the next frame, which adds nothing to the window
            elif ends_window:
                try:
                    self._pending = self._rewindow(k, nav, b, ts)
                except RuntimeError as exc:
                    nav, b = self._recover(k, nav, b, ts, exc)
        self._free_retired(k, opened, n_lm)
        self._last = (nav, b)
        self._lm_point.clear()               # landmark positions are re-read from the smoother when next needed
        self._newest[k] = _state_arrays(nav, b)
        self._trim_imu(t_ns)
        self.frame_ms.append((time.perf_counter() - start) * 1e3)
        if log.isEnabledFor(logging.DEBUG):
            log.debug("vio frame %d: visual=%s, window error %.6g", k, factor is not None,
                      self._smoother.getFactors().error(self._smoother.calculateEstimate()))

    def _between_states(self, k: int, t_prev: int, t_ns: int, x_pred: gtsam.NavState, b_a, opened: bool,
                        start: float) -> None:
        """Frame ``k`` between two states (``state_every`` > 1): no variable, no factor; its IMU preintegration
        from the newest state is kept (its pose is that state's smoothed value carried on by it) and the IMU
        statistics of the stillness test move on. A window that ended at the newest state is prepared here (the
        window is as it was then: the same marginals, off the state's frame, which has the landmark work)."""
        if self._rewindow_due is not None:
            (a, nav, b, ts), self._rewindow_due = self._rewindow_due, None
            try:
                self._pending = self._rewindow(a, nav, b, ts)
            except RuntimeError as exc:
                nav, b_a = self._recover(a, nav, b, ts, exc)
                self._anchor = (a, nav, b_a)
                self._newest[a] = _state_arrays(nav, b_a)
                x_pred = self._pim.predict(nav, b_a)
        if self.config.zupt_imu_sigmas > 0:
            self._imu_still(t_prev, t_ns, b_a, x_pred.pose().rotation().matrix())
        # an ImuFactor holds a copy of the preintegration (the binding has no copy constructor)
        self._between[k] = (self._anchor[0], gtsam.ImuFactor(0, 1, 2, 3, 4, self._pim).preintegratedMeasurements())
        self._t.append(t_ns)
        self._free_retired(k, opened, 0)
        self._last = (x_pred, b_a)
        self._trim_imu(t_ns)
        self.frame_ms.append((time.perf_counter() - start) * 1e3)

    def _free_retired(self, k: int, opened: bool, n_lm: int) -> None:
        """Free the retired windows at a frame without landmark work, or ``landmark_every`` + 2 frames late."""
        if self._retired and not opened and self._pending is None and (
                n_lm == 0 or k - self._retired[0][0] > self.config.landmark_every + 1):
            self._retired.clear()

    # ------------------------------------------------------------------------------------ output
    @property
    def states(self) -> int:
        """Smoother states so far (every frame with ``state_every`` 1)."""
        return len(self._t) - len(self._between)

    @property
    def next_is_state(self) -> bool:
        """Whether the next frame added will be a state (a two-view result for it can be used)."""
        return len(self._t) % self.config.state_every == 0

    @property
    def visual_frames(self) -> int:
        """States added with at least one visual factor (every added state is this or a tracking failure; the
        first, and frames between states, are neither)."""
        return max(self.states - 1, 0) - self.tracking_failures

    def estimate(self) -> NavStateArrays:
        """All states so far: smoothed values inside the window, last smoothed values before it."""
        self._open_pending_window()
        for first, end, vals in self._done_values:
            for i in range(first, end):
                if i not in self._done and i not in self._between:
                    pose = vals.atPose3(X(i))
                    b = vals.atConstantBias(B(self._bias_of[i]))
                    self._done[i] = (pose.matrix(), vals.atVector(V(i)), b.gyroscope(), b.accelerometer())
        self._done_values.clear()
        n = len(self._t)
        T = np.zeros((n, 4, 4))
        vel = np.zeros((n, 3))
        bg = np.zeros((n, 3))
        ba = np.zeros((n, 3))
        for i in range(n):
            if i in self._between:
                continue
            if i in self._done:
                T[i], vel[i], bg[i], ba[i] = self._done[i]
            else:
                nav, b = self._read(i)
                T[i], vel[i], bg[i], ba[i] = _state_arrays(nav, b)
        for i, (a, pim) in self._between.items():   # the state's smoothed value carried on by the IMU
            b = bias(bg[a], ba[a])
            T[i], vel[i], bg[i], ba[i] = _state_arrays(pim.predict(navstate(T[a], vel[a]), b), b)
        return NavStateArrays(t_ns=np.asarray(self._t, dtype=np.int64), T_world_body=T, velocity=vel,
                              gyro_bias=bg, accel_bias=ba)

    # ---------------------------------------------------------------------------------- internals
    def predict_T_cam0_cam1(self, ref_t_ns: int, t_ns: int) -> np.ndarray | None:
        """IMU prediction of the relative camera pose from the frame at ``ref_t_ns`` (a state of the smoother) to
        the coming frame at ``t_ns`` (the IMU must already cover it); None if ``ref_t_ns`` is no state."""
        if not self._t:
            raise BackendError("VioSmoother.predict_T_cam0_cam1 before initialize")
        ref = self._state_index(int(ref_t_ns))
        if ref is None:
            return None
        x_prev, b_prev = self._last
        self._pim_pred.resetIntegrationAndSetBias(b_prev)
        integrate(self._pim_pred, self._samples(), self._t[-1], int(t_ns), self.config.max_imu_gap_ns,
                  gyro_bias=b_prev.gyroscope(), accel_bias=b_prev.accelerometer())
        x_pred = self._pim_pred.predict(x_prev, b_prev)
        x_ref = x_prev if ref == len(self._t) - 1 else self._read(ref)[0]
        return self._T_bc.inverse().compose(x_ref.pose().between(x_pred.pose())).compose(self._T_bc).matrix()

    def _state_index(self, t_ns: int) -> int | None:
        """State number of the frame at ``t_ns`` if it is still in the smoother, else None."""
        i = bisect.bisect_left(self._t, t_ns)     # O(log n) on the list (np.searchsorted would copy it: O(n))
        oldest = (self._pending[0] if self._pending is not None else
                  self._rewindow_due[0] if self._rewindow_due is not None else self._oldest)
        if (i < len(self._t) and self._t[i] == t_ns and i >= oldest and i not in self._done
                and i not in self._between):
            return i
        log.debug("two-view reference frame %d is not (or no longer) a state of the smoother", t_ns)
        return None

    def _visual_factor(self, ref: int, k: int, tv: TwoViewConstraint | None, T_pred_cam0_cam1: np.ndarray):
        """The factor between states ``ref`` and ``k`` of a usable two-view result, or None (no result, too
        few inliers, malformed, or rejected by the IMU gate: rotation/direction too far from the
        IMU-predicted relative camera pose)."""
        cfg = self.config
        if tv is None:
            return None
        if tv.n_inliers < max(cfg.min_inliers, 1):
            self._reason = "too_few_inliers"
            return None
        R = np.asarray(tv.R_cam0_cam1, dtype=np.float64)
        d = None if tv.t_dir_cam0 is None else np.asarray(tv.t_dir_cam0, dtype=np.float64).reshape(-1)
        if (R.shape != (3, 3) or not np.all(np.isfinite(R)) or np.abs(R.T @ R - np.eye(3)).max() > 1e-4
                or (d is not None and (d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-9))):
            log.debug("frame %d: unusable two-view result (bad rotation or direction)", k)
            return None
        R_err = T_pred_cam0_cam1[:3, :3].T @ R
        rot_err = np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1.0, 1.0))
        t_pred = T_pred_cam0_cam1[:3, 3]
        n_pred = np.linalg.norm(t_pred)
        dir_err = 0.0
        if d is not None:
            d = d / np.linalg.norm(d)
            if n_pred > cfg.gate_min_translation_m:
                dir_err = np.arccos(np.clip(t_pred @ d / n_pred, -1.0, 1.0))
        if rot_err > cfg.gate_rot_rad or dir_err > cfg.gate_dir_rad:
            self.gated_out += 1
            self._reason = "gated"
            log.debug("frame %d: two-view result gated out (rotation %.3f rad, direction %.3f rad off the IMU)",
                      k, rot_err, dir_err)
            return None
        # fewer inliers widen the sigmas; more never narrow them below the reference (past ~100 inliers the
        # two-view error is dominated by systematic effects — parallax, outliers, scene structure — not by count)
        scale = float(np.clip(np.sqrt(cfg.ref_inliers / tv.n_inliers), 1.0, cfg.max_sigma_scale))
        if d is None:   # rotation only: a relative-pose factor with an uninformative translation
            sig = np.array([scale * cfg.rot_sigma_rad] * 3 + [ROTATION_ONLY_TRANSLATION_SIGMA_M] * 3)
            model = gtsam.noiseModel.Robust.Create(self._huber, gtsam.noiseModel.Diagonal.Sigmas(sig))
            return gtsam.BetweenFactorPose3(C(ref), C(k), gtsam.Pose3(gtsam.Rot3(R), np.zeros(3)), model)
        par_scale = 1.0
        if tv.parallax_px is not None:
            par_scale = float(np.clip(cfg.ref_parallax_px / max(tv.parallax_px, 1e-6), 1.0, cfg.max_parallax_scale))
        rot_sigma = cfg.direction_only_rot_sigma_rad if tv.direction_only else scale * cfg.rot_sigma_rad
        sig = np.array([rot_sigma] * 3 + [scale * cfg.dir_sigma_rad * par_scale] * 2)
        model = gtsam.noiseModel.Robust.Create(self._huber, gtsam.noiseModel.Diagonal.Sigmas(sig))
        E = gtsam.EssentialMatrix(gtsam.Rot3(R), gtsam.Unit3(d))
        return gtsam.EssentialMatrixConstraint(C(ref), C(k), E, model)

    def _pix_noise(self, scale: float) -> gtsam.noiseModel.Base:
        """The Huber-robust reprojection noise at ``scale`` × ``pixel_sigma_px`` (built once per scale)."""
        model = self._pix_noises.get(scale)
        if model is None:
            cfg = self.config
            model = self._pix_noises[scale] = gtsam.noiseModel.Robust.Create(
                gtsam.noiseModel.mEstimator.Huber.Create(cfg.landmark_huber_k),
                gtsam.noiseModel.Isotropic.Sigma(2, scale * cfg.pixel_sigma_px / self._focal_px))
        return model

    def _landmark_factors(self, k: int, cam_k: gtsam.Pose3, obs: TrackObservations, ts: float,
                          graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, stamps: dict) -> int:
        """Add this frame's reprojection factors (observations of live landmarks, and new landmarks triangulated
        from tracks with enough observations and parallax); returns the number of factors added."""
        cfg = self.config
        lag_edge = ts - cfg.lag_s + 1e-6 if self._fixed_lag else -np.inf
        for tid in [t for t, (_, last_ts, _) in self._lm.items() if last_ts <= lag_edge]:
            del self._lm[tid]                  # marginalised with its last observing state: the track starts anew
        gate = cfg.landmark_gate_px / self._focal_px
        cams: dict[int, gtsam.Pose3] = {k: cam_k}
        added = 0
        tids = np.asarray(obs.track_id).tolist()
        live = set(tids)
        xys = np.asarray(obs.xy_norm, float).reshape(-1, 2)
        scales = ([1.0] * len(tids) if obs.sigma_scale is None
                  else np.asarray(obs.sigma_scale, float).reshape(-1).tolist())
        lms, tracks, max_obs = self._lm, self._tracks, cfg.landmark_max_obs
        new_obs = min(cfg.landmark_new_obs, max_obs)   # what a waiting track keeps
        for tid in [t for t in live if t in lms and lms[t][2] >= max_obs]:
            del lms[tid]                       # long enough: the track goes on as a new landmark (bounded cliques)
        on_lm = [j for j, tid in enumerate(tids) if tid in lms]   # observations of live landmarks (index into tids)
        keep = ()                              # ... of those, the ones that reproject within the gate
        if on_lm:
            estimate = self._smoother.calculateEstimatePoint3
            pts = []
            for j in on_lm:
                lm = lms[tids[j]][0]
                p = self._lm_point.get(lm)
                if p is None:
                    p = self._lm_point[lm] = estimate(L(lm))
                pts.append(p)
            pc = (np.asarray(pts) - cam_k.translation()) @ cam_k.rotation().matrix()   # rows R_wc^T (p − t_wc)
            with np.errstate(divide="ignore", invalid="ignore"):
                err = np.hypot(pc[:, 0] / pc[:, 2] - xys[on_lm, 0], pc[:, 1] / pc[:, 2] - xys[on_lm, 1])
            keep = {j for j, ok in zip(on_lm, ((pc[:, 2] > 0) & ~(err > gate)).tolist()) if ok}
        factor, add, noise, kn, ck = gtsam.GenericProjectionFactorCal3_S2, graph.add, self._pix_noise, self._Kn, C(k)
        oldest = self._oldest
        for j, tid in enumerate(tids):
            xy, sc = xys[j], scales[j]
            if tid in lms:
                if j not in keep:
                    del lms[tid]               # lost: a new landmark may start from here
                    tracks[tid] = [(k, xy, sc)]
                    continue
                lm, _, n_obs = lms[tid]
                add(factor(xy, noise(sc), ck, L(lm), kn))
                lms[tid] = (lm, ts, n_obs + 1)
                stamps[L(lm)] = ts
                added += 1
                continue
            tr = tracks.get(tid)
            if not tr:                         # (a window restart may have left it empty)
                tracks[tid] = [(k, xy, sc)]
                continue
            if tr[0][0] < oldest:              # (observations are in state order) states still in the window
                tr = tracks[tid] = [o for o in tr if o[0] >= oldest]
            tr.append((k, xy, sc))
            if len(tr) > new_obs:
                del tr[:-new_obs]              # a new landmark starts from its latest observations
        # new landmarks from the longest tracks with enough observations (capped)
        cand = [t for _, t in sorted((-len(tr), t) for t, tr in tracks.items()
                                     if len(tr) >= cfg.landmark_min_obs and t in live)]
        n_new = 0
        mats: dict[int, np.ndarray] = {}
        cand = cand[: 3 * cfg.max_new_landmarks]          # bounded work per keyframe
        while cand:
            # the next candidates in order, as many as may still become landmarks: the same ones, with the same
            # results, as trying them one by one until the caps are reached (triangulated together: one batch)
            need = min(cfg.max_new_landmarks - n_new, cfg.max_landmarks - len(self._lm))
            if need <= 0:
                break
            chunk, cand = cand[:need], cand[need:]
            trs = [tracks[tid] for tid in chunk]
            for tr in trs:
                for i, _, _ in tr:
                    if i not in mats:
                        mats[i] = (cams[i] if i in cams else self._smoother.calculateEstimatePose3(C(i))).matrix()
            points = self._triangulate_many([[mats[i] for i, _, _ in tr] for tr in trs],
                                            [[o for _, o, _ in tr] for tr in trs])
            for tid, tr, p in zip(chunk, trs, points):
                if p is None:
                    continue
                lm = self._n_lm
                self._n_lm += 1
                key = L(lm)
                values.insert(key, p)
                stamps[key] = ts
                for i, o, sc in tr:
                    add(factor(o, noise(sc), C(i), key, kn))
                lms[tid] = (lm, ts, len(tr))
                del tracks[tid]
                self.landmarks_created += 1
                n_new += 1
                added += len(tr)
        for tid in [t for t in tracks if t not in live]:
            del tracks[tid]                    # not seen in this frame: the track ended
        for tid in [t for t in lms if t not in live]:
            del lms[tid]                       # (its landmark stays in the graph, with the observations it has)
        self.landmark_factors += added
        return added

    def _triangulate_many(self, T_world_cam: list, xys: list) -> list:
        """Linear (DLT) triangulation of points, the j-th seen by camera poses ``T_world_cam[j]`` ((n_j,4,4)) at
        normalised ``xys[j]`` ((n_j,2)); per point its position (3,), or None unless its first and last rays differ
        by ``landmark_min_parallax_deg``, it lies at a sane depth in every view and reprojects well. Points with
        the same number of views are solved as one batch (the same LAPACK call per point as one at a time). Each
        ``T_world_cam[j]`` / ``xys[j]`` may also be a list of the n_j poses / points."""
        cfg = self.config
        out: list = [None] * len(xys)
        by_n: dict[int, list[int]] = {}
        for j, xy in enumerate(xys):
            by_n.setdefault(len(xy), []).append(j)
        cos_min = np.cos(np.radians(cfg.landmark_min_parallax_deg))
        lo, hi = cfg.landmark_depth_m
        max_err = cfg.landmark_max_reproj_px / self._focal_px
        for n, js in by_n.items():
            T = np.array([T_world_cam[j] for j in js], dtype=np.float64)   # (m,n,4,4)
            xy = np.array([xys[j] for j in js], dtype=np.float64)          # (m,n,2)
            R, c = T[:, :, :3, :3], T[:, :, :3, 3]
            xh = np.concatenate([xy, np.ones((len(js), n, 1))], axis=2)
            r0 = np.einsum("mij,mj->mi", R[:, 0], xh[:, 0])
            r1 = np.einsum("mij,mj->mi", R[:, -1], xh[:, -1])
            cosang = np.einsum("mi,mi->m", r0, r1) / (np.linalg.norm(r0, axis=1) * np.linalg.norm(r1, axis=1))
            ok = cosang <= cos_min
            if not ok.any():
                continue
            js = [j for j, o in zip(js, ok) if o]
            R, c, xy = R[ok], c[ok], xy[ok]
            Rt = np.transpose(R, (0, 1, 3, 2))                     # R_cam_world
            P = np.concatenate([Rt, -(Rt @ c[..., None])], axis=3)  # (m,n,3,4) = [R_cw | t_cw]
            A = np.concatenate([xy[..., :1] * P[:, :, 2] - P[:, :, 0], xy[..., 1:] * P[:, :, 2] - P[:, :, 1]],
                               axis=1)                             # (m,2n,4)
            X_h = np.linalg.svd(A)[2][:, -1]                       # (m,4)
            with np.errstate(divide="ignore", invalid="ignore"):
                p = X_h[:, :3] / X_h[:, 3:]                        # (m,3)
                pc = np.einsum("mnij,mnj->mni", Rt, p[:, None, :] - c)  # (m,n,3) in every view
                err = np.hypot(pc[..., 0] / pc[..., 2] - xy[..., 0], pc[..., 1] / pc[..., 2] - xy[..., 1])
            good = ((np.abs(X_h[:, 3]) >= 1e-12) & ~np.any(pc[..., 2] < lo, axis=1) & ~np.any(pc[..., 2] > hi, axis=1)
                    & ~np.any(err > max_err, axis=1))
            for j, pj, g in zip(js, p, good):
                if g:
                    out[j] = pj.copy()
        return out

    def _new_smoother(self):
        if self.config.smoother == "fixed_lag":
            return gtsam.IncrementalFixedLagSmoother(self.config.lag_s, self._isam_params)
        return _Isam2Window(self._isam_params)

    def _rewindow(self, k: int, nav: gtsam.NavState, b, ts: float) -> tuple:
        """A new iSAM2 window at state ``k``, to be opened at the next frame (``self._pending``: its last item starts
        it; the old window must not change before). ``window_prior="joint"``: the old window's linearised graph is
        marginalised onto state ``k`` (pose, velocity, bias) and every live landmark (Schur complement, by partial
        QR elimination of everything else), and that marginal enters the new window as linear factors: the
        correlations between pose, velocity, bias and structure (what carries scale and yaw over) are kept.
        ``"diagonal"``: independent priors with each variable's own marginal covariance (correlations dropped).
        Earlier states keep their last smoothed values. The old window is left as it is."""
        sm = self._smoother
        live = [v[0] for v in self._lm.values()]
        for tid in list(self._tracks):
            self._tracks[tid] = [o for o in self._tracks[tid] if o[0] >= k]
        if self.config.window_prior == "joint":
            est = sm.calculateEstimate()
            keep = [X(k), V(k), B(k)] + [L(lm) for lm in live]
            keep_set = set(keep)
            factors = sm.getFactors()
            lin = factors.linearize(est)
            drop = [key for key in est.keys() if key not in keep_set]
            _, marginal = lin.eliminatePartialMultifrontal(drop, gtsam.EliminateQR)
            point = gtsam.Values()            # the linearisation point of the marginal
            point.insert(X(k), est.atPose3(X(k)))
            point.insert(V(k), est.atVector(V(k)))
            point.insert(B(k), est.atConstantBias(B(k)))
            for lm in live:
                point.insert(L(lm), est.atPoint3(L(lm)))
            priors = [gtsam.LinearContainerFactor(marginal.at(i), point) for i in range(marginal.size())
                      if marginal.at(i) is not None]
            points = [(lm, est.atPoint3(L(lm))) for lm in live]
            return k, ts, nav, b, lambda: self._start_window(k, ts, nav, b, priors, points)

        def gauss(c):
            c = 0.5 * (c + c.T)
            return gtsam.noiseModel.Gaussian.Covariance(c + np.eye(len(c)) * 1e-12 * max(np.trace(c), 1e-12))
        keys = [X(k), V(k), B(k)] + [L(lm) for lm in live]
        if self.config.window_marginals == "joint":
            # one joint marginal of the variables carried over, its diagonal blocks: one elimination of the Bayes
            # tree's top instead of one per variable (up to 63 at 2-3 ms each)
            joint = sm.jointMarginalCovariance(keys)
            cov = {key: joint.at(key, key) for key in keys}
        else:
            cov = {key: sm.marginalCovariance(key) for key in keys}

        def open_window():
            priors = [gtsam.PriorFactorPose3(X(k), nav.pose(), gauss(cov[X(k)])),
                      gtsam.PriorFactorVector(V(k), nav.velocity(), gauss(cov[V(k)])),
                      gtsam.PriorFactorConstantBias(B(k), b, gauss(cov[B(k)]))]
            points = [(lm, sm.calculateEstimatePoint3(L(lm))) for lm in live]
            lm_priors = [gtsam.PriorFactorPoint3(L(lm), p, gauss(cov[L(lm)])) for lm, p in points]
            self._start_window(k, ts, nav, b, priors, points, lm_priors)
        return k, ts, nav, b, open_window

    def _open_pending_window(self) -> bool:
        """Open the window :meth:`_rewindow` prepared at the last frame, if any (as a failure there would be, a
        failure here is recovered at that frame's state); whether one was opened."""
        if self._pending is None:
            return False
        (k, ts, nav, b, open_window), self._pending = self._pending, None
        try:
            open_window()
        except RuntimeError as exc:
            nav, b = self._last = self._recover(k, nav, b, ts, exc)
            self._newest[k] = _state_arrays(nav, b)
        return True

    def _recover(self, k: int, x_pred: gtsam.NavState, b_prev, ts: float, exc: Exception):
        """After a failed update: a Cholesky iSAM2 window is solved again, all its factors at its linearisation
        point, with QR (squared condition numbers are what break Cholesky; the window keeps every factor and
        continues with QR until the next window); otherwise, or if QR fails too, :meth:`_reset`."""
        if self.config.factorization == "CHOLESKY" and not self._fixed_lag:
            try:
                self._smoother = self._smoother.rebuilt(self._qr_params)
                nav_b = self._read(k)
            except RuntimeError as exc2:
                exc = exc2
            else:
                self.refactorizations += 1
                log.info("vio: Cholesky failed at frame %d; the window was solved again with QR", k)
                return nav_b
        return self._reset(k, x_pred, b_prev, ts, exc)

    def _reset(self, k: int, x_pred: gtsam.NavState, b_prev, ts: float, exc: Exception):
        """Restart the smoother at state ``k`` (IMU prediction, reset priors) after a numerical failure.
        States still in the old window keep the value they had when they were newest."""
        cfg = self.config
        self.resets += 1
        log.warning("vio: smoother failed at frame %d (%s); restarting the window from the IMU prediction",
                    k, str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__)
        self._lm.clear()
        self._tracks.clear()
        sig = np.array([cfg.reset_rot_sigma_rad] * 3 + [cfg.reset_pos_sigma_m] * 3)
        bsig = np.array([cfg.init_accel_bias_sigma] * 3 + [cfg.init_gyro_bias_sigma] * 3)
        self._start_window(k, ts, x_pred, b_prev, [
            gtsam.PriorFactorPose3(X(k), x_pred.pose(), gtsam.noiseModel.Diagonal.Sigmas(sig)),
            gtsam.PriorFactorVector(V(k), x_pred.velocity(), gtsam.noiseModel.Isotropic.Sigma(3, cfg.reset_vel_sigma_m_s)),
            gtsam.PriorFactorConstantBias(B(k), b_prev, gtsam.noiseModel.Diagonal.Sigmas(bsig))])
        return self._read(k)

    def _start_window(self, k: int, ts: float, nav: gtsam.NavState, b, priors: list, landmarks=(),
                      landmark_priors=()) -> None:
        """A new smoother whose first state is ``k`` (value ``nav``, ``b``) with the factors ``priors`` on it, the
        live ``landmarks`` ``(landmark number, position)`` and the factors ``landmark_priors`` on them; states
        before ``k`` keep their last value (their value when newest where the old smoother cannot give one)."""
        try:
            self._done_values.append((self._oldest, k, self._smoother.calculateEstimate()))
        except RuntimeError:                 # a failed window: each state's value where it can be read, else newest
            for i in range(self._oldest, k):
                if i not in self._done and i not in self._between:
                    try:
                        nv, bi = self._read(i)
                        self._done[i] = _state_arrays(nv, bi)
                    except RuntimeError:
                        self._done[i] = self._newest[i]
        self._oldest = k
        self._retired.append((k, self._smoother))
        self._smoother = self._new_smoother()
        self._window_t0 = ts
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        for f in priors:
            graph.add(f)
        graph.add(gtsam.BetweenFactorPose3(X(k), C(k), self._T_bc, self._link_noise))
        values.insert(X(k), nav.pose())
        values.insert(V(k), nav.velocity())
        values.insert(B(k), b)
        values.insert(C(k), nav.pose().compose(self._T_bc))
        stamps = {X(k): ts, V(k): ts, B(k): ts, C(k): ts}
        self._bias_of[k] = k
        for f in landmark_priors:
            graph.add(f)
        for lm, point in landmarks:
            values.insert(L(lm), point)
            stamps[L(lm)] = ts
        self._smoother.update(graph, values, stamps)

    def _read(self, i: int) -> tuple[gtsam.NavState, gtsam.imuBias.ConstantBias]:
        sm = self._smoother
        pose = sm.calculateEstimatePose3(X(i))
        return (gtsam.NavState(pose.rotation(), pose.translation(), sm.calculateEstimateVector(V(i))),
                sm.calculateEstimateConstantBias(B(self._bias_of[i])))

    def _retire(self, ts_new: float) -> None:
        """Store the last smoothed value of every state the coming update will marginalise."""
        while self._oldest < len(self._t) - 1 and \
                (self._t[self._oldest] - self._t0_ns) * 1e-9 <= ts_new - self.config.lag_s + 1e-6:
            i = self._oldest
            if i not in self._between:
                nav, b = self._read(i)
                self._done[i] = _state_arrays(nav, b)
            self._oldest += 1

    def _imu_still(self, t_prev: int, t_ns: int, bias, R_world_body: np.ndarray) -> bool:
        """Whether the IMU samples of the last ``zupt_imu_window_s`` (up to ``t_ns``) vary by less than
        ``zupt_imu_sigmas`` white-noise sigmas on every axis, with a mean turn rate (``bias`` removed) under
        ``zupt_imu_max_rate_rad_s``, and the newest frame interval's mean specific force (bias removed) within
        ``zupt_imu_max_accel_m_s2`` of the gravity the predicted attitude ``R_world_body`` expects: a vector test,
        so a gentle horizontal acceleration fails it at once (a test of the force's magnitude over the span passed
        it, and the spread grows slowly). A constant velocity passes it too; ``zupt_max_speed_m_s`` keeps the update
        from stopping a moving body."""
        cfg = self.config
        sel = (self._imu_t > t_prev) & (self._imu_t <= t_ns)
        x = np.concatenate([self._imu_g[sel], self._imu_a[sel]], 1)            # (n, 6)
        self._imu_stats.append((t_prev, t_ns, len(x), x.sum(0), (x * x).sum(0)))
        if len(x) == 0:
            return False
        span_ns = int(cfg.zupt_imu_window_s * 1e9)
        while self._imu_stats[0][0] < t_ns - span_ns:                         # frames that began before the span
            self._imu_stats.popleft()
            if not self._imu_stats:
                return False
        n = sum(e[2] for e in self._imu_stats)
        covered_ns = t_ns - self._imu_stats[0][0]
        if n < 3 or covered_ns < 0.8 * span_ns:
            return False
        m = sum(e[3] for e in self._imu_stats) / n
        var = np.maximum(sum(e[4] for e in self._imu_stats) / n - m * m, 0.0)
        rate_hz = n / (covered_ns * 1e-9)
        white = np.array([self.noise.gyro_noise_density] * 3 + [self.noise.accel_noise_density] * 3) * np.sqrt(rate_hz)
        if not np.all(np.sqrt(var) < cfg.zupt_imu_sigmas * white):
            return False
        if not np.linalg.norm(m[:3] - bias.gyroscope()) < cfg.zupt_imu_max_rate_rad_s:
            return False
        R_world_imu = np.asarray(R_world_body) @ self._R_body_imu              # the samples are in the IMU frame
        f_expected = self.noise.gravity_m_s2 * R_world_imu[2]                  # R_world_imu.T @ (0, 0, g)
        f_newest = x[:, 3:].mean(0) - bias.accelerometer()
        return bool(np.linalg.norm(f_newest - f_expected) < cfg.zupt_imu_max_accel_m_s2)

    def _samples(self) -> ImuSamples:
        return ImuSamples(self._imu_t, self._imu_g, self._imu_a)

    def _trim_imu(self, t_ns: int) -> None:
        i = int(np.searchsorted(self._imu_t, t_ns, side="right")) - 1
        if i > 0:
            self._imu_t, self._imu_g, self._imu_a = self._imu_t[i:], self._imu_g[i:], self._imu_a[i:]


def _state_arrays(nav: gtsam.NavState, b: gtsam.imuBias.ConstantBias) -> tuple:
    """(pose 4×4, velocity (3,), gyro bias (3,), accel bias (3,)) of a state."""
    return nav.pose().matrix(), nav.velocity(), b.gyroscope(), b.accelerometer()


def _isam2_params(config: VioConfig, factorization: str) -> gtsam.ISAM2Params:
    """iSAM2 parameters from ``config`` with the given factorisation ("QR" or "CHOLESKY")."""
    p = gtsam.ISAM2Params()
    p.setRelinearizeThreshold(config.relinearize_threshold)
    p.relinearizeSkip = config.relinearize_skip
    p.setFactorization(factorization)
    p.enablePartialRelinearizationCheck = config.partial_relinearization_check
    gauss_newton = gtsam.ISAM2GaussNewtonParams()
    gauss_newton.setWildfireThreshold(config.wildfire_threshold)
    p.setOptimizationParams(gauss_newton)
    return p


class _Isam2Window:
    """ISAM2 over the whole trajectory (no marginalisation) behind the part of the FixedLagSmoother
    interface used here."""

    def __init__(self, params: gtsam.ISAM2Params):
        self._isam = gtsam.ISAM2(params)

    def update(self, graph=None, values=None, timestamps=None):
        if graph is None:
            self._isam.update()
        else:
            self._isam.update(graph, values)

    def calculateEstimatePose3(self, key):
        return self._isam.calculateEstimatePose3(key)

    def calculateEstimateVector(self, key):
        return self._isam.calculateEstimateVector(key)

    def calculateEstimateConstantBias(self, key):
        return self._isam.calculateEstimateConstantBias(key)

    def calculateEstimatePoint3(self, key):
        return self._isam.calculateEstimatePoint3(key)

    def marginalCovariance(self, key):
        return self._isam.marginalCovariance(key)

    def jointMarginalCovariance(self, keys):
        return self._isam.jointMarginalCovariance(keys)

    def calculateEstimate(self):
        return self._isam.calculateEstimate()

    def getFactors(self):
        return self._isam.getFactorsUnsafe()

    def rebuilt(self, params: gtsam.ISAM2Params) -> "_Isam2Window":
        """A new window with ``params`` holding every factor and variable of this one (also after a failed
        update: iSAM2 takes the new factors and values in before it eliminates), solved at its linearisation
        point."""
        graph = gtsam.NonlinearFactorGraph()
        factors = self._isam.getFactorsUnsafe()
        for i in range(factors.size()):
            f = factors.at(i)
            if f is not None:
                graph.add(f)
        new = _Isam2Window(params)
        new.update(graph, self._isam.getLinearizationPoint())
        return new


def benchmark(n_frames: int = 400, *, rate_hz: float = 20.0, imu_rate_hz: float = 200.0,
              config: VioConfig | None = None, seed: int = 0) -> dict:
    """Time :meth:`VioSmoother.add_frame` on a closed-form constant-twist motion with noisy two-view
    constraints from the true relative camera poses (1° rotation, 3° direction noise, 150 inliers).

    Returns ``{"backend_ms": median, "backend_ms_min", "backend_ms_max", "backend_ms_p90", "backend_ms_mean",
    "frames", "smoother", "lag_s"}`` (milliseconds per camera frame, IMU integration included).
    """
    from backend.scenario import ConstantTwist, so3_exp

    cfg = config or VioConfig()
    rng = np.random.default_rng(seed)
    noise = ImuNoiseDensities(1.6968e-04, 1.9393e-05, 2.0e-3, 3.0e-3)
    T_bc = np.eye(4)
    T_bc[:3, :3] = so3_exp(np.array([0.0, np.pi / 2, 0.0]))
    T_bc[:3, 3] = [0.05, -0.02, 0.01]
    scene = ConstantTwist([0.05, -0.1, 0.3], [0.6, 0.0, 0.1])
    dur_ns = int(round(n_frames / rate_hz * 1e9))
    t_imu = np.arange(0, dur_ns + int(1e9), int(round(1e9 / imu_rate_hz)), dtype=np.int64)
    imu = scene.imu(t_imu)
    t_cam = np.round(np.arange(n_frames + 1) * 1e9 / rate_hz).astype(np.int64)
    T_cam = [scene.pose(t * 1e-9) @ T_bc for t in t_cam]
    s = VioSmoother(cfg, noise, T_bc)
    s.add_imu(imu.t_ns, imu.gyro_rad_s, imu.accel_m_s2)
    s.initialize(0, scene.pose(0.0), scene.velocity(0.0), np.zeros(3), np.zeros(3))
    for k in range(1, n_frames + 1):
        T = np.linalg.inv(T_cam[k - 1]) @ T_cam[k]
        d = T[:3, 3] / np.linalg.norm(T[:3, 3])
        axis = np.cross(d, rng.normal(size=3))
        d = so3_exp(axis / np.linalg.norm(axis) * rng.normal(0, np.radians(3))) @ d
        R = T[:3, :3] @ so3_exp(rng.normal(0, np.radians(1), 3))
        s.add_frame(int(t_cam[k]), TwoViewConstraint(R, d, 150))
    ms = np.asarray(s.frame_ms)
    return {"backend_ms": float(np.median(ms)), "backend_ms_min": float(ms.min()),
            "backend_ms_max": float(ms.max()), "backend_ms_p90": float(np.percentile(ms, 90)),
            "backend_ms_mean": float(ms.mean()),
            "frames": int(n_frames), "smoother": cfg.smoother, "lag_s": cfg.lag_s}
