"""Command-line flags of ``run`` (and ``bench``/``compare``) and their mapping onto :class:`RunConfig`.

Precedence: RunConfig defaults ← ``--config FILE.yaml`` (same keys, nested sections ``detectors:``,
``geometry:``, ``vio:``) ← flags given on the command line. Unknown YAML keys are an error.
"""

from __future__ import annotations

import argparse
from typing import Any

from ldyno.config import load_yaml, merge
from ldyno.data import DATASETS
from ldyno.data.rosbag import add_bag_arguments
from ldyno.pipeline import BACKENDS, MASKS, RunConfig

DETECTOR_CHOICES = ("orb", "sift", "fast", "kaze", "akaze", "brisk", "superpoint", "xfeat")


def add_run_arguments(p: argparse.ArgumentParser, *, single: bool = True) -> None:
    """Flags shared by ``run`` (``single``) and the drivers over it (which take lists instead)."""
    p.add_argument("--config", default=None, help="YAML file with RunConfig keys (flags override it)")
    p.add_argument("--dataset", choices=DATASETS, default=None,
                   help="data set format (omit for the embedded default synthetic sequence)")
    add_bag_arguments(p)
    if single:
        p.add_argument("--path", default=None, help="sequence folder (default: $LDYNO_DATA/<dataset>/<sequence>)")
        p.add_argument("--detector", choices=DETECTOR_CHOICES, default=None, help="keypoint detector (default orb)")
        p.add_argument("--mask", choices=MASKS, default=None, help="keep mask (default learned)")
        p.add_argument("--backend", choices=BACKENDS, default=None, help="estimator (default vio)")
    p.add_argument("--sequence", default=None, help="sequence name under $LDYNO_DATA/<dataset>/ when --path is omitted")
    p.add_argument("--keep-ratio", type=float, default=None, help="kept fraction of the image area (default 0.51)")
    p.add_argument("--budget", choices=["proportional", "fixed"], default=None,
                   help="keypoint budget under a mask: fixed (max-keypoints inside the mask; default) or proportional to "
                        "the kept area")
    p.add_argument("--max-keypoints", type=int, default=None, help="keypoints over the full image (default 1000)")
    p.add_argument("--scale", choices=["groundtruth", "none"], default=None,
                   help="vo backend: translation scale from ground truth (default) or none (Sim(3) alignment)")
    p.add_argument("--init", choices=["auto", "still", "motion", "groundtruth"], default=None,
                   help="first state: auto (default: a still start found in the IMU, else motion), still (the first "
                        "second is still), motion (KLT tracks of the first 2 s aligned with the IMU) or groundtruth "
                        "(evaluation aid: the true first state)")
    p.add_argument("--cam-imu-offset-ns", type=int, default=None,
                   help="camera-IMU time offset: a frame stamped t was taken at IMU time t + offset (default 0)")
    p.add_argument("--checkpoint", default=None, help="learned-mask checkpoint (default: the shipped one)")
    p.add_argument("--superpoint-weights", default=None, help="superpoint_v1.pth for --detector superpoint")
    p.add_argument("--first-frame", type=int, default=None, help="index of the first frame used")
    p.add_argument("--max-frames", type=int, default=None, help="use at most this many frames")
    p.add_argument("--lag-s", type=float, default=None, help="VIO fixed-lag window (s, default 2)")
    p.add_argument("--threads", type=int, default=None, help="torch threads for attention inference")
    p.add_argument("--no-pair-figures", dest="pair_figures", action="store_false", default=None,
                   help="vio: skip the paper's per-pair frontend figures (matches, two-view, true outliers; null in "
                        "metrics.json): the estimator's own work only, the same trajectory")
    p.add_argument("--pair-figures-every", type=int, default=None, metavar="N",
                   help="measure the per-pair frontend figures on every N-th consecutive pair (run's default 4, "
                        "bench's 1: every pair); the trajectory does not depend on it")
    p.add_argument("--strict", action="store_true", default=None,
                   help="a cam0 image that fails to decode is an error (default: skip that frame with a warning; "
                        "metrics.json counts it in frames_skipped)")


def run_config_from_args(args: argparse.Namespace, defaults: RunConfig = RunConfig()) -> RunConfig:
    """``defaults`` ← YAML ← flags (only those given)."""
    cfg = defaults
    if args.config:
        cfg = merge(cfg, load_yaml(args.config), source=args.config)
    flags: dict[str, Any] = {}
    for key in ("dataset", "path", "sequence", "detector", "mask", "backend", "keep_ratio", "scale", "init",
                "cam_imu_offset_ns", "checkpoint", "first_frame", "max_frames", "threads", "seed", "strict",
                "pair_figures", "pair_figures_every"):
        v = getattr(args, key, None)
        if v is not None:
            flags[key] = v
    det: dict[str, Any] = {}
    if getattr(args, "budget", None):
        det["budget"] = args.budget
    if getattr(args, "max_keypoints", None):
        det["max_keypoints"] = args.max_keypoints
    if getattr(args, "superpoint_weights", None):
        det["superpoint"] = {"weights": args.superpoint_weights}
    if det:
        flags["detectors"] = det
    bag = {k: getattr(args, k) for k in ("calib", "imu_calib", "image_topic", "imu_topic", "groundtruth")
           if getattr(args, k, None) is not None}
    if bag:
        flags["rosbag"] = bag
    if getattr(args, "lag_s", None) is not None:
        flags["vio"] = {"lag_s": args.lag_s}
    return merge(cfg, flags, source="command line").validate()
