"""IMU relative-pose proxies of a :class:`~ldyno.data.sequence.Sequence` (glue to :mod:`backend.proxies`).

Windows:
- ``window_s=None``: consecutive camera pairs (consecutive ground-truth rows when the folder has no images);
- ``window_s=W``: back-to-back windows, each end snapped to the reference timestamp nearest ``t0 + W``;
  the reference is the camera's timestamps (the ground truth's only with ``init="groundtruth"`` or when the
  folder has no images).
Start state of each window (rotation, velocity, biases):
- ``init="vio"`` (the robot's own sensors, preferred): the project's visual-inertial smoother run on the full
  image (:func:`vio_estimate`: mask none, backend vio, init auto — a still start found in the IMU), its state
  at each window start; needs images;
- ``init="estimate"``: the states of an estimate over the reference timestamps. Pass one as ``estimate``;
  without it the IMU-only factor-graph baseline (:func:`backend.imu_only.imu_only_trajectory`) is run from a
  still start (gravity from the mean specific force over the first ``still_s`` seconds, zero biases) — honest
  but drifting;
- ``init="groundtruth"``: an evaluation aid, never a training default: the ground truth, interpolated at
  ``t0`` (linear position/velocity/biases, slerp rotation); velocity from finite differences of positions
  where the ground truth has none, zero biases where it has none.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from backend.errors import BackendError
from backend.imu import ImuNoiseDensities, ImuSamples, NavStateArrays
from backend.imu_only import imu_only_trajectory, still_start
from backend.proxies import rel6, relative_pose_proxies
from backend.vio import VioConfig
from frontend.geometry import rotation_angle_deg
from ldyno.data.sequence import GroundTruth, Sequence, matrix_to_quat_wxyz
from ldyno.errors import InputError
from ldyno.outdir import atomic_write_text

log = logging.getLogger(__name__)

CSV_HEADER = "t0_ns,t1_ns,tx,ty,tz,qw,qx,qy,qz"
MAX_GAP_PERIODS = 5  # an IMU spacing above this many nominal periods inside a window is an error
STILL_S = 1.0        # still interval used by the still-start initialisation of init="estimate"
INITS = ("vio", "estimate", "groundtruth")   # window start states (module docstring); the first is the default


@dataclass(frozen=True)
class ProxySet:
    """IMU relative-pose proxies, one per window ``[t0, t1]``."""

    t0_ns: np.ndarray          # (K,) int64 window starts
    t1_ns: np.ndarray          # (K,) int64 window ends
    T_body0_body1: np.ndarray  # (K,4,4) body pose at t1 in the body at t0
    T_cam0_cam1: np.ndarray    # (K,4,4) the same motion in the camera frame (inv(T_body_cam)·T·T_body_cam)
    cov_body: np.ndarray       # (K,6,6) covariance of T_body0_body1, GTSAM Pose3 tangent [rot, trans]
    rel6_cam: np.ndarray       # (K,6) [t, so3 log] of T_cam0_cam1 (DESIGN 6-vector)

    def __len__(self) -> int:
        return len(self.t0_ns)


def imu_noise_of(seq: Sequence) -> ImuNoiseDensities:
    n = seq.imu.noise
    return ImuNoiseDensities(gyro_noise_density=n.gyro_noise_density, gyro_random_walk=n.gyro_random_walk,
                             accel_noise_density=n.accel_noise_density, accel_random_walk=n.accel_random_walk)


def imu_samples_of(seq: Sequence) -> ImuSamples:
    return ImuSamples(seq.imu.t_ns, seq.imu.gyro_rad_s, seq.imu.accel_m_s2)


def max_gap_ns_of(seq: Sequence) -> int:
    return int(MAX_GAP_PERIODS * 1e9 / seq.imu.rate_hz) if seq.imu.rate_hz > 0 else 50_000_000


def _imu_file(seq: Sequence) -> Path:
    return Path(seq.path) / "mav0" / "imu0" / "data.csv" if seq.dataset not in ("kitti", "rosbag") else Path(seq.path)


def groundtruth_states(gt: GroundTruth, t_ns: np.ndarray, path) -> NavStateArrays:
    """Ground-truth states interpolated at ``t_ns`` (all inside the ground-truth span)."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    rel = (gt.t_ns - gt.t_ns[0]).astype(np.float64)
    q = (t_ns - gt.t_ns[0]).astype(np.float64)
    vel = gt.velocity_m_s
    if not np.all(np.isfinite(vel)):
        if len(gt) < 2:
            raise InputError("ground truth has no velocity and too few rows to differentiate", path)
        vel = np.stack([np.gradient(gt.positions_xyz[:, j], rel * 1e-9) for j in range(3)], axis=1)
        log.info("ground truth has no velocity: using finite differences of its positions")

    def lerp(arr: np.ndarray, name: str) -> np.ndarray:
        if not np.all(np.isfinite(arr)):
            log.info("ground truth has no %s: using zero", name)
            return np.zeros((len(q), 3))
        return np.stack([np.interp(q, rel, arr[:, j]) for j in range(3)], axis=1)

    poses = []
    for t in t_ns:
        T = gt.interpolate_pose(int(t))
        if T is None:
            raise InputError(f"ground truth [{gt.t_ns[0]}, {gt.t_ns[-1]}] does not cover t={int(t)}", path)
        poses.append(T)
    return NavStateArrays(t_ns=t_ns, T_world_body=np.asarray(poses), velocity=lerp(vel, "velocity"),
                          gyro_bias=lerp(gt.gyro_bias, "gyroscope bias"),
                          accel_bias=lerp(gt.accel_bias, "accelerometer bias"))


