"""IMU-only factor-graph baseline: priors on the first state + a CombinedImuFactor chain, optimised.

With no other information the optimum is IMU dead reckoning with a bias random walk: the reference
that every visual-inertial estimate is compared to.
"""

from __future__ import annotations

import logging

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from backend.errors import BackendError
from backend.imu import (DEFAULT_MAX_GAP_NS, ImuNoiseDensities, ImuSamples, NavStateArrays, StartState, bias,
                         check_pose, integrate, make_combined_params, navstate, pose_matrix)

log = logging.getLogger(__name__)

PRIOR_POSE_SIGMAS = np.array([1e-4] * 3 + [1e-4] * 3)  # rad, m: the start state is taken as known
PRIOR_VEL_SIGMA = 1e-4                                # m/s
PRIOR_BIAS_SIGMAS = np.array([1e-3] * 3 + [1e-4] * 3)   # accel m/s², gyro rad/s


STILL_BLOCK_S = 0.1              # still detection: the IMU is averaged over blocks this long (rotor vibration
                                 #   averages out; a real MAV idling on the ground shakes by ~1 m/s² sample to sample)
STILL_GYRO_STD_RAD_S = 0.02      # … still while the block means of the gyro vary by less than this (std, per axis)
STILL_ACCEL_STD_M_S2 = 0.25      # … and those of the accelerometer by less than this
# (EuRoC V1_01 idling: ≤ 0.007 rad/s and ≤ 0.10 m/s²; in flight ≥ 0.035 rad/s or ≥ 0.5 m/s² over 1 s windows)
STILL_GYRO_MEAN_RAD_S = 0.2      # … and the gyro's mean over the window is under this (norm): a still body's mean
                                 #   gyro is its bias, while a steady turn has steady block means too and passes the
                                 #   spread tests (0.3 rad/s at 0.3 s windows). Above the zero-rate offsets of the
                                 #   MEMS IMUs robots carry uncalibrated (±5 °/s per axis for the ICM-20948 and
                                 #   MPU-9250: a norm up to 0.15 rad/s; EuRoC's ADIS16448: a few mrad/s)


def still_duration_s(samples: ImuSamples, t_ns: int, window_s: float = 1.0, max_s: float = 10.0) -> float:
    """How long the body stays still from ``t_ns`` on, by the IMU alone (0.0 = not still for ``window_s``).

    A sliding ``window_s`` window (steps of one block) is still when the standard deviations of the block means
    of gyro and accelerometer stay under ``STILL_GYRO_STD_RAD_S`` / ``STILL_ACCEL_STD_M_S2`` and the gyro's mean is
    under ``STILL_GYRO_MEAN_RAD_S`` (a steady turn is not still); the still span is
    the union of the still windows that follow each other from ``t_ns``, at most ``max_s``. When the IMU after
    ``t_ns`` is shorter than ``window_s``, the window is all of it."""
    g, a, count = _block_means(samples, int(t_ns), int(round(max_s / STILL_BLOCK_S)))
    sparse = np.flatnonzero(count < 2)          # the blocks up to the first with fewer than 2 samples
    n = int(sparse[0]) if len(sparse) else len(count)
    g, a = g[:n], a[:n]
    if len(g) < 2:
        return 0.0
    w = min(int(round(window_s / STILL_BLOCK_S)), len(g))     # a sequence shorter than the window: all of it
    end = 0
    for i in range(0, len(g) - w + 1):
        if i > end:
            break
        gw = g[i:i + w]
        if (gw.std(0).max() < STILL_GYRO_STD_RAD_S and a[i:i + w].std(0).max() < STILL_ACCEL_STD_M_S2
                and np.linalg.norm(gw.mean(0)) < STILL_GYRO_MEAN_RAD_S):
            end = i + w
        elif i == 0:
            return 0.0
    return end * STILL_BLOCK_S


def still_start(samples: ImuSamples, t_ns: int, still_s: float = 1.0, gravity_m_s2: float = 9.81,
                estimate_gyro_bias: bool = False, average: str = "mean") -> StartState:
    """Start state from a still interval ``[t_ns, t_ns + still_s]``: roll/pitch from the mean specific force
    (which points up when still), yaw 0, position 0, velocity 0, zero accelerometer bias; the gyroscope bias is
    the mean gyro reading when ``estimate_gyro_bias`` (a still body does not turn), else zero.

    ``average``: "mean" over every sample, or "median": per axis, the median of the ``STILL_BLOCK_S`` block means
    (blocks from ``t_ns``; the last partial block left out), which a few blocks of motion at either end of the span
    do not move (a still span found in the IMU ends up to one detection window after the motion starts). Fewer
    than 3 whole blocks: the mean."""
    if average not in ("mean", "median"):
        raise BackendError(f"still_start: average must be mean or median, got {average!r}")
    t = samples.t_ns
    sel = (t >= t_ns) & (t <= t_ns + int(still_s * 1e9))
    if sel.sum() < 2:
        raise BackendError(f"no IMU samples in the still interval [{t_ns}, {t_ns + int(still_s * 1e9)}]")
    f, g = samples.accel_m_s2[sel].mean(axis=0), samples.gyro_rad_s[sel].mean(axis=0)
    n_blocks = int(np.floor(still_s / STILL_BLOCK_S + 1e-9))
    if average == "median" and n_blocks >= 3:
        gb, ab, count = _block_means(samples, int(t_ns), n_blocks)
        if np.count_nonzero(count) >= 3:
            g, f = np.median(gb[count > 0], axis=0), np.median(ab[count > 0], axis=0)
    n = np.linalg.norm(f)
    if n < 1e-6:
        raise BackendError("mean specific force over the still interval is zero: cannot find gravity")
    if abs(n - gravity_m_s2) > 0.5 or np.linalg.norm(g) > 0.1:
        log.warning("still start: the first %.1f s do not look still (|f| = %.2f m/s²); roll/pitch may be off",
                    still_s, n)
    R = rotation_between(f / n, np.array([0.0, 0.0, 1.0]))  # R_world_body: body "up" → world z
    z3 = np.zeros(3)
    bg = g.copy() if estimate_gyro_bias else z3.copy()
    return StartState(int(t_ns), pose_matrix(R, z3), z3.copy(), bg, z3.copy())


