"""The one in-memory form of a data set: :class:`Sequence` (camera, IMU, images, ground truth, extras).

Conventions (DESIGN.md): time is ``int64`` nanoseconds ``t_ns``; poses are 4×4 ``T_a_b``
(``p_a = T_a_b @ p_b``); quaternions are ``wxyz``; images are ``uint8`` H×W grayscale.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from ldyno.errors import ImageDecodeError, InputError

_DECODE_LOCK = threading.Lock()


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera with radial-tangential (``radtan``: k1,k2,p1,p2) or ``equidistant`` (k1..k4) distortion."""

    width: int                    # image width in pixels
    height: int                   # image height in pixels
    K: np.ndarray                 # 3×3 intrinsic matrix [[fx,0,cx],[0,fy,cy],[0,0,1]]
    distortion_model: str         # "radtan" | "equidistant" | "none"
    distortion: np.ndarray        # distortion coefficients (4,) in OpenCV order for the model
    T_body_cam: np.ndarray        # 4×4 pose of the camera in the body (IMU) frame
    rate_hz: float                # nominal frame rate

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    def undistort_points(self, keypoints_px: np.ndarray) -> np.ndarray:
        """Distorted pixel coordinates N×2 → normalised image coordinates N×2 (z = 1)."""
        from frontend.camera import undistort_points
        return undistort_points(keypoints_px, self.K, self.distortion, self.distortion_model)

    def distort_normalized(self, xy_norm: np.ndarray) -> np.ndarray:
        """Normalised coordinates N×2 (z = 1) → distorted pixel coordinates N×2."""
        from frontend.camera import distort_normalized
        return distort_normalized(xy_norm, self.K, self.distortion, self.distortion_model)


@dataclass(frozen=True)
class ImuNoise:
    """Continuous-time IMU noise densities, as in EuRoC ``sensor.yaml``."""

    gyro_noise_density: float     # rad/s/√Hz (white noise)
    gyro_random_walk: float       # rad/s²/√Hz (bias diffusion)
    accel_noise_density: float    # m/s²/√Hz (white noise)
    accel_random_walk: float      # m/s³/√Hz (bias diffusion)


EUROC_ADIS16448_NOISE = ImuNoise(1.6968e-04, 1.9393e-05, 2.0e-3, 3.0e-3)


@dataclass(frozen=True)
class ImuData:
    """IMU samples in the IMU frame: angular rate and specific force."""

    t_ns: np.ndarray              # (N,) int64, strictly increasing
    gyro_rad_s: np.ndarray        # (N,3) float64
    accel_m_s2: np.ndarray        # (N,3) float64
    noise: ImuNoise               # noise densities and random walks
    rate_hz: float                # nominal sample rate
    T_body_imu: np.ndarray = field(default_factory=lambda: np.eye(4))  # 4×4

    def __len__(self) -> int:
        return len(self.t_ns)


