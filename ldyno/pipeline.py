"""One ``run``: sequence → per-frame mask → detector → matching → two-view → backend → scored trajectory.

:func:`run_sequence` is the pure core (a :class:`Sequence` and a :class:`RunConfig` in, a
:class:`RunResult` out, nothing written); :func:`run` adds the result folder (see
:mod:`ldyno.evaluation.results` for its contract) and :func:`run_default` the embedded default
(the cached synthetic room, learned mask vs full image).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import gc
import logging
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import cv2
import numpy as np

from backend.imu import NavStateArrays
from backend.vi_init import MotionInitConfig
from backend.vio import VioConfig
from frontend.detectors import DetectorConfig
from frontend.geometry import GeometryConfig
from frontend.tracking import KltConfig
from ldyno.data import Sequence, open_sequence
from ldyno.data.rosbag import BagConfig
from ldyno.model.config import ModelConfig, check_score_rule
from ldyno.errors import InputError

log = logging.getLogger(__name__)

MASKS = ("learned", "none", "random", "oracle")
BACKENDS = ("vio", "vo", "imu")
INITS = ("auto", "still", "motion", "groundtruth")
WARMUP_FROM = ("first_frame", "still_end")
WARMUP_AREAS = ("image", "keep_mask")
NO_VISUAL_REASONS = ("low_parallax", "too_few_inliers", "gated", "no_result")
SHIPPED_CHECKPOINT = Path(__file__).resolve().parent / "checkpoints" / "ldyno_synth.pt"


@dataclass(frozen=True)
class RunConfig:
    """Everything one ``run`` depends on (saved as ``config.yaml`` next to every result)."""

    dataset: Optional[str] = None          # euroc | kitti | synthetic; None = the embedded default sequence
    path: Optional[str] = None             # sequence folder; None with dataset euroc = $LDYNO_DATA/euroc/<sequence>
    sequence: str = "MH_01_easy"           # sequence name looked up under $LDYNO_DATA/<dataset>/ when path is None
    rosbag: BagConfig = field(default_factory=BagConfig)  # dataset rosbag: Kalibr files, topics, ground truth
    detector: str = "orb"                  # orb | sift | fast | kaze | akaze | brisk | superpoint | xfeat
    mask: str = "learned"                  # learned | none | random | oracle
    keep_ratio: float = 0.51               # fraction of the image area the mask keeps (learned, random)
    track_keep_ratio: Optional[float] = 0.2   # vio: fraction of the image area where new KLT landmark tracks may
                                           #   start (learned: the top-scored cells, random: the same held draw at
                                           #   this area, nested in its keep cells; oracle/none: their mask); None =
                                           #   keep_ratio. An area, not a share of keep_ratio (larger than it: a
                                           #   warning, tracks partly outside the keep mask). Chosen on validation
                                           #   replays 200-204 (session 33, README "Track rules"): ATE median 0.077
                                           #   (None) → 0.074 (0.4) → 0.071 (0.3) → 0.066 m (0.2); 0.75, 1 and
                                           #   (session 34) 0.1 (0.069) worse
    track_spread_regions: int = 1          # vio, with track_keep_ratio: > 1 spreads the track area over the image: the
                                           #   cell grid cut into this × this blocks, each taking its share of the
                                           #   area from its own top-scored keep cells (learned; random: its held
                                           #   draw's scores the same way), the rest from the top keep cells
                                           #   anywhere; 1 = the top cells of the whole grid. 3 on validation
                                           #   replays 200-204 (session 34): median 0.069 vs 0.066 m, not kept
    track_warmup_s: float = 0.0            # vio, with a mask: for this many seconds from the first frame new KLT tracks
                                           #   start anywhere in the image (Shi-Tomasi corners, every mask kind alike),
                                           #   then where the mask says; 0 = from the first frame (the start's gyro
                                           #   bias is estimated in the first windows, README "What the V1_01 gap is
                                           #   made of"). 25 on validation replays 200-209, learned mask (session 35):
                                           #   better on 8 (208: 0.089 → 0.069 m), worse on 202/206 by 6-7 mm, median
                                           #   0.0705 vs 0.0676 m: not default (and a fixed time outlasts short runs);
                                           #   13: better on 9, mean 0.0675 vs 0.0721, median 0.0670 (measured only)
    track_warmup_from: str = "first_frame"  # vio, with a mask: where track_warmup_s counts from: first_frame, or
                                           #   still_end (the end of the still start the IMU shows, found as init
                                           #   auto finds it, whatever the init; a moving start ends at once): the
                                           #   warm-up then covers the still start and track_warmup_s of motion.
                                           #   still_end with 8 s (one smoother window) on ten fresh validation
                                           #   replays 210-219, learned mask (session 36): better on 7, mean 0.0694
                                           #   vs 0.0732, median 0.0651 vs 0.0740, but worse on the worst replay
                                           #   (213: 0.0934 vs 0.0906): not default by its pre-written rule; on the
                                           #   20 s synthetic validation seeds 200/201 it costs what the mask gains
                                           #   (0.079/0.097 vs 0.050/0.040 m, full image 0.122/0.212; session 37)
    track_warmup_area: str = "image"       # vio, during the warm-up: where new KLT tracks may start: image (anywhere)
                                           #   or keep_mask (anywhere in the frame's keep mask, not only on the
                                           #   track area's top cells). keep_mask with the warm-up above on ten
                                           #   more validation replays 220-229 (session 36): better on 4, mean
                                           #   0.0674 vs 0.0677 m: not default
    track_outside_sigma_scale: Optional[float] = None  # vio: a landmark observation outside its frame's keep mask
                                           #   gets pixel_sigma_px × this (the mask as a factor weight instead of
                                           #   a filter; with track_keep_ratio 1 tracks start anywhere); None = off
    backend: str = "vio"                   # vio (visual-inertial) | vo (two-view chain) | imu (IMU only)
    scale: str = "groundtruth"             # vo only: translation scale from ground truth, or "none" (Sim(3) eval)
    init: str = "auto"                     # first state: auto (the robot's own sensors: a still start found in the
                                           #   IMU, else the visual-inertial alignment "motion") | still (assume
                                           #   the first still_s seconds are still) | motion (align KLT tracks of
                                           #   the first seconds with the IMU, backend/vi_init.py) | groundtruth
                                           #   (evaluation aid: the true first state; recorded as such)
    init_still_max_disparity_px: float = 10.0  # init auto: a still start the IMU shows is taken only if the images
                                           #   agree: over its first vio.still_s seconds, the KLT tracks from its
                                           #   first frame move at most this far (px, lower quartile, so moving
                                           #   objects on up to 3/4 of them do not count); else (a constant-velocity
                                           #   start, which an IMU cannot tell from a still one) the moving start.
                                           #   OpenVINS' EuRoC init_max_disparity; inf = the IMU alone (before)
    motion_init: MotionInitConfig = field(default_factory=MotionInitConfig)  # the moving-start alignment
    cam_imu_offset_ns: Optional[int] = None  # camera–IMU time offset: a frame stamped t_cam was taken at IMU time
                                           #   t_cam + offset; None = the data's own (Kalibr's timeshift_cam_imu
                                           #   for a bag, else 0)
    checkpoint: Optional[str] = None       # learned mask weights; None = the shipped checkpoint
    attention_smoothing: float = 0.0       # learned mask: EMA of the attention scores across frames, in [0, 1)
                                           #   (0 = none; before session 20 the default was 0.9, chosen on seed 7)
    attention_min_frames: int = 5          # ... then each cell's minimum score over the last this many frames
                                           #   (1 = off): a cell that looked inconsistent recently stays out
                                           #   (ldyno.model.inference.ScoreFilter). Chosen on validation
                                           #   seeds 200-202 (mask informedness 0.378 with EMA 0.9 → 0.431;
                                           #   docs/results-history.md "The learned mask over time")
    attention_neighbour_min: float = 0.5   # ... then (1 − w)·score + w·(its 3×3 neighbourhood's minimum), w in
                                           #   [0, 1] (0 = off): a moving object's border cells rank lower. Chosen
                                           #   on validation (session 28, docs/results-history.md "The mask's
                                           #   neighbourhood"): mask informedness median 0.573 → 0.580 over 14
                                           #   sequences, true outliers / oracle 1.13 → 1.05 (vo bench, seeds
                                           #   200-209), VIO replays 200-204 median 0.080 → 0.078 m
    oracle_dilate_px: int = 8              # oracle mask: dilation of dynamic_mask before it is cut out
    match_ratio: float = 0.8               # Lowe ratio of the mutual-nearest-neighbour matcher
    label_threshold_px: float = 2.0        # ground-truth labels: a match is a true inlier within this reprojection
    keyframe_parallax_px: float = 20.0     # vio: a frame becomes the keyframe once its parallax to the keyframe
                                           #   exceeds this (two-view constraints go keyframe → frame: more baseline)
    keyframe_max_frames: int = 30          # vio: … or once this many frames (1.5 s at 20 Hz) have passed since it
    vio_two_view: str = "imu_rotation"     # vio constraint: "imu_rotation" (translation direction by 2-point RANSAC
                                           #   under the IMU-predicted rotation; well-posed on planes) | "essential"
    min_direction_parallax_px: float = 4.0 # vio: below this keyframe parallax no two-view constraint is added (its
                                           #   direction is noise and its rotation absorbs the translation)
    zupt_parallax_px: float = 0.3          # vio: a frame is stationary when the tracks it shares with the frame
    zupt_min_frames: int = 5               #   zupt_min_frames before it moved less than zupt_parallax_px (median,
                                           #   no rotation removed: a still camera neither moves nor turns), then a
                                           #   zero-velocity update if the estimate is slow too (as OpenVINS's
                                           #   disparity test)
    zupt_test: str = "tracks"              # ... that test ("tracks"), or "keyframe" (sessions 14-28; the training
                                           #   proxies of the session-23 checkpoint):
                                           #   the parallax to a keyframe at least zupt_min_frames old (up to 30
                                           #   back) after removing the IMU-predicted rotation, which the gyro's
                                           #   error and the truth's 1 mrad wobble kept above 0.3 px on all but 6
                                           #   of the V1_01 flight's 90 still frames (the real slice's hover: 9 of
                                           #   94 stationary, 60 with "tracks"; docs/results-history.md "Stillness
                                           #   from the tracks")
    pair_figures: bool = True              # the paper's frontend figures of consecutive pairs (descriptor
                                           #   matches, two-view inliers / outliers / rotation error, true outlier
                                           #   ratio from depth, homography reprojection error, keypoints on moving
                                           #   objects). false (vio with KLT tracks only): the estimator's own work
                                           #   alone, the same trajectory; the detector then runs only where it
                                           #   seeds the tracks (KltConfig.seeds_at_keypoints), and those
                                           #   metrics are null (800 frames of the V1_01 replay: 29 s of CPU
                                           #   instead of 62)
    pair_figures_every: int = 4            # ... measured on every N-th pair: pairs k−1 → k for k a multiple of N
                                           #   counted from the first frame used (and the keypoints on moving
                                           #   objects on those frames k); the detector runs on frames k−1 and k
                                           #   only where it does not seed the tracks. 1 = every pair (`bench`'s
                                           #   default). The vo backend and vio_tracks matches estimate from every
                                           #   pair's matches, so they measure every pair. The trajectory does not
                                           #   depend on it, and a measured pair's figures are those it has with 1
    first_frame: int = 0                   # index of the first cam0 frame used
    max_frames: Optional[int] = None       # use at most this many frames (None = all)
    seed: int = 0                          # seeds the random mask and the 2-point RANSAC of the VIO's direction
                                           #   constraints (seed + frame index); nothing else is random
    strict: bool = False                   # a cam0 image that fails to decode is an error (default: that frame is
                                           #   skipped with a warning and counted in frames_skipped)
    threads: Optional[int] = 1             # torch threads for attention, set once for the run (None = torch's
                                           #   default: all cores; 1 leaves a core to image decode and OpenCV —
                                           #   attention measured 6 ms on 1 thread vs 56 ms CPU on 2 with a busy machine)
    opencv_threads: Optional[int] = 1      # OpenCV's worker threads during the run (None = OpenCV's default, all
                                           #   cores). 1: the loop's own threads already fill two cores (ORB, V1_01
                                           #   replay, 800 frames: 19.1/19.8 → 21.3/23.3 frames/s, bit-identical);
                                           #   a slow detector that leaves the other core idle gains from None
                                           #   (KAZE, 40 frames: 21.2 s with 1, 15.2 s with the default)
    vio_tracks: str = "klt"                # vio landmark tracks: "klt" (detector keypoints in the mask, followed by
                                           #   KLT: sub-pixel, frontend/tracking.py) | "matches" (the consecutive
                                           #   two-view inlier matches carry track ids; keypoint-quantised)
    klt: KltConfig = field(default_factory=KltConfig)                   # KLT track settings (vio_tracks klt)
    detectors: DetectorConfig = field(default_factory=DetectorConfig)   # detector parameters and budget
    geometry: GeometryConfig = field(default_factory=GeometryConfig)    # two-view (essential matrix) settings
    vio: VioConfig = field(default_factory=VioConfig)                   # visual-inertial smoother settings

    def validate(self) -> "RunConfig":
        if self.mask not in MASKS:
            raise InputError(f"unknown mask '{self.mask}' (one of {', '.join(MASKS)})")
        if self.backend not in BACKENDS:
            raise InputError(f"unknown backend '{self.backend}' (one of {', '.join(BACKENDS)})")
        if self.scale not in ("groundtruth", "none"):
            raise InputError(f"unknown scale '{self.scale}' (groundtruth or none)")
        if self.vio_two_view not in ("imu_rotation", "essential"):
            raise InputError(f"unknown vio_two_view '{self.vio_two_view}' (imu_rotation or essential)")
        if self.vio_tracks not in ("klt", "matches"):
            raise InputError(f"unknown vio_tracks '{self.vio_tracks}' (klt or matches)")
        if self.init not in INITS:
            raise InputError(f"unknown init '{self.init}' (one of {', '.join(INITS)})")
        if not 0.0 < self.keep_ratio <= 1.0:
            raise InputError(f"keep_ratio must be in (0, 1], got {self.keep_ratio}")
        if self.opencv_threads is not None and self.opencv_threads < 1:
            raise InputError(f"opencv_threads must be >= 1 or null, got {self.opencv_threads}")
        if self.zupt_test not in ("tracks", "keyframe"):
            raise InputError(f"unknown zupt_test '{self.zupt_test}' (tracks or keyframe)")
        if self.zupt_min_frames < 1:
            raise InputError(f"zupt_min_frames must be >= 1, got {self.zupt_min_frames}")
        if not self.init_still_max_disparity_px > 0:
            raise InputError(f"init_still_max_disparity_px must be > 0, got {self.init_still_max_disparity_px}")
        if not self.track_warmup_s >= 0:
            raise InputError(f"track_warmup_s must be >= 0, got {self.track_warmup_s}")
        if self.track_warmup_area not in WARMUP_AREAS:
            raise InputError(f"track_warmup_area must be one of {', '.join(WARMUP_AREAS)}, "
                             f"got {self.track_warmup_area!r}")
        if self.track_warmup_from not in WARMUP_FROM:
            raise InputError(f"track_warmup_from must be one of {', '.join(WARMUP_FROM)}, "
                             f"got {self.track_warmup_from!r}")
        if not (isinstance(self.track_spread_regions, int) and self.track_spread_regions >= 1):
            raise InputError(f"track_spread_regions must be an integer >= 1, got {self.track_spread_regions!r}")
        if self.track_outside_sigma_scale is not None and not self.track_outside_sigma_scale >= 1.0:
            raise InputError(f"track_outside_sigma_scale must be >= 1 or null, got {self.track_outside_sigma_scale}")
        if self.track_keep_ratio is not None and not 0.0 < self.track_keep_ratio <= 1.0:
            raise InputError(f"track_keep_ratio must be in (0, 1] or null, got {self.track_keep_ratio}")
        check_score_rule(self.attention_smoothing, self.attention_min_frames, self.attention_neighbour_min,
                         ("attention_smoothing", "attention_min_frames", "attention_neighbour_min"))
        if not self.pair_figures and (self.backend != "vio" or self.vio_tracks != "klt"):
            raise InputError("pair_figures false needs backend vio with vio_tracks klt (the vo backend and track ids "
                             "from the matches estimate from the pairs' matches)")
        if self.pair_figures_every < 1:
            raise InputError(f"pair_figures_every must be >= 1, got {self.pair_figures_every}")
        if self.max_frames is not None and self.max_frames < 2:
            raise InputError(f"max_frames must be at least 2, got {self.max_frames}")
        return self


@dataclass
class RunResult:
    """What :func:`run_sequence` computed (arrays in the project's conventions)."""

    record: dict[str, Any]                  # metrics record without the trajectory keys (see score)
    t_ns: np.ndarray                        # (F,) frame timestamps of the estimate
    T_world_body: np.ndarray                # (F,4,4) estimate
    gt_t_ns: Optional[np.ndarray]           # (G,) ground-truth timestamps used for scoring
    gt_T_world_body: Optional[np.ndarray]   # (G,4,4)
    alignment: str                          # se3 | sim3 for the APE
    scores: Optional[np.ndarray] = None     # (F,M,N) attention per frame (learned mask)
    keep_cells: Optional[np.ndarray] = None  # (F,M,N) kept cells (learned/random)
    per_pair: list[dict] = field(default_factory=list)  # per frame pair figures (for debugging / plots)
    frames: Optional[list["FrameRecord"]] = None  # per frame, only with run_sequence(record_frames=True) (--viz)
    states: Optional[NavStateArrays] = None  # vio: the smoother's states (pose, velocity, biases) at t_ns


@dataclass(frozen=True)
class FrameRecord:
    """What the viewer (:mod:`ldyno.evaluation.viewer`) shows of one frame that the run computed."""

    index: int                      # cam0 frame index in the sequence
    t_ns: int                       # its timestamp
    keypoints_px: Optional[np.ndarray]  # (K,2) float32 keypoints the run kept (detected inside the mask); None
                                    #   where the detector did not run (pair_figures_every, no pair figures)
    inliers: Optional[int]          # two-view inliers of the pair previous frame → this one (None: none)
    parallax_px: Optional[float]    # vio: parallax to the keyframe (None: first frame, vo, or unknown)
    visual_factor: Optional[bool]   # vio: the smoother took a visual factor for this frame (None: first frame, vo)
    backend_ms: float               # backend time of this frame


# ------------------------------------------------------------------------------------- helpers

def resolve_sequence(cfg: RunConfig) -> Sequence:
    """Open the sequence a config names (``$LDYNO_DATA/<dataset>/<sequence>`` when no path is given)."""
    if cfg.dataset is None:
        raise InputError("no dataset given (use --dataset and --path, or no arguments for the embedded default)")
    path = cfg.path
    if path is None and cfg.dataset == "rosbag":
        raise InputError("--dataset rosbag needs --path BAG (a ROS1 .bag file or a ROS2 bag folder)")
    if path is None:
        root = os.environ.get("LDYNO_DATA")
        where = f"$LDYNO_DATA/{cfg.dataset}/{cfg.sequence}"
        layout = ("an EuRoC ASL folder SEQ/mav0/{cam0/data.csv,cam0/data/*.png,cam0/sensor.yaml,imu0/data.csv,"
                  "imu0/sensor.yaml[,state_groundtruth_estimate0/data.csv]}" if cfg.dataset != "kitti" else
                  "a KITTI raw synced drive DRIVE/{image_00,oxts} with calib_*.txt beside it")
        if root is None:
            raise InputError(f"--path not given and $LDYNO_DATA is not set; pass --path SEQ_DIR or put {layout} "
                             f"at {where}")
        path = str(Path(root) / cfg.dataset / cfg.sequence)
        if not Path(path).is_dir():
            raise InputError(f"no sequence there; expected {layout}", path)
    return open_sequence(cfg.dataset, path, cfg.rosbag)


def _mean_std(values: list[float]) -> tuple[Optional[float], Optional[float]]:
    if not values:
        return None, None
    a = np.asarray(values, dtype=np.float64)
    return float(a.mean()), float(a.std())


def _median(values: list[float]) -> Optional[float]:
    return float(np.median(values)) if values else None


def groundtruth_at(seq: Sequence, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth ``T_world_body`` at the frame times it covers: (t_ns (G,), T (G,4,4))."""
    gt = seq.require_groundtruth()
    ts, Ts = [], []
    for t in t_ns:
        T = gt.interpolate_pose(int(t))
        if T is not None:
            ts.append(int(t))
            Ts.append(T)
    return np.asarray(ts, dtype=np.int64), np.asarray(Ts).reshape(-1, 4, 4)


class _MaskMaker:
    """Per-frame keep mask of the configured kind (learned/random/oracle/none)."""

    PIPELINE_DEPTH = 2          # ahead(): frames in flight beyond the caller's (one per background stage)

    def __init__(self, cfg: RunConfig, seq: Sequence, image_hw: tuple[int, int]):
        self.cfg = cfg
        self.seq = seq
        self.hw = image_hw
        self.scorer = None
        # the random control's blocks: the default model's grid on these frames (the shipped checkpoint's; on
        # another aspect ratio the grid the learned mask gets there, ModelConfig.grid_for)
        self.grid = ModelConfig().grid_for(image_hw)
        if (cfg.mask in ("learned", "random") and cfg.backend == "vio" and cfg.track_keep_ratio is not None
                and cfg.track_keep_ratio > cfg.keep_ratio):
            log.warning("track_keep_ratio %g is larger than keep_ratio %g: new KLT tracks may start outside the "
                        "keep mask (on the top %g of the cells; set track_keep_ratio to at most keep_ratio to keep "
                        "them inside)", cfg.track_keep_ratio, cfg.keep_ratio, cfg.track_keep_ratio)
        if cfg.mask == "learned":
            from ldyno.model.inference import AttentionScorer
            ckpt = Path(cfg.checkpoint) if cfg.checkpoint else SHIPPED_CHECKPOINT
            if not ckpt.is_file():
                raise InputError("checkpoint does not exist (train one with `ldyno-vio train` or pass --checkpoint)",
                                 ckpt)
            self.scorer = AttentionScorer.from_checkpoint(ckpt, threads=cfg.threads,
                                                          smoothing=cfg.attention_smoothing,
                                                          min_frames=cfg.attention_min_frames,
                                                          neighbour_min=cfg.attention_neighbour_min, trace=True)
            self.grid = self.scorer.grid_for(image_hw)   # the checkpoint's grid, or another on another aspect
        if cfg.mask == "oracle" and not seq.images.has_dynamic_mask:
            raise InputError("mask 'oracle' needs cam0/dynamic_mask/ (written by `ldyno-vio synth`)", seq.path)
        # The random control is ONE seeded draw (cfg.seed only) held for the whole run: a mask redrawn every frame
        # overlaps its predecessor on ~26 % of the image, so few keypoints match across a pair (0.24 of the full
        # image's ORB inliers at keep 0.51), which penalises churn, not the lack of learning. The learned mask is
        # smoothed over time and changes slowly; a held draw is at least as steady, so what random loses against
        # it is down to WHERE its cells lie (it keeps 0.45-0.52 of the inliers; README "Fair random control").
        self._whole_image = np.ones(image_hw, bool)     # the track area while warming up (read-only)
        self._whole_image.flags.writeable = False
        self.random = None      # (mask, cells) of the held random draw, read-only
        self.random_tracks = None   # the held draw at track_keep_ratio (random, when set)
        if cfg.mask == "random":
            from frontend import masking
            cells = masking.random_cells(self.grid, cfg.keep_ratio, image_hw, seed=cfg.seed)
            mask = masking.check_mask(masking.cells_to_mask(cells, image_hw))
            cells.flags.writeable = mask.flags.writeable = False
            self.random = (mask, cells)
            if cfg.track_keep_ratio is not None:     # the same draw (nested cells) at the tracks' area
                self.random_tracks = masking.check_mask(masking.cells_to_mask(
                    self._track_cells(masking.random_scores(self.grid, cfg.seed), cells), image_hw))

    def __call__(self, k: int, img: np.ndarray, dynamic_mask: Optional[np.ndarray] = None):
        """(mask bool H×W or None, scores (M,N) or None, kept cells (M,N) or None, attention ms) of frame ``k``.
        Frames come in order: the learned mask pairs each with an earlier decoded one (the scorer keeps them).
        ``dynamic_mask``: frame ``k``'s (oracle only; read from the sequence when not given)."""
        from frontend import masking
        cfg = self.cfg
        if cfg.mask == "none":
            return None, None, None, 0.0
        if cfg.mask == "random":
            return self.random[0], None, self.random[1], 0.0
        if cfg.mask == "oracle":
            dyn = dynamic_mask if dynamic_mask is not None else self.seq.images.load_dynamic_mask(k)
            return masking.oracle_mask(dyn, cfg.oracle_dilate_px), None, None, 0.0
        t0 = time.perf_counter()
        scores = self.scorer.score_frame(img)      # paired with the frame model.pair_gap decoded frames before
        ms = (time.perf_counter() - t0) * 1e3
        cells = masking.select_cells(scores, cfg.keep_ratio, self.hw)
        return masking.cells_to_mask(cells, self.hw), scores, cells, ms

    def track_mask(self, mask: Optional[np.ndarray], scores: Optional[np.ndarray],
                   cells: Optional[np.ndarray] = None, warm_up: bool = False) -> Optional[np.ndarray]:
        """Where this frame's new KLT tracks may start: ``mask`` unless ``track_keep_ratio`` is set (then the
        learned scores' top cells among the kept ``cells``, spread by ``track_spread_regions``, or the held random
        draw, at that area); while ``warm_up`` (``track_warmup_s``), under any mask, the whole image or
        (``track_warmup_area`` keep_mask) ``mask``."""
        from frontend import masking
        r = self.cfg.track_keep_ratio
        if warm_up and mask is not None:
            return self._whole_image if self.cfg.track_warmup_area == "image" else mask
        if r is None or mask is None:
            return mask
        if scores is not None:
            return masking.cells_to_mask(self._track_cells(scores, cells), self.hw)
        return self.random_tracks if self.random_tracks is not None else mask

    def _track_cells(self, scores: np.ndarray, cells: Optional[np.ndarray]) -> np.ndarray:
        """Bool (M,N): the track area's cells, ``track_keep_ratio`` of the image in the top cells of ``scores``
        (the learned mask's, or the random control's held draw), spread by ``track_spread_regions`` among the kept
        ``cells`` when the area fits inside them."""
        from frontend import masking
        cfg = self.cfg
        r, n = cfg.track_keep_ratio, cfg.track_spread_regions
        if n == 1:
            return masking.select_cells(scores, r, self.hw)
        return masking.select_cells_spread(scores, r, self.hw, n, allowed=cells if r <= cfg.keep_ratio else None)

    def ahead(self, frames, idx: np.ndarray, detect, track=None, warm_up_s: float = 0.0):
        """(mask, scores, cells, attention ms, features, detect ms) of frames ``idx`` in order, computed in two
        background threads while the caller still works on earlier frames: one runs the attention (mask) and
        ``detect(k, img, mask)``, the other then ``track(img, features, mask)`` (if given: its result is appended),
        up to ``PIPELINE_DEPTH`` frames ahead of the caller (matching, geometry, smoother). Each stage takes its
        frames one by one in order, with the same inputs, so the results are those of one thread, bit for bit. In
        one thread the three took longer than the caller's work (V1_01 replay, learned mask: ~35 ms against ~22 ms
        a frame), and the caller waited. For ``warm_up_s`` from the first frame, new tracks may start anywhere
        (``track_mask``'s warm-up). ``frames``: a FramePrefetcher; a frame it could not decode (skip mode) yields
        None, and the learned mask pairs the next frames with decoded ones only."""
        from concurrent.futures import ThreadPoolExecutor
        n = self.cfg.threads if self.scorer is not None else None
        init = None if n is None else (lambda: _set_torch_threads(n))   # the mask thread's torch threads

        t_first = int(self.seq.images.t_ns[int(idx[0])])
        warm_ns = int(round(warm_up_s * 1e9))

        def mask_job(k: int, img, dyn):
            mask, scores, cells, a_ms = self(k, img, dyn)
            t0 = time.perf_counter()
            feat = detect(k, img, mask)
            return mask, scores, cells, a_ms, feat, (time.perf_counter() - t0) * 1e3

        def track_job(k: int, img, masked):
            got = masked.result()
            if track is None:
                return (*got, None)
            mask, scores, cells, _, feat, _ = got
            warm = int(self.seq.images.t_ns[k]) - t_first < warm_ns
            return (*got, track(img, feat, self.track_mask(mask, scores, cells, warm), mask))

        oracle = self.cfg.mask == "oracle"

        def dyn(k: int):        # decoded once, by the prefetcher, on this (the caller's) thread
            return frames.load_dynamic_mask(k) if oracle else None

        with (ThreadPoolExecutor(max_workers=1, thread_name_prefix="ldyno-mask", initializer=init) as masker,
              ThreadPoolExecutor(max_workers=1, thread_name_prefix="ldyno-track") as tracker):
            def submit(k: int):
                cur = frames.load(k)
                return None if cur is None else tracker.submit(track_job, k, cur, masker.submit(mask_job, k, cur,
                                                                                                  dyn(k)))

            pending = collections.deque(submit(int(k)) for k in idx[:self.PIPELINE_DEPTH])
            for j in range(len(idx)):
                fut = pending.popleft()
                res = None if fut is None else fut.result()
                if j + self.PIPELINE_DEPTH < len(idx):
                    pending.append(submit(int(idx[j + self.PIPELINE_DEPTH])))
                yield res


# ---------------------------------------------------------------------------------------- core

def run_sequence(seq: Sequence, cfg: RunConfig, progress: bool = True, record_frames: bool = False) -> RunResult:
    """Estimate a trajectory for ``seq`` as ``cfg`` says; compute every per-frame figure (no files written).
    ``record_frames``: also keep a :class:`FrameRecord` per frame in ``RunResult.frames`` (for the viewer)."""
    cfg = cfg.validate()
    with contextlib.ExitStack() as scope:   # process-wide settings for the run, each restored after it
        if cfg.mask == "learned" and cfg.threads is not None:
            import torch    # set once: switching per frame costs ~25 ms (the OpenMP pool is rebuilt)
            scope.enter_context(_scoped(torch.get_num_threads, torch.set_num_threads, cfg.threads))
        scope.enter_context(_scoped(sys.getswitchinterval, sys.setswitchinterval, GIL_SWITCH_INTERVAL_S))
        if cfg.opencv_threads is not None:
            scope.enter_context(_scoped(cv2.getNumThreads, cv2.setNumThreads, cfg.opencv_threads))
        return _run_sequence(seq, cfg, progress, record_frames)


# The frame loop runs three threads (attention + detection, then KLT tracking, up to two frames ahead; matching +
# geometry + smoother here). Each releases the GIL inside torch/OpenCV calls and must win it back between them; while
# another thread runs Python code, that takes up to the interpreter's switch interval (5 ms by default) per hand-over,
# and one forward pass of the network hands over dozens of times. Measured here (1 torch thread, the shipped model):
# 6.6 ms per pair alone, 166 ms beside a pure-Python busy thread at 5 ms, 52.6 ms at 1 ms, 24.3 ms at 0.5 ms.
GIL_SWITCH_INTERVAL_S = 0.0005


@contextlib.contextmanager
def _scoped(get, put, value):
    """A process-wide setting (``get()`` / ``put(value)``) at ``value`` for a ``with`` block, restored after it."""
    old = get()
    put(value)
    try:
        yield
    finally:
        put(old)


def _set_torch_threads(n: int) -> None:
    import torch
    torch.set_num_threads(n)


def _run_sequence(seq: Sequence, cfg: RunConfig, progress: bool, record_frames: bool = False) -> RunResult:
    t_start = time.perf_counter()
    if cfg.backend == "imu":
        return _run_imu_only(seq, cfg, t_start)

    from backend.vio import TrackObservations, TwoViewConstraint, VioSmoother
    from frontend import detectors, geometry, labels, matching, reprojection, vo
    from frontend.tracking import KltTracker
    from ldyno.proxies import imu_noise_of, imu_samples_of

    images = seq.require_images()
    cam = seq.camera
    n_all = len(images)
    idx = np.arange(cfg.first_frame, n_all)
    if cfg.max_frames is not None:
        idx = idx[: cfg.max_frames]
    if len(idx) < 2:
        raise InputError(f"needs at least 2 frames from frame {cfg.first_frame}, the sequence has {n_all}", seq.path)
    t_frames = frame_times_imu(images.t_ns, cfg, seq)[idx]
    hw = (cam.height, cam.width)
    has_gt = seq.groundtruth is not None
    if cfg.backend == "vo" and cfg.scale == "groundtruth" and not has_gt:
        raise InputError("--scale groundtruth needs ground truth; use --scale none", seq.path)
    gt_t = gt_T = None
    if has_gt:
        gt_t, gt_T = groundtruth_at(seq, t_frames)
    gt_T_cam = {} if gt_t is None else {int(t): T @ cam.T_body_cam for t, T in zip(gt_t, gt_T)}

    detector = detectors.create_detector(cfg.detector, cfg.detectors)
    masks = _MaskMaker(cfg, seq, hw)

    vio = None
    vo_results: list = []          # two-view results of consecutive pairs (vo backend)
    if cfg.backend == "vio":
        samples = imu_samples_of(seq)
        if samples.t_ns[0] > t_frames[0] or samples.t_ns[-1] < t_frames[-1]:
            raise InputError("IMU does not cover the frames used "
                             f"(IMU {samples.t_ns[0]}…{samples.t_ns[-1]}, frames {t_frames[0]}…{t_frames[-1]})",
                             seq.path)
        vio = VioSmoother(cfg.vio, imu_noise_of(seq), cam.T_body_cam, seq.imu.T_body_imu, focal_px=float(cam.K[0, 0]))
        imu_cursor = 0

    focal = float(cam.K[0, 0])

    def pair_geometry(f0, f1):
        """Matches (K,2), their descriptor distances, matched keypoints (K,2)×2 and the two-view result."""
        m, dist = matching.match_with_distance(f0.descriptors, f1.descriptors, detector.norm, cfg.match_ratio)
        kp0, kp1 = f0.keypoints_px[m[:, 0]], f1.keypoints_px[m[:, 1]]
        result = geometry.two_view(cam.undistort_points(kp0), cam.undistort_points(kp1), cfg.geometry,
                                   focal_px=focal)
        return m, dist, kp0, kp1, result

    kf = None                      # vio keyframe: (t_ns, features, loop index, KLT tracks or None)
    use_klt = cfg.vio_tracks == "klt"
    tracker = None if use_klt else _Tracks(cam.undistort_points)   # "matches": tracks from the two-view inliers
    klt_tracker = KltTracker(cfg.klt, cam.undistort_points, focal) if use_klt else None   # "klt" (default)

    def klt_step(img, feat, seed_mask, keep_mask):
        """This frame's KLT track observations (TrackObservations): new tracks start in ``seed_mask``, and with
        ``track_outside_sigma_scale`` set, an observation outside ``keep_mask`` gets that sigma scale; runs in the
        tracking thread (``_MaskMaker.ahead``)."""
        order = np.argsort(-feat.scores, kind="stable")          # new tracks start at the strongest keypoints
        ids, pts = klt_tracker.step(img, feat.keypoints_px[order], seed_mask)
        scale = None
        if cfg.track_outside_sigma_scale is not None and keep_mask is not None:
            scale = np.where(detectors.in_mask(pts, keep_mask), 1.0, cfg.track_outside_sigma_scale)
        return TrackObservations(track_id=ids, xy_norm=cam.undistort_points(pts) if len(pts) else pts,
                                 sigma_scale=scale)

    def keyframe_constraint(feat, t: int, consecutive, j: int, obs, state: bool):
        """The smoother's two-view constraint keyframe → frame at ``t`` (None when unusable) and the parallax (px)
        to the keyframe (inf when unknown). ``consecutive``: (kp0, kp1, two-view) of the previous frame → t;
        ``obs``: this frame's KLT tracks (with vio_tracks klt the correspondences come from the tracks the keyframe
        and this frame share: sub-pixel, and no second descriptor match per frame); ``state``: the frame becomes a
        smoother state (else only the parallax is measured: the smoother takes no two-view result there)."""
        ref_t, ref_feat, _, ref_obs = kf
        if obs is not None and ref_obs is not None:
            (n0, n1), tv_e = shared_track_points(ref_obs, obs), None
        else:
            if ref_t == prev_t:
                kp0, kp1, tv_e = consecutive
            else:
                mk = matching.match(ref_feat.descriptors, feat.descriptors, detector.norm, cfg.match_ratio)
                kp0, kp1, tv_e = ref_feat.keypoints_px[mk[:, 0]], feat.keypoints_px[mk[:, 1]], None
            n0, n1 = cam.undistort_points(kp0), cam.undistort_points(kp1)
        T_pred = vio.predict_T_cam0_cam1(ref_t, t)
        par = geometry.parallax_given_rotation(n0, n1, T_pred[:3, :3]) if T_pred is not None else None
        if par is None:            # keyframe no longer a state, or nothing matched it: a new keyframe follows
            return None, np.inf, "no_result"
        par_px = par * focal
        if not state:
            return None, par_px, ""
        if par_px < cfg.min_direction_parallax_px:
            return None, par_px, "low_parallax"
        if cfg.vio_two_view == "imu_rotation":
            d = geometry.direction_given_rotation(n0, n1, T_pred[:3, :3], focal_px=focal,
                                                  threshold_px=cfg.geometry.ransac_threshold_px,
                                                  min_parallax_px=cfg.min_direction_parallax_px, seed=cfg.seed + j)
            if d is None:
                return None, par_px, "too_few_inliers"
            return TwoViewConstraint(T_pred[:3, :3], d.t_dir_cam0, d.n_inliers, ref_t_ns=ref_t, parallax_px=par_px,
                                     direction_only=True), par_px, ""
        if tv_e is None:
            tv_e = geometry.two_view(n0, n1, cfg.geometry, focal_px=focal)
        if tv_e is None or not tv_e.translation_ok:
            return None, par_px, "no_result" if tv_e is None else "low_parallax"
        return TwoViewConstraint(tv_e.R_cam0_cam1, tv_e.t_dir_cam0, tv_e.n_inliers, ref_t_ns=ref_t,
                                 parallax_px=par_px), par_px, ""
    per_pair: list[dict] = []
    scores_all, cells_all = [], []
    front_ms, att_ms, back_ms = [], [], []
    dyn_ratios: list[float] = []
    kept_ratios: list[float] = []
    prev_feat = None
    prev_t = None
    frames_log: Optional[list[FrameRecord]] = [] if record_frames else None
    fails_before = 0
    bar = _progress(len(idx), progress, f"run {cfg.detector}/{cfg.mask}/{cfg.backend}")
    # decode the next frames (and the depth / dynamic masks the figures below read) in a background thread; the
    # depth serves the true-outlier figure only, which needs the ground-truth motion too
    figures = cfg.pair_figures
    # the figures of the pairs j−1 → j with j a multiple of `every` (loop positions); the vo backend and the
    # match-based tracks estimate from every pair's matches, so they measure every pair
    every = cfg.pair_figures_every if cfg.backend == "vio" and cfg.vio_tracks == "klt" else 1

    def measured(j: int) -> bool:
        return figures and j % every == 0

    # without the figures the detector's keypoints matter only where they seed the KLT tracks
    seeds_at_keypoints = cfg.klt.seeds_at_keypoints(cfg.mask != "none")

    def detected(j: int) -> bool:
        return seeds_at_keypoints or measured(j) or measured(j + 1)

    # depth: the first frame of each measured pair (its true-outlier labels); dynamic masks: the measured frames
    # (their moving keypoints), every frame for the oracle mask
    depth_frames = ({int(idx[j - 1]) for j in range(1, len(idx)) if measured(j)}
                    if images.has_depth and has_gt else False)
    dyn_frames = (False if not images.has_dynamic_mask else True if cfg.mask == "oracle" else
                  {int(k) for j, k in enumerate(idx) if measured(j)})
    # held: the frame before this one (its depth), this one, and the frames the mask stream has asked for ahead
    frames = images.prefetch(idx, depth=depth_frames, dynamic_mask=dyn_frames, keep=_MaskMaker.PIPELINE_DEPTH + 2,
                             skip_undecodable=not cfg.strict)
    skipped: list[int] = []        # loop positions of frames that did not decode (skipped; the IMU bridges them)
    recent_obs: collections.deque = collections.deque(maxlen=cfg.zupt_min_frames)   # vio: (j, tracks) of the
                                   # last decoded frames, for the stationarity test
    prev_k = prev_j = None

    def detect(k: int, img, mask):
        if detected(int(k) - cfg.first_frame):     # idx runs first_frame, first_frame + 1, …: k's loop position
            return detector.detect(img, mask)
        return detectors.empty_features(detector.dim, detector.binary)
    warm_up_s = track_warmup_span_s(cfg, samples, int(t_frames[0])) if vio is not None else 0.0
    if warm_up_s > 0:
        log.debug("track warm-up: new tracks may start outside the track area in the first %.2f s", warm_up_s)
    mask_stream = masks.ahead(frames, idx, detect,            # mask + detection, then KLT tracks, two threads ahead
                              track=klt_step if vio is not None and klt_tracker is not None else None,
                              warm_up_s=warm_up_s)
    # the objects that exist now (modules, the model, the sequence's index: ~200 000) live through the run; frozen,
    # the collector's full passes leave them out (V1_01 replay: a full pass mid-run took 80-130 ms, in whichever
    # thread it fell)
    freeze = not gc.get_freeze_count()     # (frozen by the caller already: theirs to undo)
    if freeze:
        gc.freeze()
    try:
        for j, k in enumerate(idx):
            t = int(t_frames[j])
            ahead = next(mask_stream)
            if ahead is None:          # did not decode (not --strict): no pose for it, the IMU spans the gap
                skipped.append(j)
                log.warning("%s; frame %d (t=%d ns) skipped: no pose there, the IMU is integrated across the gap "
                            "(--strict makes this an error)", frames.skipped[int(k)], int(k), t)
                bar.update(1)
                continue
            mask, scores, cells, a_ms, feat, det_ms, klt_obs = ahead
            att_ms.append(a_ms)
            if scores is not None:
                scores_all.append(scores)
            if cells is not None:
                cells_all.append(cells)
            kept_ratios.append(1.0 if mask is None else float(np.count_nonzero(mask)) / mask.size)

            t0 = time.perf_counter() - det_ms / 1e3      # frontend time = detection (done ahead) + what follows
            tv = None
            pair: dict[str, Any] = {}
            if prev_feat is not None and measured(j) and detected(prev_j):
                m, dist, kp0, kp1, tv = pair_geometry(prev_feat, feat)
                f_ms = (time.perf_counter() - t0) * 1e3
                pair = {"t0_ns": prev_t, "t1_ns": t, "matches": int(len(m))}
                T_gt = (np.linalg.inv(gt_T_cam[prev_t]) @ gt_T_cam[t]
                        if prev_t in gt_T_cam and t in gt_T_cam else None)   # ground-truth T_cam0_cam1
                if tv is not None:
                    pair.update(inliers=tv.n_inliers, outliers=tv.n_outliers)
                    if T_gt is not None:
                        pair["rot_err_deg"] = geometry.rotation_angle_deg(tv.R_cam0_cam1.T @ T_gt[:3, :3])
                if len(m) and images.has_depth and T_gt is not None:
                    lab = labels.true_inlier_labels(kp0, kp1, frames.load_depth_m(prev_k), T_gt, cam.K,
                                                    cam.distortion, cam.distortion_model,
                                                    threshold_px=cfg.label_threshold_px)
                    ratio = labels.true_outlier_ratio(lab)
                    if ratio is not None:
                        pair["true_outlier_ratio"] = ratio
                order = np.argsort(dist, kind="stable")      # the paper: matches sorted by descriptor distance
                rep = reprojection.homography_reprojection_error(prev_feat.keypoints_px, feat.keypoints_px, m[order])
                if rep is not None:
                    pair["reproj_error_px"] = rep
                per_pair.append(pair)
            else:
                f_ms = (time.perf_counter() - t0) * 1e3
                kp0 = kp1 = None
            if images.has_dynamic_mask and len(feat) and measured(j):
                dyn_ratios.append(labels.dynamic_keypoint_ratio(feat.keypoints_px, frames.load_dynamic_mask(int(k))))

            t0 = time.perf_counter()
            kf_parallax = None             # vio: this frame's parallax to the keyframe
            state = True                   # vio: this frame is a state of the smoother (not one between states)
            if vio is not None:
                # the IMU up to the first sample at or after t (the preintegration splits the interval that straddles
                # t), and at the first frame over the still span the start state is found in
                t_need = t if kf is not None else t + int(round(START_SEARCH_S * 1e9))
                stop = min(int(np.searchsorted(samples.t_ns, t_need, side="left")) + 1, len(samples.t_ns))
                if stop > imu_cursor:
                    vio.add_imu(samples.t_ns[imu_cursor:stop], samples.gyro_rad_s[imu_cursor:stop],
                                samples.accel_m_s2[imu_cursor:stop])
                    imu_cursor = stop
                if kf is None:         # the first decoded frame
                    if tracker is not None:
                        tracker.first(feat)
                    start, init_used = start_state(seq, cfg, samples, t)
                    mi = cfg.motion_init          # a moving alignment is less certain than a still start
                    prior = {} if init_used != "motion" else dict(
                        rot_sigma_rad=mi.rot_sigma_rad, vel_sigma_m_s=mi.vel_sigma_m_s,
                        gyro_bias_sigma=mi.gyro_bias_sigma)
                    vio.initialize(start.t_ns, start.T_world_body, start.v_world, start.gyro_bias, start.accel_bias,
                                   **prior)
                    kf = (t, feat, j, klt_obs)
                    obs = klt_obs
                else:
                    tf = time.perf_counter()
                    state = vio.next_is_state
                    c, kf_parallax, reason = keyframe_constraint(feat, t, (kp0, kp1, tv), j, klt_obs, state)
                    obs = klt_obs if tracker is None else tracker.update(feat, m if tv is not None else None,
                                                                         tv.inlier_mask if tv is not None else None)
                    f_ms += (time.perf_counter() - tf) * 1e3   # keyframe matching is frontend work
                    t0 += time.perf_counter() - tf
                    if cfg.zupt_test == "tracks":
                        before = recent_obs[0] if recent_obs and recent_obs[0][0] == j - cfg.zupt_min_frames else None
                        stationary = (before is not None
                                      and still_parallax_px(before[1], obs, focal) < cfg.zupt_parallax_px)
                    else:
                        stationary = j - kf[2] >= cfg.zupt_min_frames and kf_parallax < cfg.zupt_parallax_px
                    vio.add_frame(t, c, stationary=stationary, tracks=obs, no_view_reason=reason)
                    if state and (kf_parallax > cfg.keyframe_parallax_px or j - kf[2] >= cfg.keyframe_max_frames):
                        kf = (t, feat, j, klt_obs)     # (a keyframe must be a state of the smoother)
                recent_obs.append((j, obs))
            elif prev_feat is not None:
                vo_results.append(tv)
            back_ms.append((time.perf_counter() - t0) * 1e3)
            if measured(j) or not figures:  # the frontend's time on the frames it measures (all without figures)
                front_ms.append(f_ms)
            if frames_log is not None:     # the smoother counts every frame added without a visual factor
                fails = None if vio is None else int(vio.tracking_failures)
                frames_log.append(FrameRecord(
                    index=int(k), t_ns=t, keypoints_px=feat.keypoints_px if detected(j) else None,
                    inliers=pair.get("inliers"),
                    parallax_px=float(kf_parallax) if kf_parallax is not None and np.isfinite(kf_parallax) else None,
                    visual_factor=None if fails is None or j == 0 or not state else fails == fails_before,
                    backend_ms=back_ms[-1]))
                fails_before = fails
            prev_feat, prev_t, prev_k, prev_j = feat, t, int(k), j
            bar.update(1)
    finally:                       # also when a frame raises: no bar left open, no decode thread left running
        if freeze:
            gc.unfreeze()
        bar.close()
        mask_stream.close()
        frames.close()
    if len(idx) - len(skipped) < 2:
        first = frames.skipped[int(idx[skipped[0]])]
        raise InputError(f"only {len(idx) - len(skipped)} of {len(idx)} frames decode (need 2); "
                         f"first that does not: {first}", seq.path)
    t_frames = np.delete(t_frames, skipped)        # the frames that have a pose

    if vio is not None:
        est = vio.estimate()
        t_est, T_est = est.t_ns, est.T_world_body
        failures = int(vio.tracking_failures)
        alignment = "se3"
        fm = np.asarray(vio.frame_ms)
        estimator = {
            "visual_factors": int(vio.visual_frames),
            "frames_without_visual_factor": {r: int(vio.no_visual.get(r, 0)) for r in NO_VISUAL_REASONS},
            "backend_states": int(vio.states),
            "smoother_resets": int(vio.resets), "smoother_refactorizations": int(vio.refactorizations),
            "zero_velocity_updates": int(vio.zupts),
            "backend_ms_p99": float(np.percentile(fm, 99)) if len(fm) else None,
            "backend_ms_max": float(fm.max()) if len(fm) else None,   # the worst frame (a window restart, mostly)
            "landmarks": int(vio.landmarks_created), "landmark_factors": int(vio.landmark_factors),
        }
    else:
        init_used = "groundtruth" if cfg.scale == "groundtruth" and has_gt else "none"
        estimator = {}
        steps = None
        if cfg.scale == "groundtruth":
            missing = [int(t) for t in t_frames if int(t) not in gt_T_cam]
            if missing:
                raise InputError(f"--scale groundtruth: no ground truth at frame time {missing[0]}", seq.path)
            steps = vo.gt_step_lengths(np.stack([gt_T_cam[int(t)] for t in t_frames]))
        T0 = gt_T_cam.get(int(t_frames[0]), cam.T_body_cam)
        chained = vo.chain(vo_results, scale=cfg.scale, gt_step_m=steps, T_world_cam0=T0)
        t_est = t_frames
        T_est = chained.T_world_cam @ np.linalg.inv(cam.T_body_cam)   # body poses, like every other backend
        failures = chained.failures
        alignment = "se3" if cfg.scale == "groundtruth" else "sim3"

    inl = [p["inliers"] for p in per_pair if "inliers" in p]
    outl = [p["outliers"] for p in per_pair if "outliers" in p]
    i_mean, i_std = _mean_std(inl)
    o_mean, o_std = _mean_std(outl)
    tor = [p["true_outlier_ratio"] for p in per_pair if "true_outlier_ratio" in p]
    rec = {
        "dataset": seq.dataset, "sequence": seq.name, "detector": cfg.detector, "mask": cfg.mask,
        "keep_ratio": cfg.keep_ratio if cfg.mask in ("learned", "random") else None,
        "budget": cfg.detectors.budget, "backend": cfg.backend, "frames": int(len(idx)),
        "inliers_mean": i_mean, "inliers_std": i_std, "outliers_mean": o_mean, "outliers_std": o_std,
        "true_outlier_ratio": float(np.mean(tor)) if tor else None,
        "dynamic_keypoint_ratio": float(np.mean(dyn_ratios)) if dyn_ratios else None,
        "rot_err_median_deg": _median([p["rot_err_deg"] for p in per_pair if "rot_err_deg" in p]),
        "reproj_error_px": _median([p["reproj_error_px"] for p in per_pair if "reproj_error_px" in p]),
        "search_space_ratio": float(np.mean(kept_ratios)),
        "frontend_ms_per_frame": float(np.median(front_ms)),
        "attention_ms_per_frame": float(np.median(att_ms)) if cfg.mask == "learned" else 0.0,
        "backend_ms_per_frame": float(np.median(back_ms[1:])) if len(back_ms) > 1 else None,
        "total_s": time.perf_counter() - t_start,
        "tracking_failures": failures,
        "two_view_results": int(len(inl)),
        "pairs_measured": int(len(per_pair)),          # consecutive pairs the frontend figures above come from
        "pair_figures_every": every if figures else None,
        "init": init_used,
        **estimator,
        "frames_skipped": len(skipped),
    }
    return RunResult(record=rec, t_ns=np.asarray(t_est, np.int64), T_world_body=np.asarray(T_est),
                     gt_t_ns=gt_t, gt_T_world_body=gt_T, alignment=alignment,
                     scores=np.stack(scores_all) if scores_all else None,
                     keep_cells=np.stack(cells_all) if cells_all else None, per_pair=per_pair, frames=frames_log,
                     states=est if vio is not None else None)


class _Tracks:
    """Feature tracks across consecutive frames: RANSAC-inlier matches carry a track id forward."""

    def __init__(self, undistort):
        self.undistort = undistort
        self.ids = np.zeros(0, np.int64)   # track id of each keypoint of the previous frame (-1: none)
        self.next_id = 0

    def first(self, feat) -> None:
        self.ids = np.full(len(feat), -1, np.int64)

    def update(self, feat, matches, inlier_mask):
        """Tracks into ``feat`` from the previous frame via ``matches`` (K,2) and their ``inlier_mask`` (K,) (None:
        every track ends); returns this frame's TrackObservations (None without matches)."""
        from backend.vio import TrackObservations
        ids = np.full(len(feat), -1, np.int64)
        obs = None
        if matches is not None and len(matches):
            m = matches[np.asarray(inlier_mask, bool)]
            a, b = m[:, 0], m[:, 1]
            new = self.ids[a] < 0
            self.ids[a[new]] = self.next_id + np.arange(int(new.sum()))
            self.next_id += int(new.sum())
            ids[b] = self.ids[a]
            obs = TrackObservations(track_id=ids[b], xy_norm=self.undistort(feat.keypoints_px[b]))
        self.ids = ids
        return obs


def shared_track_points(before, now) -> tuple[np.ndarray, np.ndarray]:
    """The normalised points (K,2), (K,2) of the tracks two frames' observations (TrackObservations) share."""
    _, a, b = np.intersect1d(before.track_id, now.track_id, assume_unique=True, return_indices=True)
    return before.xy_norm[a], now.xy_norm[b]


def still_parallax_px(before, now, focal_px: float) -> float:
    """Median image motion (px at the focal length) of the tracks two frames' observations (TrackObservations)
    share, no rotation removed; inf when they share none (or either has none)."""
    from frontend.geometry import parallax_given_rotation
    if before is None or now is None:
        return float("inf")
    par = parallax_given_rotation(*shared_track_points(before, now), np.eye(3))
    return float("inf") if par is None else par * float(focal_px)


START_SEARCH_S = 10.0   # init auto: how far into the sequence the still start is looked for (IMU only)
MIN_STILL_S = 0.3       # init auto: a still start must last at least this long (gravity and gyro bias from it)


def frame_times_imu(t_cam_ns: np.ndarray, cfg: RunConfig, seq: Sequence) -> np.ndarray:
    """Frame times on the IMU clock (``t_cam + offset``; the config's offset, else the data's): the times of the
    estimate's states."""
    off = cfg.cam_imu_offset_ns if cfg.cam_imu_offset_ns is not None else seq.cam_imu_offset_ns
    return np.asarray(t_cam_ns, dtype=np.int64) + int(off)


def imu_still_span_s(samples, t0_ns: int, cfg: RunConfig) -> float:
    """How long the body stays still from ``t0_ns`` by the IMU alone, as ``init: auto`` looks for it: windows of
    ``vio.still_s``, then of ``MIN_STILL_S`` when that finds less (a short still start), up to ``START_SEARCH_S``."""
    from backend.imu_only import still_duration_s
    still_s = still_duration_s(samples, int(t0_ns), window_s=cfg.vio.still_s, max_s=START_SEARCH_S)
    if still_s < MIN_STILL_S:      # a short still start (a short sequence, a quick take-off): shorter windows
        still_s = still_duration_s(samples, int(t0_ns), window_s=MIN_STILL_S, max_s=START_SEARCH_S)
    return still_s


def track_warmup_span_s(cfg: RunConfig, samples, t0_ns: int) -> float:
    """Seconds from the first frame (at ``t0_ns``) during which new KLT tracks may start anywhere:
    ``track_warmup_s``, after the IMU's still start when ``track_warmup_from`` is ``still_end``; 0 = no warm-up."""
    if cfg.mask == "none" or (cfg.track_warmup_s == 0 and cfg.track_warmup_from == "first_frame"):
        return 0.0
    still = imu_still_span_s(samples, t0_ns, cfg) if cfg.track_warmup_from == "still_end" else 0.0
    return still + cfg.track_warmup_s


def start_state(seq: Sequence, cfg: RunConfig, samples, t0_ns: int):
    """(first state at ``t0_ns``, the init actually used) as ``cfg.init`` says.

    ``auto``: the robot's own sensors: a still start from ``t0_ns`` found in the IMU
    (:func:`backend.imu_only.still_duration_s`) that the images do not contradict (:func:`start_disparity_px` at
    most ``init_still_max_disparity_px``); gravity and the gyroscope bias come from the whole still span
    (up to ``START_SEARCH_S``; at least ``MIN_STILL_S``). Without one (a moving start) the visual-inertial
    alignment of :func:`motion_start_state` (``motion``); a sequence with under 0.2 s of IMU is taken as still. ``still``: the first ``vio.still_s`` seconds are taken
    as still, whatever the IMU says. ``groundtruth``: the true state (an evaluation aid; needs ground truth)."""
    from backend.imu_only import still_start
    if cfg.init == "groundtruth":
        if seq.groundtruth is None:
            raise InputError("--init groundtruth needs state_groundtruth_estimate0 (or the data set's ground truth)",
                             seq.path)
        from ldyno.proxies import groundtruth_states
        return groundtruth_states(seq.groundtruth, np.array([t0_ns], np.int64), seq.path).state(0), "groundtruth"

    def still(span_s: float):       # the still start over [t0_ns, t0_ns + span_s]
        return still_start(samples, int(t0_ns), span_s, estimate_gyro_bias=True, average=cfg.vio.still_average)
    if cfg.init == "still":
        return still(cfg.vio.still_s), "still"
    if cfg.init == "motion":
        return motion_start_state(seq, cfg, samples, int(t0_ns), asked=True), "motion"
    still_s = imu_still_span_s(samples, int(t0_ns), cfg)
    span_s = (int(samples.t_ns[-1]) - int(t0_ns)) * 1e-9
    if span_s < 0.2:               # too little IMU to tell (a tiny sequence): take what there is as still
        return still(max(span_s, 0.0)), "still"
    if still_s < min(MIN_STILL_S, span_s) - 1e-9:
        return motion_start_state(seq, cfg, samples, int(t0_ns)), "motion"
    check_s = min(still_s, cfg.vio.still_s)            # the images are asked about the still start's first second
    disparity = start_disparity_px(seq, cfg, int(t0_ns), check_s)
    if disparity is not None and disparity > cfg.init_still_max_disparity_px:
        why = (f"the IMU reads still for {still_s:.1f} s from {t0_ns} but the images move {disparity:.1f} px in its "
               f"first {check_s:.1f} s (more than init_still_max_disparity_px "
               f"{cfg.init_still_max_disparity_px:g}: a constant-velocity start?)")
        log.info("%s: the moving start instead", why)
        return motion_start_state(seq, cfg, samples, int(t0_ns), why=why), "motion"
    return still(still_s), "still"


START_DISPARITY_MIN_TRACKS = 20   # start_disparity_px: fewer tracks at the first frame and the images cannot tell


def start_disparity_px(seq: Sequence, cfg: RunConfig, t0_ns: int, span_s: float) -> Optional[float]:
    """How far the images move over ``[t0_ns, t0_ns + span_s]`` (frame times on the IMU clock): the tracks that
    :func:`start_tracks` starts on the first decoded frame there, followed through the others; per frame the lower
    quartile of their distance (px) from where they started; the largest over the frames. A still camera stays at
    about a pixel (0.8–1.3 px over the first second of the real V1_01 start and its replays) whatever moves in front
    of it on up to three quarters of the tracks; a camera moving at constant velocity, which the IMU reads as still,
    moves all of them (a 0.5 m/s glide: 21 px). inf when the first frame's tracks are lost (under
    ``START_DISPARITY_MIN_TRACKS`` left: too fast to follow); None when the images cannot tell (no images, under two
    decoded frames in the span, or too few tracks on the first)."""
    if seq.images is None:
        return None
    t_all = frame_times_imu(seq.images.t_ns, cfg, seq)
    idx = np.nonzero((t_all >= t0_ns) & (t_all <= t0_ns + int(round(span_s * 1e9))))[0]
    start, worst = None, None
    for _, ids, pts in start_tracks(seq, cfg, idx, reseed=False):
        if start is None:
            if len(ids) < START_DISPARITY_MIN_TRACKS:
                return None
            start = (ids, pts)
            continue
        _, a, b = np.intersect1d(start[0], ids, assume_unique=True, return_indices=True)
        if len(a) < START_DISPARITY_MIN_TRACKS:
            return float("inf")
        d = float(np.percentile(np.linalg.norm(pts[b] - start[1][a], axis=1), 25))
        worst = d if worst is None else max(worst, d)
    return worst


def start_tracks(seq: Sequence, cfg: RunConfig, idx: np.ndarray, reseed: bool):
    """KLT tracks over the frames ``idx`` at the start (the moving start's alignment, the still start's image test):
    Shi–Tomasi corners of the whole image (300, 15 px apart) start up to 200 tracks, on every frame (``reseed``) or
    on the first decoded one only. Yields (frame index, track ids (M,), points (M,2) px) of each decoded frame; one
    that does not decode is left out (an error with ``strict``)."""
    from frontend.tracking import KltTracker, shi_tomasi_corners
    cam = seq.camera
    tracker = KltTracker(KltConfig(max_tracks=200, min_distance_px=15.0), cam.undistort_points, float(cam.K[0, 0]))
    no_seeds = np.zeros((0, 2), np.float32)
    started = False
    for k in idx:
        try:
            img = seq.images.load(int(k))
        except InputError:
            if cfg.strict:
                raise
            continue                    # an undecodable frame: the tracks go on from the last decoded one
        ids, pts = tracker.step(img, shi_tomasi_corners(img, None, 300, 15.0) if reseed or not started else no_seeds)
        started = True
        yield int(k), ids, pts


def motion_start_state(seq: Sequence, cfg: RunConfig, samples, t0_ns: int, asked: bool = False,
                       why: Optional[str] = None):
    """The first state from a moving start: KLT tracks (Shi–Tomasi corners, the whole image) over the first
    ``motion_init.window_s`` seconds from ``t0_ns``, aligned with the IMU (:func:`backend.vi_init.motion_start`).
    An InputError that names the other starts when the alignment cannot be trusted (``asked``: it was
    requested with ``--init motion``, not chosen by ``auto``; ``why``: why ``auto`` chose it, for the message;
    default: no still start in the IMU)."""
    from backend.vi_init import MotionInitError, motion_start
    from ldyno.proxies import imu_noise_of
    mcfg = cfg.motion_init
    hint = ("start at a still frame (--first-frame), or pass --init groundtruth (an evaluation aid) or --init still "
            "(take the start as still anyway)")
    if seq.images is None:
        raise InputError(f"no still start in the IMU from {t0_ns} and no images for a visual-inertial start; {hint}",
                         seq.path)
    cam = seq.camera
    t_all = frame_times_imu(seq.images.t_ns, cfg, seq)
    idx = np.nonzero((t_all >= t0_ns) & (t_all <= t0_ns + int(mcfg.window_s * 1e9)))[0]
    idx = idx[t_all[idx] <= samples.t_ns[-1]]
    t_used, tracks = [], []
    for k, ids, pts in start_tracks(seq, cfg, idx, reseed=True):    # an undecodable frame is left out
        t_used.append(int(t_all[k]))
        tracks.append((ids, cam.undistort_points(pts) if len(pts) else pts))
    try:
        res = motion_start(samples, np.asarray(t_used, np.int64), tracks, cam.T_body_cam, float(cam.K[0, 0]), mcfg,
                           gravity_m_s2=imu_noise_of(seq).gravity_m_s2, T_body_imu=seq.imu.T_body_imu,
                           max_gap_ns=cfg.vio.max_imu_gap_ns)
    except MotionInitError as exc:
        because = "" if asked else f"{why or f'no still start in the IMU from {t0_ns}'}, and "
        raise InputError(f"{because}the visual-inertial start failed: {exc}; {hint}", seq.path) from None
    log.info("moving start: visual-inertial alignment over %d frames, %d tracks, |g| %.2f m/s² before it was "
             "fixed, rays within %.3f deg (median)", res.frames, res.features, res.gravity_free_m_s2,
             res.residual_deg)
    return res.start


def _run_imu_only(seq: Sequence, cfg: RunConfig, t_start: float) -> RunResult:
    """IMU-only dead reckoning (factor graph) at the camera (or ground-truth) timestamps."""
    from backend.imu_only import imu_only_trajectory
    from ldyno.proxies import imu_noise_of, imu_samples_of
    samples = imu_samples_of(seq)
    if seq.images is not None:
        t_frames = frame_times_imu(seq.images.t_ns, cfg, seq)[cfg.first_frame:]
    else:
        t_frames = seq.require_groundtruth().t_ns[cfg.first_frame:]
    if cfg.max_frames is not None:
        t_frames = t_frames[: cfg.max_frames]
    if len(t_frames) < 2:
        raise InputError("needs at least 2 frames", seq.path)
    if samples.t_ns[0] > t_frames[0] or samples.t_ns[-1] < t_frames[-1]:
        raise InputError("IMU does not cover the frames used", seq.path)
    start, init_used = start_state(seq, cfg, samples, int(t_frames[0]))
    t0 = time.perf_counter()
    est = imu_only_trajectory(samples, imu_noise_of(seq), start, t_frames, T_body_imu=seq.imu.T_body_imu)
    back_ms = (time.perf_counter() - t0) * 1e3 / len(t_frames)
    gt_t = gt_T = None
    if seq.groundtruth is not None:
        gt_t, gt_T = groundtruth_at(seq, t_frames)
    rec = {"dataset": seq.dataset, "sequence": seq.name, "detector": None, "mask": None, "keep_ratio": None,
           "backend": "imu", "frames": int(len(t_frames)), "inliers_mean": None, "inliers_std": None,
           "outliers_mean": None, "outliers_std": None, "true_outlier_ratio": None, "dynamic_keypoint_ratio": None,
           "rot_err_median_deg": None, "reproj_error_px": None, "search_space_ratio": None,
           "frontend_ms_per_frame": None, "attention_ms_per_frame": None, "backend_ms_per_frame": back_ms,
           "total_s": time.perf_counter() - t_start, "tracking_failures": 0, "init": init_used,
           "frames_skipped": None}
    return RunResult(record=rec, t_ns=est.t_ns, T_world_body=est.T_world_body, gt_t_ns=gt_t,
                     gt_T_world_body=gt_T, alignment="se3")


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool, desc: str):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="frame", leave=False, dynamic_ncols=True)