def _reference_times(seq: Sequence, window_s: float | None, init: str) -> np.ndarray:
    imu_t = seq.imu.t_ns
    if seq.images is not None and (window_s is None or seq.groundtruth is None or init != "groundtruth"):
        t = np.asarray(seq.images.t_ns, dtype=np.int64)
        if t[0] < imu_t[0] or t[-1] > imu_t[-1]:
            raise InputError(f"IMU [{imu_t[0]}, {imu_t[-1]}] does not cover the image span [{t[0]}, {t[-1]}]",
                             _imu_file(seq))
        return t
    if seq.groundtruth is None:
        raise InputError("sequence has neither images nor ground truth: no timestamps to place windows on", seq.path)
    t = np.asarray(seq.groundtruth.t_ns, dtype=np.int64)
    inside = (t >= imu_t[0]) & (t <= imu_t[-1])
    if inside.sum() < 2:
        raise InputError(f"IMU [{imu_t[0]}, {imu_t[-1]}] does not cover the ground truth span", _imu_file(seq))
    if not inside.all():
        log.info("using the %d of %d ground-truth timestamps inside the IMU span", int(inside.sum()), len(t))
    return t[inside]


def select_windows(ref_t_ns: np.ndarray, window_s: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(t0, t1) pairs: consecutive reference times, or back-to-back windows of ``window_s`` snapped to them."""
    ref = np.asarray(ref_t_ns, dtype=np.int64)
    if len(ref) < 2:
        raise InputError(f"need at least 2 timestamps to place windows on, got {len(ref)}")
    if window_s is None:
        return ref[:-1].copy(), ref[1:].copy()
    if not np.isfinite(window_s) or window_s <= 0:
        raise InputError(f"--window-s must be a positive number of seconds, got {window_s}")
    w = int(round(window_s * 1e9))
    t0s, t1s = [], []
    i = 0
    while True:
        target = int(ref[i]) + w
        if target > int(ref[-1]) + (int(ref[-1]) - int(ref[-2])) // 2:
            break
        j = int(np.searchsorted(ref, target))
        cand = [k for k in (j - 1, j) if i < k < len(ref)]
        if not cand:
            break
        j = min(cand, key=lambda k: abs(int(ref[k]) - target))
        t0s.append(int(ref[i]))
        t1s.append(int(ref[j]))
        i = j
    if not t0s:
        raise InputError(f"--window-s {window_s} is longer than the sequence ({(ref[-1] - ref[0]) / 1e9:.2f} s)")
    return np.asarray(t0s, dtype=np.int64), np.asarray(t1s, dtype=np.int64)


def sequence_proxies(seq: Sequence, *, window_s: float | None = None, init: str = "vio",
                     estimate: NavStateArrays | None = None) -> ProxySet:
    """IMU relative-pose proxies of ``seq`` (see the module docstring for windows and start states)."""
    if init not in INITS:
        raise InputError(f"unknown --init '{init}' (one of {', '.join(INITS)})")
    if init == "groundtruth":
        gt = seq.require_groundtruth()
    ref = _reference_times(seq, window_s, init)
    t0, t1 = select_windows(ref, window_s)
    if init == "vio" and estimate is None:
        estimate = vio_estimate(seq)
    samples, noise = imu_samples_of(seq), imu_noise_of(seq)
    max_gap = max_gap_ns_of(seq)
    if init == "groundtruth":
        covered = (t0 >= gt.t_ns[0]) & (t0 <= gt.t_ns[-1])
        if not covered.any():
            raise InputError(f"ground truth [{gt.t_ns[0]}, {gt.t_ns[-1]}] covers none of the window starts", seq.path)
        if not covered.all():
            log.warning("%d of %d windows start outside the ground truth and are left out",
                        int((~covered).sum()), len(t0))
        t0, t1 = t0[covered], t1[covered]
        starts = groundtruth_states(gt, t0, seq.path)
    else:
        starts = _estimate_states(seq, samples, noise, ref, t0, estimate, max_gap)
    T_body_cam = seq.camera.T_body_cam if seq.camera is not None else None
    try:
        w = relative_pose_proxies(samples, noise, starts, t1, T_body_cam=T_body_cam,
                                  T_body_imu=seq.imu.T_body_imu, max_gap_ns=max_gap)
    except BackendError as exc:
        raise InputError(str(exc), _imu_file(seq)) from None
    return ProxySet(t0_ns=w.t0_ns, t1_ns=w.t1_ns, T_body0_body1=w.T_body0_body1, T_cam0_cam1=w.T_cam0_cam1,
                    cov_body=w.cov_body, rel6_cam=rel6(w.T_cam0_cam1))


# run defaults the proxies' VIO does not take yet: a default that changes after a checkpoint ships goes here, so the
# checkpoint's documented command still gives its weights; a retrain that re-ships empties it. The shipped
# (session-31) checkpoint's proxies come from run's VIO with every current default but these: since session 39 run's
# window restarts take the marginal covariances from one joint marginal (VioConfig.window_marginals "joint"); the same
# covariances to ~1e-10 relative, but that moves 1-4 of the 1 800 float32 proxies of 9 of the 24 training seeds by
# one ulp, so the proxies keep GTSAM's per-variable marginals ("each"), bit for bit the session-31 start states.
# Session 41 made landmarks span longer (VioConfig.landmark_every 6, landmark_max_obs 20); the proxies keep 3 / 10, so
# the shipped checkpoint's documented training command gives the same weights. Session 44 made one IMU-bias variable
# span 6 frames (VioConfig.bias_every 6); the proxies keep a bias per frame (1), for the same reason. Session 46 made a
# new landmark enter with its track's latest 6 observations only (VioConfig.landmark_new_obs 6); the proxies keep all
# of them (10, their landmark_max_obs).
PROXY_VIO_OVERRIDES: dict = {"vio": VioConfig(window_marginals="each", landmark_every=3, landmark_max_obs=10,
                                              bias_every=1, landmark_new_obs=10)}


def vio_estimate_config():
    """The :class:`~ldyno.pipeline.RunConfig` of :func:`vio_estimate`: full image, ORB, VIO, init auto, no per-pair
    frontend figures (the states are all it needs; the same trajectory in about half the CPU), the rest ``run``'s
    defaults but :data:`PROXY_VIO_OVERRIDES` (so a changed default changes the estimate, and with it the proxies,
    the labels and the weights the documented training command gives; caches key on this config)."""
    from ldyno.pipeline import RunConfig
    return RunConfig(mask="none", backend="vio", init="auto", pair_figures=False, **PROXY_VIO_OVERRIDES)


def vio_estimate(seq: Sequence, progress: bool = False) -> NavStateArrays:
    """The project's own estimate of ``seq``: the visual-inertial smoother on the full image (mask none, ORB,
    init auto: a still start found in the IMU, else the start from motion; no ground truth is read), its states
    keyed by the camera timestamps of the frames (the camera–IMU offset taken off)."""
    from ldyno.pipeline import frame_times_imu, run_sequence
    cfg = vio_estimate_config()
    images = seq.require_images()
    res = run_sequence(seq, cfg, progress=progress)
    st = res.states
    offset_ns = int(frame_times_imu(images.t_ns[:1], cfg, seq)[0] - images.t_ns[0])
    log.info("%s: VIO on the full image for the proxy start states: %d states, init %s",
             seq.name, len(st.t_ns), res.record.get("init"))
    return NavStateArrays(t_ns=st.t_ns - offset_ns, T_world_body=st.T_world_body, velocity=st.velocity,
                          gyro_bias=st.gyro_bias, accel_bias=st.accel_bias)


def proxy_errors(p: ProxySet, gt: GroundTruth) -> dict | None:
    """Mean/median translation (m) and rotation (deg) error of the proxies' ``T_body0_body1`` against the ground
    truth's relative body poses over the same windows (windows outside the ground truth left out); None when
    no window is covered."""
    te, re = [], []
    for a, b, T in zip(p.t0_ns, p.t1_ns, p.T_body0_body1):
        Ta, Tb = gt.interpolate_pose(int(a)), gt.interpolate_pose(int(b))
        if Ta is None or Tb is None:
            continue
        truth = np.linalg.inv(Ta) @ Tb
        te.append(float(np.linalg.norm(T[:3, 3] - truth[:3, 3])))
        re.append(rotation_angle_deg(truth[:3, :3].T @ T[:3, :3]))
    if not te:
        return None
    return {"windows": len(te), "t_err_mean_m": float(np.mean(te)), "t_err_median_m": float(np.median(te)),
            "r_err_mean_deg": float(np.mean(re)), "r_err_median_deg": float(np.median(re))}


def _estimate_states(seq, samples, noise, ref, t0, estimate, max_gap) -> NavStateArrays:
    if estimate is None:
        try:
            start = still_start(samples, int(ref[0]), STILL_S, noise.gravity_m_s2)
            estimate = imu_only_trajectory(samples, noise, start, ref, T_body_imu=seq.imu.T_body_imu,
                                           max_gap_ns=max_gap)
        except BackendError as exc:
            raise InputError(str(exc), _imu_file(seq)) from None
    idx = np.searchsorted(estimate.t_ns, t0)
    ok = (idx < len(estimate.t_ns)) & (estimate.t_ns[np.minimum(idx, len(estimate.t_ns) - 1)] == t0)
    if not ok.all():
        raise InputError(f"the estimate has no state at {int((~ok).sum())} window start(s), first "
                         f"t={int(t0[~ok][0])}", seq.path)
    return NavStateArrays(t_ns=t0, T_world_body=estimate.T_world_body[idx], velocity=estimate.velocity[idx],
                          gyro_bias=estimate.gyro_bias[idx], accel_bias=estimate.accel_bias[idx])


def proxies_csv_text(p: ProxySet) -> str:
    q = matrix_to_quat_wxyz(p.T_body0_body1[:, :3, :3])
    lines = [CSV_HEADER]
    for k in range(len(p)):
        t = p.T_body0_body1[k, :3, 3]
        lines.append(f"{int(p.t0_ns[k])},{int(p.t1_ns[k])}," + ",".join(f"{v:.9f}" for v in (*t, *q[k])))
    return "\n".join(lines) + "\n"


def write_proxies(seq: Sequence, out_csv: str | Path, window_s: float | None = None, init: str = "vio",
                  force: bool = False) -> tuple[int, dict | None]:
    """Compute the proxies of ``seq`` and write them (body frame) to ``out_csv``; returns their count and their
    error against the ground truth (:func:`proxy_errors`; None without ground truth)."""
    out_csv = Path(out_csv)
    if out_csv.is_dir():
        raise InputError("is a folder, expected a CSV file path", out_csv)
    if out_csv.exists() and not force:
        raise InputError("file exists (use --force to replace it)", out_csv)
    proxies = sequence_proxies(seq, window_s=window_s, init=init)
    atomic_write_text(out_csv, proxies_csv_text(proxies))
    errors = proxy_errors(proxies, seq.groundtruth) if seq.groundtruth is not None else None
    return len(proxies), errors