@dataclass(frozen=True)
class GroundTruth:
    """Ground-truth body states ``T_world_body`` with velocity and IMU biases (NaN where unknown)."""

    t_ns: np.ndarray              # (N,) int64
    positions_xyz: np.ndarray     # (N,3) world position of the body, m
    quat_wxyz: np.ndarray         # (N,4) orientation of the body in the world
    velocity_m_s: np.ndarray      # (N,3) world velocity, m/s
    gyro_bias: np.ndarray         # (N,3) rad/s
    accel_bias: np.ndarray        # (N,3) m/s²

    def __len__(self) -> int:
        return len(self.t_ns)

    def T_world_body(self, i: int) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = quat_wxyz_to_matrix(self.quat_wxyz[i])
        T[:3, 3] = self.positions_xyz[i]
        return T

    def poses(self) -> np.ndarray:
        """(N,4,4) all ``T_world_body``."""
        out = np.tile(np.eye(4), (len(self), 1, 1))
        out[:, :3, :3] = quat_wxyz_to_matrix(self.quat_wxyz)
        out[:, :3, 3] = self.positions_xyz
        return out

    def index_of(self, t_ns: int, tol_ns: int = 1_000_000) -> int | None:
        """Index of the row nearest ``t_ns`` if within ``tol_ns``, else None."""
        j = int(np.searchsorted(self.t_ns, t_ns))
        best = None
        for k in (j - 1, j):
            if 0 <= k < len(self.t_ns) and abs(int(self.t_ns[k]) - int(t_ns)) <= tol_ns:
                if best is None or abs(int(self.t_ns[k]) - t_ns) < abs(int(self.t_ns[best]) - t_ns):
                    best = k
        return best

    def interpolate_pose(self, t_ns: int) -> np.ndarray | None:
        """``T_world_body`` at ``t_ns`` (linear position, slerp rotation); None outside the span."""
        t = self.t_ns
        if len(t) == 0 or t_ns < t[0] or t_ns > t[-1]:
            return None
        j = int(np.searchsorted(t, t_ns))
        if t[min(j, len(t) - 1)] == t_ns:
            return self.T_world_body(min(j, len(t) - 1))
        a, b = j - 1, j
        s = (t_ns - int(t[a])) / float(int(t[b]) - int(t[a]))
        q = slerp_wxyz(self.quat_wxyz[a], self.quat_wxyz[b], s)
        T = np.eye(4)
        T[:3, :3] = quat_wxyz_to_matrix(q)
        T[:3, 3] = (1 - s) * self.positions_xyz[a] + s * self.positions_xyz[b]
        return T


@dataclass(frozen=True)
class ImageStream:
    """cam0 frames: timestamps and file paths, decoded lazily by :meth:`load`."""

    t_ns: np.ndarray                      # (N,) int64
    paths: tuple[Path, ...]               # one PNG per frame
    width: int                            # expected width
    height: int                           # expected height
    depth_paths: Optional[tuple[Optional[Path], ...]] = None         # uint16 mm z-depth per frame
    dynamic_mask_paths: Optional[tuple[Optional[Path], ...]] = None  # uint8, 255 = moving object

    def __len__(self) -> int:
        return len(self.t_ns)

    def load(self, i: int) -> np.ndarray:
        """Frame ``i`` as uint8 H×W; InputError if it does not decode or has the wrong size."""
        return _read_image(self.paths[i], cv2.IMREAD_UNCHANGED, np.uint8, self.width, self.height)

    def load_depth_m(self, i: int) -> np.ndarray | None:
        """z-depth in metres (float32 H×W, 0 = no surface) or None when the sequence has none."""
        if self.depth_paths is None or self.depth_paths[i] is None:
            return None
        raw = _read_image(self.depth_paths[i], cv2.IMREAD_UNCHANGED, np.uint16, self.width, self.height)
        return raw.astype(np.float32) / 1000.0

    def load_dynamic_mask(self, i: int) -> np.ndarray | None:
        """bool H×W, True on independently moving objects, or None when absent."""
        if self.dynamic_mask_paths is None or self.dynamic_mask_paths[i] is None:
            return None
        raw = _read_image(self.dynamic_mask_paths[i], cv2.IMREAD_UNCHANGED, np.uint8, self.width, self.height)
        return raw > 127

    # computed once per stream (the frame loop asks every frame: a pass over all paths each time was O(frames²))
    @functools.cached_property
    def has_depth(self) -> bool:
        return self.depth_paths is not None and all(p is not None for p in self.depth_paths)

    @functools.cached_property
    def has_dynamic_mask(self) -> bool:
        return self.dynamic_mask_paths is not None and all(p is not None for p in self.dynamic_mask_paths)

    def prefetch(self, indices, *, depth: bool | Collection[int] = False,
                 dynamic_mask: bool | Collection[int] = False, ahead: int = 2, keep: int = 3,
                 skip_undecodable: bool = False) -> "FramePrefetcher":
        """A :class:`FramePrefetcher` that decodes ``indices`` (in that order) ``ahead`` frames early and holds the
        last ``keep`` asked for (``depth``, ``dynamic_mask``: with every frame, or with the frames in that
        collection)."""
        return FramePrefetcher(self, indices, depth=depth, dynamic_mask=dynamic_mask, ahead=ahead, keep=keep,
                               skip_undecodable=skip_undecodable)