# --------------------------------------------------------------------------------------- files

def with_alignment_fallback(score, result: RunResult) -> dict:
    """``score(align)`` with the result's alignment; a still (or straight-line) ground truth has no SE(3)/Sim(3)
    alignment, and is then scored from the common start (``align="none"``, recorded as such) with a warning."""
    try:
        return score(result.alignment)
    except InputError as exc:
        if "cannot align" not in str(exc):
            raise
        log.warning("%s; scoring without alignment", exc)
        return score("none")


def trajectory_scores(result: RunResult) -> dict:
    """The trajectory keys of a metrics record (APE, RPE, alignment) of ``result``; None without ground truth."""
    from ldyno.evaluation.metrics import ate_from_arrays, rpe_from_arrays
    from ldyno.evaluation.results import trajectory_metrics
    if result.gt_t_ns is None or len(result.gt_t_ns) < 3:
        return trajectory_metrics()

    def score(align: str) -> dict:
        args = (result.gt_t_ns, result.gt_T_world_body, result.t_ns, result.T_world_body)
        return trajectory_metrics(ate_from_arrays(*args, align=align), rpe_from_arrays(*args, align=align))
    return with_alignment_fallback(score, result)


def write_result(out_dir: Path, seq: Sequence, cfg: RunConfig, result: RunResult) -> dict:
    """Write one result folder's files into ``out_dir`` (an existing, e.g. temporary, folder); return the record."""
    from ldyno.config import dump_yaml
    from ldyno.evaluation.records import empty_record, write_record
    from ldyno.evaluation.results import score_run
    title = f"{seq.name}: {cfg.detector}/{cfg.mask}/{cfg.backend}"
    traj = with_alignment_fallback(lambda align: score_run(out_dir, result.t_ns, result.T_world_body, result.gt_t_ns,
                                                           result.gt_T_world_body, align=align, title=title), result)
    record = empty_record(**result.record)
    record.update(traj)
    cfg_dict = dataclasses.replace(cfg, dataset=seq.dataset, path=str(seq.path))
    (out_dir / "config.yaml").write_text(dump_yaml(cfg_dict))
    if result.scores is not None:
        (out_dir / "attention").mkdir(exist_ok=True)
        kw = {"keep": result.keep_cells} if result.keep_cells is not None else {}
        np.savez_compressed(out_dir / "attention" / "scores.npz", t_ns=result.t_ns if len(result.t_ns) ==
                            len(result.scores) else seq.images.t_ns[cfg.first_frame:cfg.first_frame + len(result.scores)],
                            scores=result.scores, **kw)
    write_record(out_dir / "metrics.json", record)
    return record


