"""Configuration of the synthetic world (:class:`SynthConfig`) and its ``ldyno-vio synth`` flags."""

from __future__ import annotations

import argparse
import dataclasses
import re
from dataclasses import dataclass

from ldyno.errors import InputError

SCENES = ("room",)
CAMERAS = ("radtan", "equidistant")
FORMATS = ("euroc", "kitti")
MAX_DISTRACTORS = 4
_NOISE_RE = re.compile(r"^(\d+(\.\d*)?|\.\d+)x$")
# Bumped whenever the same config renders different bytes (scene, textures, renderer, noise); it is
# written into OUT/synth.yaml, so caches keyed on that file's text stay valid.
GENERATOR_VERSION = 1


@dataclass(frozen=True)
class SynthConfig:
    """Everything that determines a synthetic sequence; the same config gives the same bytes."""

    scene: str = "room"              # scene name; "room" = 8×6×3 m textured room with boxes and a pillar
    seed: int = 0                    # seeds trajectory phases, textures, distractor paths, IMU and image noise
    duration_s: float = 30.0         # length of the sequence in seconds (IMU, ground truth and camera span it)
    still_s: float = 2.0             # the body is exactly still for this long at the start (0 = moving at once)
    ramp_s: float = 2.0              # after the still start the motion fades in smoothly (C2) over this long
    distractors: int = 2             # number of independently moving objects (walker, door, drone, …), 0..4
    imu_noise: str = "euroc"         # "none" | "euroc" (ADIS16448 densities) | "<N>x" (EuRoC densities × N)
    format: str = "euroc"            # output layout: "euroc" (ASL + extras) or "kitti" (raw synced drive)
    width: int = 752                 # image width in pixels (intrinsics scale with width/752)
    height: int = 480                # image height in pixels (intrinsics scale with height/480)
    cam_rate_hz: float = 20.0        # camera frame rate; must divide the IMU rate
    imu_rate_hz: float = 200.0       # IMU and ground-truth rate
    distort: bool = True             # apply the camera's lens distortion to the stored images (False: pinhole)
    image_noise_std: float = 1.0     # std of seeded Gaussian pixel noise, in grey levels (0 = none)
    gyro_bias0_std: float = 1.0e-3   # std of the initial gyro bias (rad/s) at noise scale 1 ("euroc")
    accel_bias0_std: float = 1.0e-2  # std of the initial accelerometer bias (m/s²) at noise scale 1
    start_t_ns: int = 1_600_000_000_000_000_000  # timestamp of the first sample (ns, EuRoC-like epoch)
    camera: str = "radtan"           # lens: "radtan" (EuRoC cam0) | "equidistant" (TUM-VI-like Kannala–Brandt fisheye)

    def __post_init__(self) -> None:
        src = "synth config"
        if self.scene not in SCENES:
            raise InputError(f"unknown scene '{self.scene}' (one of {', '.join(SCENES)})", src)
        if self.camera not in CAMERAS:
            raise InputError(f"unknown camera '{self.camera}' (one of {', '.join(CAMERAS)})", src)
        if self.camera == "equidistant" and self.format == "kitti":
            raise InputError("camera equidistant cannot be written as KITTI (its images are rectified pinhole)", src)
        if self.format not in FORMATS:
            raise InputError(f"unknown format '{self.format}' (one of {', '.join(FORMATS)})", src)
        if not (self.duration_s > 0):
            raise InputError(f"duration_s must be > 0, got {self.duration_s}", src)
        if self.still_s < 0 or self.ramp_s < 0:
            raise InputError("still_s and ramp_s must be >= 0", src)
        if not 0 <= self.distractors <= MAX_DISTRACTORS:
            raise InputError(f"distractors must be in 0..{MAX_DISTRACTORS}, got {self.distractors}", src)
        imu_noise_scale(self.imu_noise)  # validates
        if self.width < 32 or self.height < 24:
            raise InputError(f"image size {self.width}x{self.height} is too small (min 32x24)", src)
        if self.cam_rate_hz <= 0 or self.imu_rate_hz <= 0:
            raise InputError("rates must be > 0", src)
        ratio = self.imu_rate_hz / self.cam_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise InputError(f"cam_rate_hz {self.cam_rate_hz} must divide imu_rate_hz {self.imu_rate_hz}", src)
        if self.duration_s * self.cam_rate_hz < 1 - 1e-9:
            raise InputError(f"duration_s {self.duration_s} is shorter than one camera period "
                             f"(1/{self.cam_rate_hz:g} s): need at least two frames", src)
        if self.image_noise_std < 0 or self.gyro_bias0_std < 0 or self.accel_bias0_std < 0:
            raise InputError("noise standard deviations must be >= 0", src)

    @property
    def noise_scale(self) -> float:
        """Multiplier of the EuRoC noise densities (0 for "none")."""
        return imu_noise_scale(self.imu_noise)