class FramePrefetcher:
    """Decodes the frames a loop will ask for (image, and depth / dynamic mask if asked) in one background
    thread, ``ahead`` frames before they are needed: PNG decoding (3–6 ms per file) then overlaps the
    caller's work on the other core (OpenCV releases the GIL while it decodes). ``depth`` / ``dynamic_mask``: True
    (with every frame) or the frame indices whose depth / dynamic mask to decode with them. The load methods return
    exactly what :class:`ImageStream`'s do, raise the same errors, and decode on the spot any frame that was
    not planned; the last ``keep`` frames asked for stay available (a caller that asks for frames ahead of the one
    it works on, and reads earlier ones again, sets it to cover them). Use as a context manager or call
    :meth:`close`. Memory: at most ``ahead`` + ``keep`` decoded frames.

    ``skip_undecodable``: a cam0 image that does not decode (:class:`ImageDecodeError`) is reported instead
    of raised: :meth:`load` returns None for that frame (its depth / dynamic mask too) and :attr:`skipped`
    maps its index to the error. Any other failure (missing file, wrong size or dtype) still raises."""

    def __init__(self, images: ImageStream, indices, *, depth: bool | Collection[int] = False,
                 dynamic_mask: bool | Collection[int] = False, ahead: int = 2, keep: int = 3,
                 skip_undecodable: bool = False):
        from concurrent.futures import ThreadPoolExecutor
        self.images = images
        self.skip_undecodable = skip_undecodable
        self.skipped: dict[int, ImageDecodeError] = {}   # frame index → why it did not decode (skip mode)
        self.order = [int(i) for i in indices]
        self.pos = {i: n for n, i in enumerate(self.order)}
        self.depth, self.dynamic_mask = self._which(depth), self._which(dynamic_mask)
        self.ahead = max(0, int(ahead))
        self.keep = max(1, int(keep))
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ldyno-decode") if self.ahead else None
        self._futures: dict = {}
        self._done: dict = {}
        self._schedule(0)

    @staticmethod
    def _which(asked: bool | Collection[int]):
        """A test ``frame index → decode it too`` from True / False / a collection of frame indices."""
        if isinstance(asked, bool):
            return lambda i: asked
        chosen = frozenset(int(i) for i in asked)
        return chosen.__contains__

    def _bundle(self, i: int):
        im = self.images
        try:
            img = im.load(i)
        except ImageDecodeError as exc:
            if not self.skip_undecodable:
                raise
            return None, None, None, exc
        return (img, im.load_depth_m(i) if self.depth(i) else None,
                im.load_dynamic_mask(i) if self.dynamic_mask(i) else None, None)

    def _schedule(self, start: int) -> None:
        if self._pool is None:
            return
        for i in self.order[start:start + self.ahead]:
            if i not in self._futures and i not in self._done:
                self._futures[i] = self._pool.submit(self._bundle, i)

    def _get(self, i: int):
        i = int(i)
        if i in self._done:
            return self._done[i]
        fut = self._futures.pop(i, None)
        bundle = fut.result() if fut is not None else self._bundle(i)
        if bundle[3] is not None:
            self.skipped[i] = bundle[3]
        self._done[i] = bundle
        while len(self._done) > self.keep:
            self._done.pop(next(iter(self._done)))
        if i in self.pos:
            self._schedule(self.pos[i] + 1)
        return bundle

    def load(self, i: int) -> np.ndarray | None:
        """Frame ``i``; None only in skip mode, for a frame that does not decode (see :attr:`skipped`)."""
        return self._get(i)[0]

    def load_depth_m(self, i: int) -> np.ndarray | None:
        return self._get(i)[1] if self.depth(int(i)) or int(i) in self.skipped else self.images.load_depth_m(i)

    def load_dynamic_mask(self, i: int) -> np.ndarray | None:
        return (self._get(i)[2] if self.dynamic_mask(int(i)) or int(i) in self.skipped else
                self.images.load_dynamic_mask(i))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._futures.clear()

    def __enter__(self) -> "FramePrefetcher":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _imdecode_quiet(buf: np.ndarray, flag: int) -> np.ndarray | None:
    """``cv2.imdecode`` with OpenCV's own logging silenced (a broken PNG otherwise logs WARN/ERROR lines to
    stderr next to our one ``error:`` line); the previous log level is restored."""
    logging_ = cv2.utils.logging
    with _DECODE_LOCK:       # the log level is process-wide: one decode at a time (FramePrefetcher's thread)
        previous = logging_.getLogLevel()
        logging_.setLogLevel(logging_.LOG_LEVEL_SILENT)
        try:
            return cv2.imdecode(buf, flag)
        finally:
            logging_.setLogLevel(previous)


