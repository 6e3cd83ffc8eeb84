"""``ldyno-vio synth --replay SEQ``: the real IMU and ground-truth flight of an EuRoC folder, with cam0
(plus depth and dynamic masks) rendered along that flight in the synthetic room.

What is real and what is rendered:
- ``imu0/`` is copied byte for byte (real noise, biases, vibration and timing).
- ``state_groundtruth_estimate0`` keeps its timestamps and biases; positions, orientations and velocities
  are mapped into the room by one rigid motion ``T_room_src`` (a rotation about z and a shift), which keeps
  gravity along −z, so the real IMU stays consistent with it.
- cam0 uses the source's own camera model (intrinsics, distortion, ``T_BS``) when it has one, else EuRoC's.
  Frames are taken at IMU sample times at ``cam_rate_hz`` (as EuRoC's cam0, whose stamps are the IMU's),
  optionally ``cam_offset_ms`` later; the body pose at a frame time is the ground truth interpolated there
  (cubic Hermite position from the ground-truth velocities, slerp orientation).

Fitting the flight into the room (:func:`place_flight`, :func:`fit_flight`): the rotation about z (5° steps) and
shift that centre the camera path's bounding box in the room and maximise its clearance to the walls. A flight that
keeps no ``WALL_MARGIN_M`` from the walls of the default 8 × 6 × 3 m room at any rotation (EuRoC's machine-hall
flights) gets a larger room instead: at the rotation that needs the least floor, as long and wide (and, where the
flight needs it, as high) as the path plus ``GROWN_ROOM_PAD_M`` on each side. Static furniture the
camera passes within ``clearance_m`` of is left out, and each distractor whose swept volume comes that close
is moved to the nearest free spot (0.25 m grid; turned by 90°, or on a shorter lane, if it fits only so),
or left out when there is none. The fit is recorded in
``synth.yaml``.
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ldyno.config import dump_yaml
from ldyno.data.sequence import CameraModel, GroundTruth, Sequence, quat_wxyz_to_matrix, matrix_to_quat_wxyz, slerp_wxyz
from ldyno.data.synthetic.config import GENERATOR_VERSION, MAX_DISTRACTORS, SynthConfig
from ldyno.data.synthetic.motion import synth_camera
from ldyno.data.synthetic.scene import DEFAULT_ROOM_M, Scene, SceneObject, build_scene, room_bounds
from ldyno.errors import InputError

log = logging.getLogger(__name__)

WALL_MARGIN_M = 0.3      # the camera path must stay at least this far from walls, floor and ceiling
GROWN_ROOM_PAD_M = 1.5   # a room grown for a flight leaves this much between the path and each wall (and the
                         #   ceiling, when the height has to grow; the floor stays where the flight's heights put it)
GRID_STEP_M = 0.25       # search step when moving a distractor off the path
LANE_SCALES = (1.0, 0.6, 0.35)  # a distractor that fits nowhere moves along a lane shrunk by these factors


@dataclass(frozen=True)
class ReplayConfig:
    """Everything that determines a replay sequence besides the source folder's files."""

    source: str                      # EuRoC folder (holding mav0/) with imu0 and state_groundtruth_estimate0
    seed: int = 0                    # seeds textures, distractor paths and image noise (as in synth)
    distractors: int = 3             # independently moving objects, 0..4 (moved off the flight path if needed)
    cam_rate_hz: float = 20.0        # frame rate; frames are every (imu rate / cam rate)-th IMU sample
    cam_offset_ms: float = 0.0       # each frame this long after its IMU sample (camera–IMU sampling offset)
    duration_s: float | None = None  # render only the first this many seconds of the flight (None = all)
    image_noise_std: float = 1.0     # std of seeded Gaussian pixel noise, in grey levels
    clearance_m: float = 0.5         # furniture and distractors stay at least this far from the camera path
    room_m: tuple[float, float, float] | None = None   # the room at least this long, wide and high (m); None: the
                                     #   default 8 × 6 × 3 m, grown to fit a flight that does not fit in it

    def __post_init__(self) -> None:
        src = "replay config"
        if not 0 <= self.distractors <= MAX_DISTRACTORS:
            raise InputError(f"distractors must be in 0..{MAX_DISTRACTORS}, got {self.distractors}", src)
        if not self.cam_rate_hz > 0:
            raise InputError(f"cam_rate_hz must be > 0, got {self.cam_rate_hz}", src)
        if not np.isfinite(self.cam_offset_ms) or self.cam_offset_ms < 0:
            raise InputError(f"cam_offset_ms must be a finite number >= 0, got {self.cam_offset_ms}", src)
        if self.duration_s is not None and not self.duration_s > 0:
            raise InputError(f"duration_s must be > 0, got {self.duration_s}", src)
        if self.image_noise_std < 0 or self.clearance_m < 0:
            raise InputError("image_noise_std and clearance_m must be >= 0", src)
        if self.room_m is not None:
            try:
                room = tuple(float(v) for v in self.room_m)
            except (TypeError, ValueError):
                room = ()
            if len(room) != 3 or not all(np.isfinite(room)) or any(r < d for r, d in zip(room, DEFAULT_ROOM_M)):
                raise InputError(f"room_m must be three finite lengths of at least {DEFAULT_ROOM_M} m "
                                 f"(length, width, height), got {list(self.room_m)}", src)
            object.__setattr__(self, "room_m", room)

    def synth_config(self) -> SynthConfig:
        """The synthetic-world settings the scene and renderer take (seed, distractors, noise)."""
        return SynthConfig(seed=self.seed, distractors=self.distractors, image_noise_std=self.image_noise_std)


