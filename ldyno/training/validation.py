"""The validation mask metrics that pick the epoch: which keypoints the learned mask keeps.

On each validation sequence (synthetic, with the renderer's ``cam0/dynamic_mask``) the full-image ORB keypoints
of every frame are detected once and flagged dynamic from the mask (ground truth used for this metric only,
never as a training target). Each epoch the model scores every pair as ``run`` does (frame k − pair_gap with
frame k, the first frame with itself; scores filtered by ``val_smoothing``, ``val_min_frames`` and ``val_neighbour_min``
as ``run`` filters them, :class:`ldyno.model.inference.ScoreFilter`), keeps the top cells of
``val_keep_ratio`` of the area (:func:`frontend.masking.select_cells`), and per frame it scores the mask as a classifier of
static keypoints:

- ``val_dynamic_keypoint_ratio``: the dynamic share of the kept keypoints (1 − precision), below the full image's
  share (which a random mask of any area keeps on average) when the mask avoids moving objects;
- ``val_static_recall``: the share of the frame's static keypoints the mask keeps (a random mask keeps about
  its area, ``val_keep_ratio``) — a mask that avoids moving objects by keeping textureless cells scores low here;
- ``val_dynamic_recall``: the share of the frame's dynamic keypoints it keeps (random: about its area too);
- ``val_informedness``: static recall − dynamic recall (Youden's J of the mask as a static-keypoint classifier),
  the selection metric (higher is better): 0 for the full image and, on average, for a random mask of any area;
  1 for a mask that keeps every static keypoint and no dynamic one. It rewards avoiding moving objects and keeping
  the static features the estimator needs, in one chance-corrected number.

Each is the mean over frames, averaged over the sequences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from frontend.detectors import DetectorConfig, create_detector, keypoint_pixels
from frontend.masking import keypoint_cells, select_cells
from ldyno.data.sequence import Sequence
from ldyno.errors import InputError
from ldyno.model.inference import ScoreFilter
from ldyno.training.config import TrainConfig
from ldyno.model.inference import resize_frame


@dataclass
class ValidationSequence:
    name: str
    frames: np.ndarray             # (F, H, W) uint8 frames at the model input size
    image_hw: tuple[int, int]      # full image size
    kp_cell: list[np.ndarray]      # per frame: (K,) int flat cell index of each full-image ORB keypoint
    kp_dynamic: list[np.ndarray]   # per frame: (K,) bool keypoint on the renderer's dynamic mask
    full_ratio: float              # mean over frames of the dynamic share of all keypoints (the full image)


def load_validation_sequence(seq: Sequence, cfg: TrainConfig, *, orb_features: int = 1000) -> ValidationSequence:
    images = seq.require_images()
    if not images.has_dynamic_mask:
        raise InputError("validation sequences need cam0/dynamic_mask/ (written by `ldyno-vio synth`)", seq.path)
    mc = cfg.model
    orb = create_detector("orb", DetectorConfig(max_keypoints=orb_features))
    hw = (seq.camera.height, seq.camera.width)
    in_w, in_h = mc.input_size_for(hw)       # as run's scorer resizes these frames
    grid = mc.grid_for(hw)
    frames = np.empty((len(images), in_h, in_w), np.uint8)
    cells, dyn, ratios = [], [], []
    for i in range(len(images)):
        img = images.load(i)
        frames[i] = resize_frame(img, in_w, in_h)
        kp = orb.detect(img, None, None).keypoints_px.astype(np.float64).reshape(-1, 2)
        mask = images.load_dynamic_mask(i).astype(bool)
        r, c = keypoint_pixels(kp, mask.shape)
        d = mask[r, c]
        row, col = keypoint_cells(kp, grid, hw)
        cells.append(row * grid[1] + col)
        dyn.append(d)
        if len(kp):
            ratios.append(float(d.mean()))
    return ValidationSequence(name=seq.name, frames=frames, image_hw=hw, kp_cell=cells, kp_dynamic=dyn,
                              full_ratio=float(np.mean(ratios)) if ratios else 0.0)


@torch.no_grad()
def frame_scores(model, frames: np.ndarray, device, gap: int = 1, batch: int = 32) -> np.ndarray:
    """(F, M, N) raw attention of pairs (frame k − gap, frame k), ``gap`` the model's ``pair_gap``, as ``run`` pairs
    them (the earliest frame near the start, the first frame paired with itself)."""
    x = torch.from_numpy(frames).float().div_(255.0)[:, None]
    prev = x[np.maximum(np.arange(len(x)) - gap, 0)]
    out = []
    for i in range(0, len(x), batch):
        s, _, _ = model.attend(prev[i:i + batch].to(device), x[i:i + batch].to(device))
        out.append(s.double().cpu().numpy())
    return np.concatenate(out)


def mask_metric(model, vals: list[ValidationSequence], cfg: TrainConfig, device) -> dict:
    """{val_dynamic_keypoint_ratio, val_static_recall, val_dynamic_recall, val_informedness (learned mask),
    val_full_dynamic_ratio (full image), val_kept_keypoints}."""
    was = model.training
    model.eval()
    learned, recall, drecall, full, kept = [], [], [], [], []
    try:
        for v in vals:
            raw = frame_scores(model, v.frames, device, cfg.model.pair_gap)
            filt = ScoreFilter(cfg.val_smoothing, cfg.val_min_frames, cfg.val_neighbour_min)
            ratios, recalls, drecalls, counts = [], [], [], []
            for k in range(len(raw)):
                s = filt(raw[k])
                keep = select_cells(s, cfg.val_keep_ratio, v.image_hw).ravel()
                sel = keep[v.kp_cell[k]]
                static = ~v.kp_dynamic[k]
                if sel.any():
                    ratios.append(float(v.kp_dynamic[k][sel].mean()))
                if static.any():
                    recalls.append(float((sel & static).sum() / static.sum()))
                if (~static).any():
                    drecalls.append(float((sel & ~static).sum() / (~static).sum()))
                counts.append(int(sel.sum()))
            learned.append(float(np.mean(ratios)) if ratios else 0.0)
            recall.append(float(np.mean(recalls)) if recalls else 0.0)
            drecall.append(float(np.mean(drecalls)) if drecalls else 0.0)
            full.append(v.full_ratio)
            kept.append(float(np.mean(counts)))
    finally:
        model.train(was)
    rec, drec = float(np.mean(recall)), float(np.mean(drecall))
    return {"val_dynamic_keypoint_ratio": float(np.mean(learned)), "val_static_recall": rec,
            "val_dynamic_recall": drec, "val_informedness": rec - drec,
            "val_full_dynamic_ratio": float(np.mean(full)), "val_kept_keypoints": float(np.mean(kept))}
