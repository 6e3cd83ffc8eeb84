"""Detector timing for scripts/bench: per-frame ms over the full image vs under a mask, interleaved.

``time_detectors(images, names, keep_ratio=0.51, repeats=3)`` → ``{name: {"full": ms, "masked": ms,
"full_min", "full_max", "masked_min", "masked_max", "keypoints_full", "keypoints_masked",
"mask_kept_ratio"}}`` (medians over every frame × repeat). For each repeat and frame, every detector
runs full then masked, so machine noise hits both alike. Masks (one per frame, unless given):
``"smooth"`` — a learned-style block mask (seeded random scores smoothed over the cell grid, so the
kept cells form a few coherent regions, as an attention map does) or ``"random"`` — the random block
control (fragmented: the detectors cannot crop and only the smaller keypoint budget saves time).
The budget is the config's (default fixed). Torch/OpenCV thread counts are the caller's.
"""

from __future__ import annotations

import time
from typing import Sequence

import cv2
import numpy as np

from frontend.detectors import DetectorConfig, create_detector
from frontend.errors import FrontendError
from frontend.masking import block_mask, kept_ratio, random_block_mask

MASK_KINDS = ("smooth", "random")


def smooth_scores(grid_mn: tuple[int, int], seed: int, sigma_cells: float = 2.0) -> np.ndarray:
    """Seeded, spatially coherent random scores on an M×N grid (a stand-in for an attention map)."""
    rng = np.random.default_rng(int(seed))
    s = rng.random(tuple(int(v) for v in grid_mn)).astype(np.float64)
    return cv2.GaussianBlur(s, (0, 0), sigma_cells, borderType=cv2.BORDER_REFLECT) + 1e-9


def bench_masks(image_hw: tuple[int, int], n: int, keep_ratio: float, kind: str = "smooth",
                grid_mn: tuple[int, int] = (15, 24), seed: int = 0) -> list[np.ndarray]:
    if kind not in MASK_KINDS:
        raise FrontendError(f"unknown bench mask {kind!r} (expected one of {', '.join(MASK_KINDS)})")
    if kind == "random":
        return [random_block_mask(grid_mn, keep_ratio, image_hw, seed + i) for i in range(n)]
    return [block_mask(smooth_scores(grid_mn, seed + i), keep_ratio, image_hw) for i in range(n)]


def time_detectors(images: Sequence[np.ndarray], names: Sequence[str], keep_ratio: float = 0.51,
                   repeats: int = 3, *, mask_kind: str = "smooth", masks: Sequence[np.ndarray] | None = None,
                   cfg: DetectorConfig | None = None, grid_mn: tuple[int, int] = (15, 24),
                   seed: int = 0) -> dict[str, dict[str, float]]:
    """Median per-frame detect() time (ms) of each detector over the full image and under a mask."""
    if not images:
        raise FrontendError("time_detectors needs at least one image")
    if masks is None:
        masks = bench_masks(images[0].shape, len(images), keep_ratio, mask_kind, grid_mn, seed)
    if len(masks) != len(images):
        raise FrontendError(f"{len(masks)} masks for {len(images)} images")
    dets = {name: create_detector(name, cfg) for name in names}
    for d in dets.values():                      # warm-up (allocations, lazy init)
        d.detect(images[0])
        d.detect(images[0], masks[0])
    t = {name: {"full": [], "masked": []} for name in names}
    nk = {name: {"full": [], "masked": []} for name in names}
    for _ in range(int(repeats)):
        for img, m in zip(images, masks):
            for name, d in dets.items():
                for key, mm in (("full", None), ("masked", m)):
                    a = time.perf_counter()
                    f = d.detect(img, mm)
                    t[name][key].append((time.perf_counter() - a) * 1e3)
                    nk[name][key].append(len(f))
    out = {}
    for name in names:
        rec = {}
        for key in ("full", "masked"):
            v = np.asarray(t[name][key])
            rec[key] = float(np.median(v))
            rec[f"{key}_min"] = float(v.min())
            rec[f"{key}_max"] = float(v.max())
            rec[f"keypoints_{key}"] = float(np.mean(nk[name][key]))
        rec["mask_kept_ratio"] = float(np.mean([kept_ratio(m) for m in masks]))
        out[name] = rec
    return out
