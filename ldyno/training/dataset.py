"""Training data: decoded, downsized frames cached in memory per sequence, IMU proxy targets per pair,
optional per-cell consistency labels, time-split windows and photometric augmentation."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from frontend.detectors import DetectorConfig, create_detector
from frontend.matching import match
from ldyno.data.sequence import Sequence
from ldyno.errors import InputError
from ldyno.model.inference import resize_frame
from ldyno.training.config import AugmentConfig, TrainConfig
from ldyno.training.consistency import cell_counts, cell_targets
from ldyno.training.geometry import T_from_rel6, compose_over_gap, rel6_from_T
from ldyno.training.targets import groundtruth_rel6, proxy_rel6


@dataclass
class SequenceData:
    name: str
    frames: np.ndarray                 # (F, H, W) uint8 frames resized to the model input
    proxy6: np.ndarray                 # (F−1, 6) float32 IMU proxy [t, so3 log] per consecutive pair
    gt6: np.ndarray | None             # (F−1, 6) float32 ground truth (metrics only) or None
    cell_target: np.ndarray | None     # (F−1, M, N) float32 fraction of consistent matches per cell of frame
                                       # k+1 (matched with frames max(0, k+1−gap), gap in label_gaps)
    cell_weight: np.ndarray | None     # (F−1, M, N) float32: 1 where a cell has labelled matches, else
                                       # ConsistencyConfig.unlabelled_weight
    label_counts: dict | None = None   # labelled matches vs the renderer's dynamic mask (a report, never a target):
                                       # {inconsistent_dynamic, inconsistent_static, consistent_dynamic,
                                       #  consistent_static}; None without labels or dynamic masks


def uses_labels(cfg: TrainConfig) -> bool:
    return cfg.objective in ("pose+consistency", "consistency")


def label_precision_recall(counts: dict) -> dict:
    """Precision (inconsistent matches that are on moving objects) and recall (matches on moving objects that are
    labelled inconsistent) of the consistency labels, from summed :attr:`SequenceData.label_counts`."""
    tp, fp, fn = counts["inconsistent_dynamic"], counts["inconsistent_static"], counts["consistent_dynamic"]
    return {"label_precision": tp / (tp + fp) if tp + fp else None, "label_recall": tp / (tp + fn) if tp + fn else None,
            **counts}


def load_sequence_data(seq: Sequence, cfg: TrainConfig, *, progress: bool = False, estimate=None) -> SequenceData:
    """Decode every frame once, resize it to the model input (``ModelConfig.input_size_for``: of the frames'
    aspect ratio when theirs is not the input's, as ``run`` does), and build targets (and labels if needed).
    ``estimate``: the proxies' start states (cfg.proxy_init "vio"/"estimate"), None = computed here."""
    images = seq.require_images()
    if len(images) < cfg.window + 1:
        raise InputError(f"sequence has {len(images)} frames; training needs at least {cfg.window + 1}", seq.path)
    mc = cfg.model
    proxy6 = proxy_rel6(seq, cfg.proxy_init, estimate).astype(np.float32)
    gt6 = groundtruth_rel6(seq)
    want_labels = uses_labels(cfg)
    counts = dict.fromkeys(("inconsistent_dynamic", "inconsistent_static", "consistent_dynamic",
                            "consistent_static"), 0) if want_labels and images.has_dynamic_mask else None
    cc = cfg.consistency
    orb = create_detector("orb", DetectorConfig(max_keypoints=cc.orb_features)) if want_labels else None
    hw = (seq.camera.height, seq.camera.width)
    in_w, in_h = mc.input_size_for(hw)       # the model input, or one of the frames' aspect ratio (as run's)
    grid = mc.grid_for(hw)
    frames = np.empty((len(images), in_h, in_w), np.uint8)
    targets, weights = [], []
    recent: deque = deque(maxlen=max(cc.label_gaps))   # features of the last max(label_gaps) frames
    T_rel = T_from_rel6(proxy6.astype(np.float64))  # (F−1, 4, 4) proxy T_cam_k_cam_k+1
    for i in tqdm(range(len(images)), desc=f"load {seq.name}", disable=not progress, leave=False):
        img = images.load(i)
        frames[i] = resize_frame(img, in_w, in_h)
        if want_labels:
            cur = orb.detect(img, None, None)
            if recent:
                n_cons = n_inc = 0.0
                for gap in sorted({min(g, len(recent)) for g in cc.label_gaps}):   # early frames: fewer, shorter
                    src = i - gap                        # frame max(0, i − gap)
                    ref = recent[-gap]
                    ij = match(ref.descriptors, cur.descriptors, orb.norm, cc.match_ratio)
                    k0 = ref.keypoints_px[ij[:, 0]].astype(np.float64)
                    k1 = cur.keypoints_px[ij[:, 1]].astype(np.float64)
                    rel = rel6_from_T(np.linalg.multi_dot([np.eye(4), *T_rel[src:i]]) if gap > 1 else T_rel[src])
                    c, n = cell_counts(k0, k1, seq.camera, rel, grid, cc)
                    n_cons, n_inc = n_cons + c, n_inc + n
                    if counts is not None and len(k1):
                        _count_labels(counts, k0, k1, seq, rel, i, src, cc)
                t, w = cell_targets(n_cons, n_inc, cc)
                targets.append(t)
                weights.append(w)
            recent.append(cur)
    return SequenceData(name=seq.name, frames=frames, proxy6=proxy6,
                        gt6=None if gt6 is None else gt6.astype(np.float32),
                        cell_target=np.stack(targets) if want_labels else None,
                        cell_weight=np.stack(weights) if want_labels else None, label_counts=counts)


def _count_labels(counts: dict, k0: np.ndarray, k1: np.ndarray, seq: Sequence, rel6: np.ndarray, i: int, src: int,
                  cc) -> None:
    """Add frame ``i``'s labelled matches to ``counts``; a match is dynamic when either end lies on the
    renderer's dynamic mask (frame ``src`` / frame ``i``)."""
    from frontend.detectors import keypoint_pixels
    from ldyno.training.consistency import epipolar_error_px
    cam = seq.camera
    err = epipolar_error_px(cam.undistort_points(k0), cam.undistort_points(k1), rel6, cam.fx, cc.min_translation_m)
    dyn = np.zeros(len(k1), bool)
    for kp, f in ((k0, src), (k1, i)):
        m = seq.images.load_dynamic_mask(f).astype(bool)
        r, c = keypoint_pixels(kp, m.shape)
        dyn |= m[r, c]
    inc, con = err > cc.inconsistent_px, err < cc.consistent_px
    counts["inconsistent_dynamic"] += int((inc & dyn).sum())
    counts["inconsistent_static"] += int((inc & ~dyn).sum())
    counts["consistent_dynamic"] += int((con & dyn).sum())
    counts["consistent_static"] += int((con & ~dyn).sum())


def window_span(cfg: TrainConfig) -> int:
    """Frames a training window covers: ``window`` frames, ``model.pair_gap`` apart."""
    return (cfg.window - 1) * cfg.model.pair_gap + 1


def split_windows(data: list[SequenceData], cfg: TrainConfig) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """(train, val) windows as (sequence index, first frame). Split by time: the last ``val_fraction`` of each
    sequence's frames is validation; training windows overlap (``window_stride``), validation windows tile
    their part so each validation pair counts once."""
    span = window_span(cfg)
    train, val = [], []
    for si, d in enumerate(data):
        f = len(d.frames)
        split = f - max(span, int(round(cfg.val_fraction * f)))
        if split < span:
            raise InputError(f"sequence {d.name}: {f} frames are too few for window {cfg.window} (pair gap "
                             f"{cfg.model.pair_gap}) with val_fraction {cfg.val_fraction}")
        train += [(si, s) for s in range(0, split - span + 1, cfg.window_stride)]
        val += [(si, s) for s in range(split, f - span + 1, span - 1)]
    return train, val


def _compose_pairs(rel6: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(F−1, 6) consecutive-pair poses → (len(idx)−1, 6) poses of the pairs (idx[j], idx[j+1]), equally spaced."""
    gap = int(idx[1] - idx[0])
    steps = rel6[idx[0]:idx[-1]]
    if gap == 1:
        return steps
    return compose_over_gap(steps, gap, step=gap).astype(rel6.dtype)


def make_batch(data: list[SequenceData], windows: list[tuple[int, int]], w: int,
               gap: int = 1) -> dict[str, torch.Tensor | None]:
    """Stack windows of ``w`` frames ``gap`` apart: frames (B, W, H, W_img) float in [0,1]; proxy (B, W−1, 6) and
    gt (B, W−1, 6) or None (the pair motions, composed over the gap); cell_target / cell_weight (B, W−1, M, N) of
    each pair's second frame, or None."""
    idx = [s + gap * np.arange(w) for _, s in windows]

    def stack(attr: str, pose: bool):
        arrs = [getattr(data[si], attr) for si, _ in windows]
        if any(a is None for a in arrs):
            return None
        rows = [_compose_pairs(a, i) if pose else a[i[1:] - 1] for a, i in zip(arrs, idx)]
        return torch.from_numpy(np.stack(rows))
    frames = np.stack([data[si].frames[i] for (si, _), i in zip(windows, idx)])
    return {"frames": torch.from_numpy(frames).float().div_(255.0), "proxy": stack("proxy6", True),
            "gt": stack("gt6", True), "cell_target": stack("cell_target", False),
            "cell_weight": stack("cell_weight", False)}


def mirror_batch(batch: dict, flip: torch.Tensor) -> dict:
    """The windows ``flip`` (B,) bool of a :func:`make_batch` batch mirrored left-right: frames and cell labels
    flipped along the image width, and the pair motions (``proxy``, ``gt``: t, so3 log in the camera frame) mirrored
    by S = diag(−1, 1, 1): t → S·t, ω → −S·ω (the rotation of the mirror image), i.e. t_x, ω_y and ω_z change sign."""
    if not bool(flip.any()):
        return batch
    sign = torch.tensor([-1.0, 1.0, 1.0, 1.0, -1.0, -1.0])
    out = dict(batch)
    for key, val in batch.items():
        if val is None:
            continue
        if key in ("proxy", "gt"):
            out[key] = torch.where(flip[:, None, None], val * sign.to(val.dtype), val)
        else:       # frames (B, W, H, W_img), cell_target / cell_weight (B, P, M, N): the last axis is the width
            out[key] = torch.where(flip.view(-1, *([1] * (val.dim() - 1))), val.flip(-1), val)
    return out


def photometric_augment(frames: torch.Tensor, cfg: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    """Per-frame brightness/contrast/gamma/noise on (B, W, H, W_img) in [0,1]; nothing geometric."""
    b, w = frames.shape[:2]
    u = lambda: torch.rand((b, w, 1, 1), generator=gen) * 2 - 1   # noqa: E731 — uniform in [-1, 1]
    gamma = torch.exp(u() * cfg.gamma)
    out = frames.clamp(1e-4, 1.0) ** gamma
    out = (out - 0.5) * (1 + u() * cfg.contrast) + 0.5 + u() * cfg.brightness
    out = out + torch.randn(out.shape, generator=gen) * cfg.noise_std
    return out.clamp_(0.0, 1.0)