def _read_image(path: Path, flag: int, dtype, width: int, height: int) -> np.ndarray:
    """Decode ``path`` (read by Python, decoded by OpenCV from memory, quietly).

    Colour images become grayscale; the dtype and the size must match. Every failure is an
    InputError naming the file.
    """
    path = Path(path)
    try:     # read() lets other threads run while it waits for the file (np.fromfile holds the GIL throughout)
        with open(path, "rb") as fh:
            buf = np.frombuffer(fh.read(), dtype=np.uint8)
    except FileNotFoundError:
        raise InputError("image file does not exist", path) from None
    except OSError as exc:
        raise InputError(f"cannot read image ({exc.strerror or exc})", path) from None
    img = _imdecode_quiet(buf, flag) if len(buf) else None
    if img is None:
        raise ImageDecodeError("image fails to decode (empty, truncated or not an image)", path)
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    if img.dtype != dtype:
        raise InputError(f"image has dtype {img.dtype}, expected {np.dtype(dtype)}", path)
    if img.shape != (height, width):
        raise InputError(f"image is {img.shape[1]}x{img.shape[0]}, expected {width}x{height}", path)
    return img


@dataclass(frozen=True)
class Sequence:
    """One recorded (or rendered) sequence, whatever the source format."""

    name: str                                 # sequence name (folder name)
    dataset: str                              # "euroc" | "kitti" | "synthetic" | "rosbag"
    path: Path                                # where it was read from
    imu: ImuData                              # IMU samples (always present)
    camera: Optional[CameraModel] = None      # cam0 model (None for IMU-only folders)
    images: Optional[ImageStream] = None      # cam0 frames (None for IMU-only folders)
    groundtruth: Optional[GroundTruth] = None # ground truth, when the data set has it
    cam_imu_offset_ns: int = 0                # camera clock offset: t_imu = t_cam + this (Kalibr's
                                              #   timeshift_cam_imu); recorded, not applied to t_ns

    def require_images(self) -> ImageStream:
        if self.images is None or self.camera is None:
            raise InputError("sequence has no cam0 images (this command needs them)", self.path)
        return self.images

    def require_groundtruth(self) -> GroundTruth:
        if self.groundtruth is None:
            raise InputError("sequence has no ground truth (this command needs it)", self.path)
        return self.groundtruth


# ---------------------------------------------------------------------------------------------
# Small rotation helpers shared by readers and the generator (numpy only).

def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """(…,4) unit quaternions wxyz → (…,3,3) rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], axis=-1)
    return R.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(…,3,3) rotation matrices → (…,4) unit quaternions wxyz with w ≥ 0."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((len(flat), 4))
    for i, m in enumerate(flat):
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        if tr > 0:
            s = np.sqrt(tr + 1.0) * 2
            out[i] = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
            out[i] = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        elif m[1, 1] > m[2, 2]:
            s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
            out[i] = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        else:
            s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
            out[i] = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    out[out[:, 0] < 0] *= -1
    return out.reshape(R.shape[:-2] + (4,))


def slerp_wxyz(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    q0 = np.asarray(q0, float) / np.linalg.norm(q0)
    q1 = np.asarray(q1, float) / np.linalg.norm(q1)
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - s) * th) * q0 + np.sin(s * th) * q1) / np.sin(th)
