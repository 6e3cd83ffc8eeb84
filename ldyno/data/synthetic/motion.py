"""Body motion of the synthetic world: an analytic MAV-like trajectory, its IMU and ground truth.

The body (= IMU) flies a perturbed loop around the room centre at 1.1–1.7 m height while yawing
to look across the room (through the centre, where the distractors move, to the far wall); pitch
and roll wobble a few degrees. Position and Euler angles are sums of sinusoids of a warped time
``tau(t)``, so velocity, acceleration and angular rate are exact closed forms. ``tau`` is frozen
during the still start and fades in with a quintic (C2) ramp, so acceleration stays continuous.

IMU (DESIGN.md conventions, world z up, g_w = (0, 0, -9.81)):
  gyro  = body angular rate ω_b + b_g + n_g,   accel = R_wb^T (a_w - g_w) + b_a + n_a,
with white noise of discrete std ``density * sqrt(rate)`` and biases that start at a seeded value
and random-walk with std ``random_walk * sqrt(dt)`` per sample. The true biases go into the ground
truth. ``imu_noise="none"`` gives exact samples and zero biases.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ldyno.data.sequence import (EUROC_ADIS16448_NOISE, CameraModel, GroundTruth, ImuData, ImuNoise,
                                 matrix_to_quat_wxyz)
from ldyno.data.synthetic.config import SynthConfig

GRAVITY_M_S2 = 9.81
G_WORLD = np.array([0.0, 0.0, -GRAVITY_M_S2])

# EuRoC V1_01 cam0 (MT9M034 on the VI-sensor): intrinsics, radtan distortion and T_BS = T_body_cam.
EUROC_CAM0_K = np.array([[458.654, 0.0, 367.215], [0.0, 457.296, 248.375], [0.0, 0.0, 1.0]])
EUROC_CAM0_RADTAN = np.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05])
EUROC_CAM0_SIZE = (752, 480)
# Fisheye (``--camera equidistant``) on the same 752×480 sensor: TUM-VI cam0's Kannala–Brandt k1..k4
# (scale-free: theta_d = theta·(1 + k1·theta² + … + k4·theta⁸)) and its principal-point offset from
# the image centre, scaled by fx/190.98. TUM-VI's own fx (191 px at 512 px) images rays beyond 90°
# in its corners, which a pinhole render buffer cannot hold; fx = 350 px gives 123° across the
# rows' centre line and ~146° on the diagonal, with a buffer 3.5× the radtan one. 752×480 keeps
# the aspect ratio of the shipped checkpoint's 384×240 input, so ``--mask learned`` applies.
FISHEYE_K = np.array([[350.0, 0.0, 374.46], [0.0, 350.0, 242.07], [0.0, 0.0, 1.0]])
FISHEYE_KB4 = np.array([0.003482389402, 0.000715034845, -0.002053236141, 0.000202936736])
EUROC_T_BODY_CAM0 = np.array([
    [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
    [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
    [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
    [0.0, 0.0, 0.0, 1.0]])

# Body axes in the "flight" frame F (x forward, y left, z up): as on the EuRoC MAV, body x points
# up, body z forward (≈ the camera's optical axis), body y right.
R_F_BODY = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])

# Separate random streams per component, so that e.g. the duration does not change the scene.
STREAM_TRAJECTORY, STREAM_IMU, STREAM_SCENE, STREAM_DISTRACTORS, STREAM_IMAGE = 1, 2, 3, 4, 5


def component_rng(seed: int, stream: int, *extra: int) -> np.random.Generator:
    """The numpy Generator of one component (``stream``) of the world for ``seed``."""
    return np.random.default_rng([int(seed), int(stream), *map(int, extra)])


# -------------------------------------------------------------------------------- sinusoid sums

@dataclass(frozen=True)
class SineSum:
    """f(τ) = offset + Σ a_i sin(w_i τ + φ_i), with exact first and second derivatives."""

    offset: float
    amp: np.ndarray     # (K,)
    omega: np.ndarray   # (K,) rad per unit τ
    phase: np.ndarray   # (K,)

    def __call__(self, tau: np.ndarray, order: int = 0) -> np.ndarray:
        arg = np.multiply.outer(tau, self.omega) + self.phase
        if order == 0:
            return self.offset + np.sin(arg) @ self.amp
        if order == 1:
            return np.cos(arg) @ (self.amp * self.omega)
        if order == 2:
            return -np.sin(arg) @ (self.amp * self.omega ** 2)
        raise ValueError(order)


def _sines(offset: float, amps, omegas, rng: np.random.Generator) -> SineSum:
    amps = np.asarray(amps, float)
    return SineSum(offset, amps, np.asarray(omegas, float), rng.uniform(0, 2 * np.pi, len(amps)))


# ------------------------------------------------------------------------------------ time warp

@dataclass(frozen=True)
class TimeWarp:
    """τ(t): 0 while still, then ∫ smoothstep5; τ̇ ramps 0 → 1 over ``ramp_s`` with τ̈, τ⃛ continuous."""

    still_s: float
    ramp_s: float

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, float)
        u = t - self.still_s
        if self.ramp_s <= 0:
            tau = np.maximum(u, 0.0)
            return tau, (u > 0).astype(float), np.zeros_like(t)
        x = np.clip(u / self.ramp_s, 0.0, 1.0)
        h = x ** 3 * (10 - 15 * x + 6 * x ** 2)                   # τ̇
        dh = 30 * x ** 2 * (1 - x) ** 2 / self.ramp_s             # τ̈
        big_h = self.ramp_s * x ** 4 * (2.5 - 3 * x + x ** 2)     # ∫ h over the ramp
        tau = np.where(u > self.ramp_s, 0.5 * self.ramp_s + (u - self.ramp_s), big_h)
        return tau, h, dh


# ----------------------------------------------------------------------------------- trajectory

def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _rot_y(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rot_x(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


@dataclass(frozen=True)
class BodyState:
    """Body states at N times (world frame)."""

    p: np.ndarray          # (N,3) position, m
    v: np.ndarray          # (N,3) velocity, m/s
    a: np.ndarray          # (N,3) acceleration, m/s²
    R: np.ndarray          # (N,3,3) R_world_body
    omega_b: np.ndarray    # (N,3) body angular rate, rad/s

    def T_world_body(self) -> np.ndarray:
        T = np.tile(np.eye(4), (len(self.p), 1, 1))
        T[:, :3, :3] = self.R
        T[:, :3, 3] = self.p
        return T


@dataclass(frozen=True)
class Trajectory:
    """The analytic body trajectory; :meth:`state` evaluates it at times in seconds from the start."""

    x: SineSum
    y: SineSum
    z: SineSum
    look_x: SineSum          # look-at point the yaw turns to (xy), wandering near the room centre
    look_y: SineSum
    yaw_extra: SineSum       # small yaw oscillation on top of the look-at yaw
    pitch: SineSum           # positive = nose (optical axis) down
    roll: SineSum
    warp: TimeWarp

    @staticmethod
    def from_config(cfg: SynthConfig) -> "Trajectory":
        rng = component_rng(cfg.seed, STREAM_TRAJECTORY)
        w0 = rng.choice([-1.0, 1.0]) * 2 * np.pi / rng.uniform(16.0, 19.0)   # loop rate, either direction
        phase = rng.uniform(0, 2 * np.pi)
        rx, ry = rng.uniform(2.35, 2.6), rng.uniform(1.65, 1.8)
        x = SineSum(0.0, np.array([rx, 0.22]), np.array([w0, 2.3 * w0]),
                    np.array([phase + np.pi / 2, rng.uniform(0, 2 * np.pi)]))
        y = SineSum(0.0, np.array([ry, 0.18]), np.array([w0, 3.1 * w0]),
                    np.array([phase, rng.uniform(0, 2 * np.pi)]))
        return Trajectory(
            x=x, y=y,
            z=_sines(1.4, [0.25, 0.06], [0.41, 1.3], rng),
            look_x=_sines(0.0, [0.45], [0.23], rng),
            look_y=_sines(0.0, [0.3], [0.31], rng),
            yaw_extra=_sines(0.0, [0.12, 0.04], [0.9, 1.9], rng),
            pitch=_sines(0.06, [0.08, 0.03], [0.53, 1.7], rng),
            roll=_sines(0.0, [0.07, 0.025], [0.61, 2.1], rng),
            warp=TimeWarp(cfg.still_s, cfg.ramp_s))

    def state(self, t_s: np.ndarray) -> BodyState:
        t_s = np.atleast_1d(np.asarray(t_s, float))
        tau, dtau, ddtau = self.warp(t_s)
        P = np.stack([f(tau) for f in (self.x, self.y, self.z)], -1)
        P1 = np.stack([f(tau, 1) for f in (self.x, self.y, self.z)], -1)
        P2 = np.stack([f(tau, 2) for f in (self.x, self.y, self.z)], -1)
        v = P1 * dtau[:, None]
        a = P2 * (dtau ** 2)[:, None] + P1 * ddtau[:, None]

        ex, ey = self.look_x(tau) - P[:, 0], self.look_y(tau) - P[:, 1]
        ex1, ey1 = self.look_x(tau, 1) - P1[:, 0], self.look_y(tau, 1) - P1[:, 1]
        yaw = np.arctan2(ey, ex) + self.yaw_extra(tau)
        yaw1 = (ex * ey1 - ey * ex1) / (ex ** 2 + ey ** 2) + self.yaw_extra(tau, 1)
        pitch, pitch1 = self.pitch(tau), self.pitch(tau, 1)
        roll, roll1 = self.roll(tau), self.roll(tau, 1)

        Rz, Ry, Rx = _rot_z(yaw), _rot_y(pitch), _rot_x(roll)
        R = Rz @ Ry @ Rx @ R_F_BODY
        # ω_w = ψ̇ e_z + θ̇ R_z e_y + φ̇ R_z R_y e_x   (ZYX Euler rates), ω_b = R^T ω_w
        cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
        w_world = (yaw1[:, None] * np.array([0.0, 0.0, 1.0])
                   + pitch1[:, None] * np.stack([-sy, cy, np.zeros_like(cy)], -1)
                   + roll1[:, None] * np.stack([cy * cp, sy * cp, -sp], -1)) * dtau[:, None]
        omega_b = np.einsum("nji,nj->ni", R, w_world)
        return BodyState(p=P, v=v, a=a, R=R, omega_b=omega_b)


# --------------------------------------------------------------------------------------- motion

@dataclass(frozen=True)
class Motion:
    """Everything about the sequence but the pixels."""

    config: SynthConfig
    trajectory: Trajectory
    imu: ImuData               # 200 Hz samples (t_ns shared with the ground truth)
    groundtruth: GroundTruth   # 200 Hz true states, with true biases
    cam_t_ns: np.ndarray       # (F,) int64 frame timestamps (a subset of the IMU timestamps)
    camera: CameraModel        # cam0 model with T_body_cam

    def seconds(self, t_ns) -> np.ndarray:
        """Seconds since the first sample (what :meth:`Trajectory.state` takes)."""
        return (np.asarray(t_ns, dtype=np.int64) - self.config.start_t_ns) * 1e-9

    def T_world_body(self, t_ns) -> np.ndarray:
        """(N,4,4) exact body poses at ``t_ns`` (any times, not only sample times)."""
        return self.trajectory.state(self.seconds(np.atleast_1d(t_ns))).T_world_body()

    def T_world_cam(self, t_ns) -> np.ndarray:
        """(N,4,4) exact camera poses ``T_world_body @ T_body_cam``."""
        return self.T_world_body(t_ns) @ self.camera.T_body_cam


def synth_camera(cfg: SynthConfig) -> CameraModel:
    """The camera of ``cfg.camera`` scaled to ``cfg.width × cfg.height`` (distortion coefficients are
    scale-free): EuRoC cam0 (``radtan``) or the TUM-VI-like fisheye (``equidistant``); ``distort=False``
    keeps the intrinsics and drops the distortion (pinhole).

    Scaling keeps pixel centres consistent (``c' = (c + 0.5)·s - 0.5``), so a low-resolution render
    is the area-downsampled full-resolution one. The focal lengths scale with the width alone, so pixels stay
    square on another aspect ratio too (the horizontal field of view is kept; a 1240×376 render has KITTI's
    shape, fx ≈ fy ≈ 756 px and 28° vertically, against KITTI's 721 px and 29°); the principal point keeps its
    relative place.
    """
    base_K, base_dist = (EUROC_CAM0_K, EUROC_CAM0_RADTAN) if cfg.camera == "radtan" else (FISHEYE_K, FISHEYE_KB4)
    sx, sy = cfg.width / EUROC_CAM0_SIZE[0], cfg.height / EUROC_CAM0_SIZE[1]
    K = base_K.copy()
    K[0, 0] *= sx
    K[1, 1] *= sx
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    if cfg.distort:
        model, dist = cfg.camera, base_dist.copy()
    else:
        model, dist = "none", np.zeros(4)
    return CameraModel(width=cfg.width, height=cfg.height, K=K, distortion_model=model, distortion=dist,
                       T_body_cam=EUROC_T_BODY_CAM0.copy(), rate_hz=cfg.cam_rate_hz)


def sample_times_ns(cfg: SynthConfig) -> tuple[np.ndarray, np.ndarray]:
    """(IMU/ground-truth t_ns, camera t_ns): every IMU period from the start to ``duration_s``."""
    dt_ns = int(round(1e9 / cfg.imu_rate_hz))
    n = int(np.floor(cfg.duration_s * 1e9 / dt_ns + 1e-6)) + 1
    t = cfg.start_t_ns + np.arange(n, dtype=np.int64) * dt_ns
    step = int(round(cfg.imu_rate_hz / cfg.cam_rate_hz))
    return t, t[::step].copy()


def simulate_motion(cfg: SynthConfig) -> Motion:
    """Trajectory, IMU (with seeded noise and bias random walks), ground truth and camera times."""
    traj = Trajectory.from_config(cfg)
    t_ns, cam_t_ns = sample_times_ns(cfg)
    st = traj.state((t_ns - cfg.start_t_ns) * 1e-9)
    gyro = st.omega_b.copy()
    accel = np.einsum("nji,nj->ni", st.R, st.a - G_WORLD)

    n = len(t_ns)
    scale = cfg.noise_scale
    nom = EUROC_ADIS16448_NOISE
    bg = np.zeros((n, 3))
    ba = np.zeros((n, 3))
    if scale > 0:
        rng = component_rng(cfg.seed, STREAM_IMU)
        dt = 1.0 / cfg.imu_rate_hz
        bg0 = rng.normal(0, cfg.gyro_bias0_std * scale, 3)
        ba0 = rng.normal(0, cfg.accel_bias0_std * scale, 3)
        steps = rng.standard_normal((2, n - 1, 3))
        bg = bg0 + np.concatenate([np.zeros((1, 3)), np.cumsum(steps[0] * nom.gyro_random_walk * scale * np.sqrt(dt), 0)])
        ba = ba0 + np.concatenate([np.zeros((1, 3)), np.cumsum(steps[1] * nom.accel_random_walk * scale * np.sqrt(dt), 0)])
        white = rng.standard_normal((2, n, 3))
        gyro = gyro + bg + white[0] * nom.gyro_noise_density * scale / np.sqrt(dt)
        accel = accel + ba + white[1] * nom.accel_noise_density * scale / np.sqrt(dt)
        noise = ImuNoise(nom.gyro_noise_density * scale, nom.gyro_random_walk * scale,
                         nom.accel_noise_density * scale, nom.accel_random_walk * scale)
    else:
        # Exact samples; sensor.yaml still states the nominal ADIS16448 densities so that an
        # estimator built from them stays well-posed.
        noise = nom
    imu = ImuData(t_ns=t_ns, gyro_rad_s=gyro, accel_m_s2=accel, noise=noise, rate_hz=cfg.imu_rate_hz)
    gt = GroundTruth(t_ns=t_ns.copy(), positions_xyz=st.p, quat_wxyz=matrix_to_quat_wxyz(st.R),
                     velocity_m_s=st.v, gyro_bias=bg, accel_bias=ba)
    return Motion(config=cfg, trajectory=traj, imu=imu, groundtruth=gt, cam_t_ns=cam_t_ns, camera=synth_camera(cfg))