def _block_means(samples: ImuSamples, t_ns: int, n_blocks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gyro (n,3), accel (n,3), samples per block (n,)) over the ``n_blocks`` consecutive ``STILL_BLOCK_S`` blocks
    from ``t_ns`` (the still tests' unit); a block without samples has NaN means."""
    block_ns = int(round(STILL_BLOCK_S * 1e9))
    idx = np.searchsorted(samples.t_ns, int(t_ns) + block_ns * np.arange(n_blocks + 1, dtype=np.int64))
    g, a = np.full((n_blocks, 3), np.nan), np.full((n_blocks, 3), np.nan)
    count = np.diff(idx)
    for i in np.flatnonzero(count):
        g[i] = samples.gyro_rad_s[idx[i]:idx[i + 1]].mean(axis=0)
        a[i] = samples.accel_m_s2[idx[i]:idx[i + 1]].mean(axis=0)
    return g, a, count


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation R with R a = b (unit vectors)."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1 + 1e-12:
        axis = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def imu_only_trajectory(samples: ImuSamples, noise: ImuNoiseDensities, start: StartState, t_ns: np.ndarray, *,
                        T_body_imu: np.ndarray | None = None,
                        max_gap_ns: int = DEFAULT_MAX_GAP_NS) -> NavStateArrays:
    """Optimised IMU-only states at ``t_ns`` (increasing, none before ``start.t_ns``)."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    if t_ns.ndim != 1 or len(t_ns) == 0 or np.any(np.diff(t_ns) <= 0):
        raise BackendError("state timestamps must be a non-empty strictly increasing 1-D array")
    if t_ns[0] < start.t_ns:
        raise BackendError(f"first state time {t_ns[0]} is before the start state's time {start.t_ns}")
    times = t_ns if t_ns[0] == start.t_ns else np.concatenate([[start.t_ns], t_ns])
    check_pose(start.T_world_body, "start T_world_body")

    params = make_combined_params(noise, T_body_imu)
    pim = gtsam.PreintegratedCombinedMeasurements(params, gtsam.imuBias.ConstantBias())
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    b0 = bias(start.gyro_bias, start.accel_bias)
    x = navstate(start.T_world_body, start.v_world)
    graph.add(gtsam.PriorFactorPose3(X(0), x.pose(), gtsam.noiseModel.Diagonal.Sigmas(PRIOR_POSE_SIGMAS)))
    graph.add(gtsam.PriorFactorVector(V(0), x.velocity(), gtsam.noiseModel.Isotropic.Sigma(3, PRIOR_VEL_SIGMA)))
    graph.add(gtsam.PriorFactorConstantBias(B(0), b0, gtsam.noiseModel.Diagonal.Sigmas(PRIOR_BIAS_SIGMAS)))
    values.insert(X(0), x.pose())
    values.insert(V(0), x.velocity())
    values.insert(B(0), b0)
    for i in range(1, len(times)):
        pim.resetIntegrationAndSetBias(b0)
        integrate(pim, samples, int(times[i - 1]), int(times[i]), max_gap_ns,
                  gyro_bias=start.gyro_bias, accel_bias=start.accel_bias)
        graph.add(gtsam.CombinedImuFactor(X(i - 1), V(i - 1), X(i), V(i), B(i - 1), B(i), pim))
        x = pim.predict(x, b0)
        values.insert(X(i), x.pose())
        values.insert(V(i), x.velocity())
        values.insert(B(i), b0)
    if log.isEnabledFor(logging.DEBUG):
        log.debug("imu-only: %d states, graph error before optimisation %.6g", len(times), graph.error(values))
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, gtsam.LevenbergMarquardtParams()).optimize()
    if log.isEnabledFor(logging.DEBUG):
        log.debug("imu-only: graph error after optimisation %.6g", graph.error(result))
    return _extract(result, times, len(times) - len(t_ns))


def _extract(values: gtsam.Values, times: np.ndarray, skip: int) -> NavStateArrays:
    n = len(times) - skip
    T = np.zeros((n, 4, 4))
    vel = np.zeros((n, 3))
    bg = np.zeros((n, 3))
    ba = np.zeros((n, 3))
    for k in range(n):
        i = k + skip
        T[k] = values.atPose3(X(i)).matrix()
        vel[k] = values.atVector(V(i))
        b = values.atConstantBias(B(i))
        bg[k] = b.gyroscope()
        ba[k] = b.accelerometer()
    return NavStateArrays(t_ns=np.asarray(times[skip:], dtype=np.int64), T_world_body=T, velocity=vel,
                          gyro_bias=bg, accel_bias=ba)