def _viewer(viz: bool):
    """The viewer module when ``viz`` (InputError now, before the run, when the rerun SDK is missing), else None."""
    if not viz:
        return None
    from ldyno.evaluation import viewer
    viewer.require_rerun()
    return viewer


def run(cfg: RunConfig, out: str | Path, force: bool = False, progress: bool = True, viz: bool = False) -> dict:
    """``ldyno-vio run`` with a dataset: estimate, score, and write ``out`` atomically. Returns the record.
    ``viz``: also ``out/run.rrd`` for the rerun viewer (an output, not an estimation setting: not in RunConfig)."""
    from ldyno.outdir import atomic_dir, check_out_dir
    check_out_dir(out, force)
    viewer = _viewer(viz)
    seq = resolve_sequence(cfg)
    result = run_sequence(seq, cfg, progress=progress, record_frames=viz)
    with atomic_dir(out, force) as tmp:
        record = write_result(tmp, seq, cfg, result)
        if viewer is not None:
            viewer.write_rrd(tmp / viewer.RRD_NAME, seq, cfg, result, progress=progress)
    return record


# ------------------------------------------------------------------------------ embedded default

def cache_dir() -> Path:
    """``$LDYNO_CACHE`` or the user cache folder (``$XDG_CACHE_HOME/ldyno-vio``, ``~/.cache/ldyno-vio``)."""
    env = os.environ.get("LDYNO_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ldyno-vio"


def default_sequence(progress: bool = True) -> Path:
    """Path of the embedded default synthetic sequence, rendered into the cache on first use."""
    import hashlib

    from ldyno.config import dump_yaml
    from ldyno.data.synthetic.config import default_synth_config
    from ldyno.data.synthetic.generate import GENERATOR_VERSION, generate
    scfg = default_synth_config()
    # keyed on the config and the generator version, so a changed renderer never serves an old cache
    key = hashlib.sha256(f"{GENERATOR_VERSION}\n{dump_yaml(scfg)}".encode()).hexdigest()[:12]
    path = cache_dir() / "synthetic" / f"default-{key}"
    if (path / "mav0" / "cam0" / "data.csv").is_file():
        log.info("using the cached default sequence %s", path)
        return path
    log.info("rendering the default synthetic sequence into %s (once)", path)
    generate(scfg, path, force=True, progress=progress)
    return path


def run_default(cfg: RunConfig, out: str | Path, force: bool = False, progress: bool = True,
                viz: bool = False) -> tuple[dict, dict]:
    """The embedded default: the cached synthetic room with ``cfg``'s mask (learned by default) in ``out``
    and the same run over the full image in ``out/full``. Returns (masked record, full-image record).
    ``viz``: also ``out/run.rrd`` (the masked run) for the rerun viewer."""
    from ldyno.outdir import atomic_dir, check_out_dir
    check_out_dir(out, force)
    viewer = _viewer(viz)
    path = default_sequence(progress)
    cfg = dataclasses.replace(cfg, dataset="synthetic", path=str(path))
    seq = open_sequence("synthetic", path)
    full_cfg = dataclasses.replace(cfg, mask="none")
    res = run_sequence(seq, cfg, progress, record_frames=viz)
    res_full = run_sequence(seq, full_cfg, progress)
    with atomic_dir(out, force) as tmp:
        rec = write_result(tmp, seq, cfg, res)
        if viewer is not None:
            viewer.write_rrd(tmp / viewer.RRD_NAME, seq, cfg, res, progress=progress)
        (tmp / "full").mkdir()
        rec_full = write_result(tmp / "full", seq, full_cfg, res_full)
    return rec, rec_full


SUMMARY_ROWS = (
    ("ATE RMSE (m)", "ate_rmse_m", "{:.4f}"), ("ATE max (m)", "ate_max_m", "{:.4f}"),
    ("RPE trans (m)", "rpe_trans_m", "{:.4f}"), ("RPE rot (deg)", "rpe_rot_deg", "{:.3f}"),
    ("pairs measured", "pairs_measured", "{:d}"),
    ("inliers / pair", "inliers_mean", "{:.1f}"), ("outliers / pair", "outliers_mean", "{:.1f}"),
    ("true outlier ratio", "true_outlier_ratio", "{:.3f}"), ("dynamic keypoints", "dynamic_keypoint_ratio", "{:.3f}"),
    ("rot err median (deg)", "rot_err_median_deg", "{:.3f}"), ("reproj error (px)", "reproj_error_px", "{:.2f}"),
    ("search space", "search_space_ratio", "{:.3f}"), ("frontend ms/frame", "frontend_ms_per_frame", "{:.1f}"),
    ("attention ms/frame", "attention_ms_per_frame", "{:.1f}"), ("backend ms/frame", "backend_ms_per_frame", "{:.1f}"),
    ("backend ms p99", "backend_ms_p99", "{:.1f}"), ("backend ms max", "backend_ms_max", "{:.0f}"),
    ("smoother states", "backend_states", "{:d}"), ("visual factors", "visual_factors", "{:d}"),
    ("tracking failures", "tracking_failures", "{:d}"), ("smoother resets", "smoother_resets", "{:d}"),
    ("QR re-solves", "smoother_refactorizations", "{:d}"), ("zero-velocity updates", "zero_velocity_updates", "{:d}"),
    ("total (s)", "total_s", "{:.1f}"),
)


def summary_table(records: list[dict], labels: list[str]) -> str:
    """Plain-text table of the main figures, one column per record."""
    def cell(rec: dict, key: str, fmt: str) -> str:
        v = rec.get(key)
        if v is None:
            return "—"
        try:
            return fmt.format(int(v) if fmt == "{:d}" else v)
        except (TypeError, ValueError):
            return str(v)
    width = max(len(r[0]) for r in SUMMARY_ROWS)
    cols = [max(len(lab), 10) for lab in labels]
    lines = [" " * width + "  " + "  ".join(lab.rjust(c) for lab, c in zip(labels, cols))]
    for name, key, fmt in SUMMARY_ROWS:
        lines.append(name.ljust(width) + "  " + "  ".join(cell(r, key, fmt).rjust(c) for r, c in zip(records, cols)))
    return "\n".join(lines)