def imu_noise_scale(spec: str) -> float:
    """``"none"`` → 0, ``"euroc"`` → 1, ``"2x"``/``"0.5x"`` → the number; InputError otherwise."""
    if spec == "none":
        return 0.0
    if spec == "euroc":
        return 1.0
    if isinstance(spec, str) and _NOISE_RE.match(spec):
        return float(spec[:-1])
    raise InputError(f"imu_noise must be none, euroc or <N>x (e.g. 2x), got {spec!r}", "synth config")


def default_synth_config() -> SynthConfig:
    """The embedded default sequence (30 s room, 2 distractors, EuRoC IMU noise, seed 0)."""
    return SynthConfig()


def add_synth_arguments(p: argparse.ArgumentParser) -> None:
    """The ``synth`` flags (``--out``/``--force``/``--seed``/``--quiet`` come from the CLI's common set)."""
    d = SynthConfig()
    p.add_argument("--scene", default=d.scene, choices=SCENES, help="scene to render (default %(default)s)")
    p.add_argument("--duration-s", type=float, default=None,
                   help=f"sequence length in s (default {d.duration_s:g}; with --replay: the whole flight)")
    p.add_argument("--still-s", type=float, default=d.still_s, help="still start in s (default %(default)s)")
    p.add_argument("--distractors", type=int, default=None,
                   help=f"independently moving objects, 0..{MAX_DISTRACTORS} (default {d.distractors}; 3 with --replay)")
    p.add_argument("--imu-noise", default=d.imu_noise,
                   help="none | euroc | <N>x (EuRoC ADIS16448 densities times N) (default %(default)s)")
    p.add_argument("--format", default=d.format, choices=FORMATS, help="output layout (default %(default)s)")
    p.add_argument("--width", type=int, default=d.width, help="image width in px (default %(default)s)")
    p.add_argument("--height", type=int, default=d.height, help="image height in px (default %(default)s)")
    p.add_argument("--camera", default=d.camera, choices=CAMERAS,
                   help="lens: radtan = EuRoC cam0 (fx 458 at 752 px); equidistant = Kannala-Brandt fisheye "
                        "(TUM-VI cam0 k1..k4, fx 350 at 752 px, 123 deg across) (default %(default)s)")
    p.add_argument("--no-distortion", action="store_true", help="store undistorted (pinhole) images")
    p.add_argument("--image-noise", type=float, default=d.image_noise_std,
                   help="pixel noise std in grey levels (default %(default)s)")
    p.add_argument("--replay", metavar="SEQ", default=None,
                   help="render along the real flight of the EuRoC folder SEQ (needs imu0 and "
                        "state_groundtruth_estimate0), keeping its IMU unchanged; --distractors defaults to 3; a "
                        "flight larger than the 8x6x3 m room gets a larger room (recorded in synth.yaml)")
    p.add_argument("--cam-offset-ms", type=float, default=0.0,
                   help="with --replay: each frame this many ms after its IMU sample (default %(default)s)")
    p.add_argument("--room-m", type=float, nargs=3, metavar=("L", "W", "H"), default=None,
                   help="with --replay: a room at least this long, wide and high, in m (default: 8 6 3, grown to fit "
                        "the flight)")


def synth_config_from_args(args: argparse.Namespace) -> SynthConfig:
    """Map parsed ``synth`` flags onto :class:`SynthConfig` (InputError on bad values)."""
    d = default_synth_config()
    return dataclasses.replace(
        d, scene=args.scene, seed=args.seed, duration_s=d.duration_s if args.duration_s is None else args.duration_s,
        still_s=args.still_s, distractors=d.distractors if args.distractors is None else args.distractors,
        imu_noise=args.imu_noise, format=args.format, width=args.width, height=args.height,
        distort=not args.no_distortion, image_noise_std=args.image_noise, camera=args.camera)