@dataclass(frozen=True)
class FlightFit:
    """How the flight was placed in the room."""

    yaw_deg: float                   # rotation of the source world about z
    shift_m: tuple[float, float, float]  # then this translation
    wall_clearance_m: float          # smallest distance of the camera path to a wall, floor or ceiling
    room_m: tuple[float, float, float]   # the room's length, width, height (the default 8 × 6 × 3, or grown)
    removed: tuple[str, ...]         # objects left out (too close to the path)
    moved: tuple[tuple[str, float, float, float, float], ...]  # distractors moved: (name, dx m, dy m,
                                     #   turn deg, lane scale)

    @property
    def T_room_src(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = _rot_z(self.yaw_deg)
        T[:3, 3] = self.shift_m
        return T


def _rot_z(yaw_deg: float) -> np.ndarray:
    """3×3 rotation by ``yaw_deg`` about z."""
    a = np.radians(yaw_deg)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


class ReplayMotion:
    """The replayed flight in room coordinates, with the interface :class:`~.render.Renderer` uses."""

    def __init__(self, groundtruth: GroundTruth, camera: CameraModel, cam_t_ns: np.ndarray):
        self.groundtruth = groundtruth
        self.camera = camera
        self.cam_t_ns = np.asarray(cam_t_ns, dtype=np.int64)
        self.t0_ns = int(self.cam_t_ns[0])

    def seconds(self, t_ns) -> np.ndarray:
        """Seconds since the first frame (the distractors' clock)."""
        return (np.asarray(t_ns, dtype=np.int64) - self.t0_ns) * 1e-9

    def T_world_body(self, t_ns) -> np.ndarray:
        """(N,4,4) body poses at ``t_ns`` (inside the ground-truth span)."""
        return np.stack([interpolate_pose_hermite(self.groundtruth, int(t)) for t in np.atleast_1d(t_ns)])

    def T_world_cam(self, t_ns) -> np.ndarray:
        return self.T_world_body(t_ns) @ self.camera.T_body_cam


def interpolate_pose_hermite(gt: GroundTruth, t_ns: int) -> np.ndarray:
    """``T_world_body`` at ``t_ns``: cubic Hermite position (ground-truth velocities as tangents; linear where a
    velocity is not finite), slerp orientation. InputError outside the ground-truth span."""
    t = gt.t_ns
    if t_ns < t[0] or t_ns > t[-1]:
        raise InputError(f"time {t_ns} is outside the ground truth [{t[0]}, {t[-1]}]")
    j = int(np.searchsorted(t, t_ns))
    T = np.eye(4)
    if t[j] == t_ns:
        T[:3, :3] = quat_wxyz_to_matrix(gt.quat_wxyz[j])
        T[:3, 3] = gt.positions_xyz[j]
        return T
    a, b = j - 1, j
    h = (int(t[b]) - int(t[a])) * 1e-9
    s = (t_ns - int(t[a])) / float(int(t[b]) - int(t[a]))
    p0, p1 = gt.positions_xyz[a], gt.positions_xyz[b]
    v0, v1 = gt.velocity_m_s[a], gt.velocity_m_s[b]
    if np.all(np.isfinite(v0)) and np.all(np.isfinite(v1)):
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        T[:3, 3] = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1
    else:
        T[:3, 3] = (1 - s) * p0 + s * p1
    T[:3, :3] = quat_wxyz_to_matrix(slerp_wxyz(gt.quat_wxyz[a], gt.quat_wxyz[b], s))
    return T


def frame_times(imu_t_ns: np.ndarray, gt_t_ns: np.ndarray, cam_rate_hz: float, imu_rate_hz: float,
                cam_offset_ms: float, duration_s: float | None) -> np.ndarray:
    """Frame times: every ``imu/cam``-th IMU sample (phase: the sample nearest the first ground-truth row),
    plus the offset, kept inside the ground-truth span (and the first ``duration_s`` seconds)."""
    step = max(1, int(round(imu_rate_hz / cam_rate_hz)))
    i0 = int(np.argmin(np.abs(imu_t_ns - gt_t_ns[0])))
    t = imu_t_ns[i0::step] + int(round(cam_offset_ms * 1e6))
    t = t[(t >= gt_t_ns[0]) & (t <= gt_t_ns[-1])]
    if duration_s is not None and len(t):
        t = t[t <= t[0] + int(round(duration_s * 1e9))]
    return t.astype(np.int64)


def _aabb_distance(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Smallest distance of points (N,3) to the box [lo, hi] (0 inside)."""
    d = np.maximum(np.maximum(lo - points, points - hi), 0.0)
    return float(np.sqrt((d ** 2).sum(1)).min())


def _boxes_overlap(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray], gap: float = 0.05) -> bool:
    return bool(np.all(a[0] - gap < b[1]) and np.all(b[0] - gap < a[1]))


def place_flight(cam_positions_src: np.ndarray, room_m: tuple[float, float, float] = DEFAULT_ROOM_M
                 ) -> tuple[float, np.ndarray, float, tuple[float, float, float]]:
    """(yaw deg, shift (3,), wall clearance m, room (length, width, height) m) for the camera path (N,3, source
    world): the room ``room_m`` when the path fits in it, else a grown one (see the module doc)."""
    def placed(yaw_deg: int, room_m) -> tuple[float, np.ndarray, np.ndarray]:
        p = cam_positions_src @ _rot_z(yaw_deg).T
        lo, hi = p.min(0), p.max(0)
        room_lo, room_hi = room_bounds(room_m)
        shift = 0.5 * (room_lo + room_hi) - 0.5 * (lo + hi)
        inner_lo, inner_hi = room_lo + WALL_MARGIN_M, room_hi - WALL_MARGIN_M
        shift[2] = 0.0 if (lo[2] >= inner_lo[2] and hi[2] <= inner_hi[2]) else shift[2]   # keep real heights
        q = p + shift
        return float(min((q - room_lo).min(), (room_hi - q).min())), shift, hi - lo

    trials = [(yaw_deg, *placed(yaw_deg, room_m)) for yaw_deg in range(0, 360, 5)]   # (yaw, margin, shift, extent)
    best = None
    for yaw_deg, margin, shift, _ in trials:
        if best is None or margin > best[0] + 1e-9:
            best = (margin, yaw_deg, shift)
    if best[0] >= WALL_MARGIN_M:
        return float(best[1]), best[2], best[0], tuple(room_m)
    grown = None
    for yaw_deg, _, _, ext in trials:
        height = (room_m[2] if ext[2] <= room_m[2] - 2 * WALL_MARGIN_M
                  else float(np.ceil(ext[2] + 2 * GROWN_ROOM_PAD_M)))
        room = (*(float(max(d, np.ceil(e + 2 * GROWN_ROOM_PAD_M))) for d, e in zip(room_m[:2], ext[:2])), height)
        if grown is None or room[0] * room[1] < grown[1][0] * grown[1][1] - 1e-9:
            grown = (yaw_deg, room)
    yaw_deg, room = grown
    margin, shift, _ = placed(yaw_deg, room)
    if margin < WALL_MARGIN_M:     # cannot happen for a finite path: the room is the path plus the pad
        raise InputError(f"the flight does not fit in a {room[0]:g}×{room[1]:g}×{room[2]:g} m room "
                         f"(clearance {margin:.2f} m at yaw {yaw_deg}°)")
    log.info("the flight needs a %g×%g×%g m room (not %g×%g×%g m)", *room, *room_m)
    return float(yaw_deg), shift, margin, room


def fit_flight(cam_positions_src: np.ndarray, scene_for_room, clearance_m: float, duration_s: float,
               room_m: tuple[float, float, float] = DEFAULT_ROOM_M) -> tuple[FlightFit, Scene]:
    """Place the camera path (N,3, source world) in a room of at least ``room_m`` (:func:`place_flight`), build the
    scene of that room (``scene_for_room(room_m)``) and clear it around the path (see the module doc)."""
    yaw_deg, shift, margin, room_m = place_flight(cam_positions_src, room_m)
    path = cam_positions_src @ _rot_z(yaw_deg).T + shift
    scene = scene_for_room(room_m)
    room_lo, room_hi = room_bounds(room_m)
    kept: list[SceneObject] = []
    removed, moved = [], []
    statics = [o for o in scene.objects if o.pose is None]
    for o in statics:
        if o.name != "room" and _aabb_distance(path, *o.bounds) < clearance_m:
            removed.append(o.name)
        else:
            kept.append(o)
    placed = [o.bounds for o in kept if o.name != "room"]
    offsets = sorted(((dx, dy) for dx in np.arange(-16, 17) * GRID_STEP_M for dy in np.arange(-12, 13) * GRID_STEP_M),
                     key=lambda d: (d[0] ** 2 + d[1] ** 2, d[0], d[1]))

    def free(b: tuple[np.ndarray, np.ndarray]) -> bool:
        return (_aabb_distance(path, *b) >= clearance_m and bool(np.all(b[0] >= room_lo + 0.05))
                and bool(np.all(b[1] <= room_hi - 0.05)) and not any(_boxes_overlap(b, other) for other in placed))

    for o in scene.distractors:
        spot = None
        for lane in LANE_SCALES:         # full motion first, then a shorter lane (about its centre)
            for turn_deg in (0, 90):     # … and turned by 90° about the vertical if it fits only so
                base = _moved(o, np.zeros(3), turn_deg, lane, duration_s)
                for dx, dy in offsets:   # nearest free spot first
                    d = np.array([dx, dy, 0.0])
                    if free((base.bounds[0] + d, base.bounds[1] + d)):
                        spot = (_moved(o, d, turn_deg, lane, duration_s), dx, dy, turn_deg, lane)
                        break
                if spot is not None:
                    break
            if spot is not None:
                break
        if spot is None:
            removed.append(o.name)
            continue
        o, dx, dy, turn_deg, lane = spot
        if dx or dy or turn_deg or lane != 1.0:
            moved.append((o.name, float(dx), float(dy), float(turn_deg), float(lane)))
        kept.append(o)
        placed.append(o.bounds)
    fit = FlightFit(float(yaw_deg), tuple(float(v) for v in shift), margin, tuple(float(v) for v in room_m),
                    tuple(removed), tuple(moved))
    return fit, Scene(tuple(kept))


def _moved(o: SceneObject, d: np.ndarray, turn_deg: float, lane: float, duration_s: float) -> SceneObject:
    """``o`` with its motion's translation shrunk by ``lane`` about its swept centre, turned by ``turn_deg`` about
    the vertical through that centre, then shifted by ``d``; bounds swept over ``[0, duration_s]`` (0.05 s steps)."""
    lo, hi = o.bounds
    c = 0.5 * (lo + hi)
    R = np.eye(4)
    R[:3, :3] = _rot_z(turn_deg)
    pose = o.pose

    def new_pose(t: float, pose=pose, c=c, R=R, d=np.asarray(d, float), lane=float(lane)) -> np.ndarray:
        T = pose(t).copy()
        T[:3, 3] = c + lane * (T[:3, 3] - c)
        T[:3, 3] -= c
        T = R @ T
        T[:3, 3] += c + d
        return T
    corners = np.array([s.origin + a_ * s.u + b_ * s.v for s in o.surfaces for a_ in (0, 1) for b_ in (0, 1)])
    corners_h = np.c_[corners, np.ones(len(corners))]
    pts = np.concatenate([(new_pose(t) @ corners_h.T).T[:, :3] for t in np.arange(0.0, duration_s + 0.05, 0.05)])
    return dataclasses.replace(o, pose=new_pose, bounds=(pts.min(0), pts.max(0)))


def transform_groundtruth(gt: GroundTruth, T_room_src: np.ndarray) -> GroundTruth:
    """The ground truth in room coordinates (biases unchanged: they live in the IMU frame)."""
    R, p = T_room_src[:3, :3], T_room_src[:3, 3]
    Rb = np.einsum("ij,njk->nik", R, quat_wxyz_to_matrix(gt.quat_wxyz))
    return GroundTruth(t_ns=gt.t_ns.copy(), positions_xyz=gt.positions_xyz @ R.T + p,
                       quat_wxyz=matrix_to_quat_wxyz(Rb), velocity_m_s=gt.velocity_m_s @ R.T,
                       gyro_bias=gt.gyro_bias.copy(), accel_bias=gt.accel_bias.copy())


def plan_replay(cfg: ReplayConfig) -> tuple[Sequence, ReplayMotion, FlightFit, Scene]:
    """Read the source, choose the frame times, fit the flight into the room (nothing rendered)."""
    from ldyno.data.euroc import read_euroc
    seq = read_euroc(cfg.source)
    if seq.groundtruth is None:
        raise InputError("--replay needs mav0/state_groundtruth_estimate0/data.csv (the flight to render along)",
                         cfg.source)
    gt = seq.groundtruth
    cam = dataclasses.replace(seq.camera if seq.camera is not None else synth_camera(SynthConfig()),
                              rate_hz=cfg.cam_rate_hz)
    t_cam = frame_times(seq.imu.t_ns, gt.t_ns, cfg.cam_rate_hz, seq.imu.rate_hz, cfg.cam_offset_ms, cfg.duration_s)
    if len(t_cam) < 2:
        raise InputError("the IMU and ground truth overlap for fewer than two frames", cfg.source)
    scfg = cfg.synth_config()
    src_motion = ReplayMotion(gt, cam, t_cam)
    cam_pos = src_motion.T_world_cam(gt.t_ns[(gt.t_ns >= t_cam[0]) & (gt.t_ns <= t_cam[-1])])[:, :3, 3]
    fit, scene = fit_flight(cam_pos, lambda room_m: build_scene(scfg, room_m), cfg.clearance_m,
                            float(src_motion.seconds(t_cam[-1])), cfg.room_m or DEFAULT_ROOM_M)
    motion = ReplayMotion(transform_groundtruth(gt, fit.T_room_src), cam, t_cam)
    return seq, motion, fit, scene


def generate_replay(cfg: ReplayConfig, out: str | Path, force: bool = False, progress: bool = True) -> Path:
    """Render the replay into ``out`` (refused if non-empty unless ``force``); returns ``out``."""
    from tqdm import tqdm

    from ldyno.data.euroc import CAM_HEADER, image_name, write_camera_yaml, write_groundtruth_csv
    from ldyno.data.synthetic.render import Renderer, encode_frame
    from ldyno.outdir import atomic_dir, check_out_dir
    out = check_out_dir(out, force)
    seq, motion, fit, scene = plan_replay(cfg)
    renderer = Renderer(cfg.synth_config(), motion, scene)
    src = Path(cfg.source) / "mav0"
    with atomic_dir(out, force) as tmp:
        meta = {"replay": dataclasses.asdict(cfg), "fit": {
            "yaw_deg": fit.yaw_deg, "shift_m": list(fit.shift_m), "wall_clearance_m": round(fit.wall_clearance_m, 4),
            "room_m": list(fit.room_m),
            "removed": list(fit.removed), "moved": [list(m) for m in fit.moved]},
            "frames": int(len(motion.cam_t_ns))}
        (tmp / "synth.yaml").write_text(f"# ldyno-vio synthetic generator version {GENERATOR_VERSION} (replay)\n"
                                        + dump_yaml(meta))
        mav0 = tmp / "mav0"
        shutil.copytree(src / "imu0", mav0 / "imu0")                      # the real IMU, byte for byte
        body = src / "body.yaml"
        (mav0 / "body.yaml").write_text(body.read_text() if body.is_file() else "%YAML:1.0\ncomment: replay\n")
        gdir = mav0 / "state_groundtruth_estimate0"
        gdir.mkdir()
        write_groundtruth_csv(gdir / "data.csv", motion.groundtruth)
        gyaml = src / "state_groundtruth_estimate0" / "sensor.yaml"
        if gyaml.is_file():
            shutil.copyfile(gyaml, gdir / "sensor.yaml")
        cam_dir = mav0 / "cam0"
        for sub in ("data", "depth", "dynamic_mask"):
            (cam_dir / sub).mkdir(parents=True)
        write_camera_yaml(cam_dir / "sensor.yaml", motion.camera)
        (cam_dir / "data.csv").write_text("\n".join([CAM_HEADER] + [
            f"{int(t)},{image_name(int(t))}" for t in motion.cam_t_ns]) + "\n")
        for i in tqdm(range(len(renderer)), desc="synth: rendering replay", unit="frame", disable=not progress,
                      leave=False):
            img, depth, mask = encode_frame(renderer.render(i))
            name = image_name(int(motion.cam_t_ns[i]))
            (cam_dir / "data" / name).write_bytes(img)
            (cam_dir / "depth" / name).write_bytes(depth)
            (cam_dir / "dynamic_mask" / name).write_bytes(mask)
    return out


def replay_config_from_args(args) -> ReplayConfig:
    """Map parsed ``synth --replay`` flags onto :class:`ReplayConfig` (flags that only the room takes are refused)."""
    d = SynthConfig()
    for flag, value, default in (("--format", args.format, d.format), ("--width", args.width, d.width),
                                 ("--height", args.height, d.height), ("--still-s", args.still_s, d.still_s),
                                 ("--imu-noise", args.imu_noise, d.imu_noise),
                                 ("--camera", getattr(args, "camera", d.camera), d.camera)):
        if value != default:
            raise InputError(f"{flag} does not apply to --replay (the replay keeps the source's IMU, camera and timing)")
    if args.no_distortion:
        raise InputError("--no-distortion does not apply to --replay (the replay keeps the source's camera)")
    return ReplayConfig(source=str(args.replay), seed=args.seed,
                        distractors=3 if args.distractors is None else args.distractors,
                        cam_offset_ms=args.cam_offset_ms, duration_s=args.duration_s, image_noise_std=args.image_noise,
                        room_m=None if getattr(args, "room_m", None) is None else tuple(args.room_m))
