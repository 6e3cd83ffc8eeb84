"""Feature tracks for the smoother's landmarks: pyramidal Lucas–Kanade (KLT) from frame to frame.

Why not the detector's matches: a descriptor match puts a point where the detector fired in each frame, and an ORB
keypoint found on pyramid level L is quantised to ~1.2^L px. Measured on a replay render (``synth --replay``, 40
pairs, ORB, true correspondences from depth + pose): matched ORB keypoints are off their true position by 0.78 px
(median; 1.78 px at p90), KLT moving the same points by 0.055 px (0.12 px at p90). Landmark reprojection factors
with a 1 px sigma need the latter. So tracks start inside the keep mask, the learned one included, and are then
followed by KLT, as VINS-Mono, Kimera-VIO and OpenVINS do.

Per frame (:meth:`KltTracker.step`): live tracks are followed forward and back (a track whose point does not come
back within ``fb_max_px`` ends); the survivors must be RANSAC inliers of one fundamental matrix (``ransac_px``, on
undistorted points: moving objects and slips end there); tracks that leave the image end (and those that leave the
keep mask for ``mask_end_frames`` frames in a row, when that is > 0); then new tracks start at the strongest seeds,
no closer than ``min_distance_px`` to a live one and not where the lens stretches a pixel more than
``max_seed_stretch``, up to ``max_tracks``. The seeds (``seed_corners``) are the
detector's keypoints on the full image and Shi–Tomasi corners inside a keep mask (as VINS-Mono seeds its tracks):
inside half the image, the detector's proportional budget leaves fewer and weaker keypoints to start tracks at.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal, Optional, Union

import cv2
import numpy as np

from frontend.detectors import in_mask
from frontend.errors import FrontendError


def shi_tomasi_corners(img: np.ndarray, mask: Optional[np.ndarray], max_corners: int, min_distance_px: float,
                       block_px: int = 3) -> np.ndarray:
    """Up to ``max_corners`` Shi–Tomasi corners (K,2) float32 of ``img`` (uint8 H×W) inside ``mask`` (bool H×W,
    None = all), strongest first, at least ``min_distance_px`` apart (quality level 0.01; the structure tensor
    summed over ``block_px`` × ``block_px`` pixels)."""
    x0 = y0 = 0
    m = None
    if mask is not None:
        # Only the mask's bounding box, widened by the pixels a corner's score and its 3×3 non-maximum test reach
        # into (the block's half plus the 3×3 Sobel and the 3×3 dilation): OpenCV's scores, threshold (quality ×
        # the best score under the mask), ranking and spacing are then those of the whole image, at a fraction of
        # the cost (the minimum-eigenvalue map of the whole frame is most of it: ~12 ms at 752×480 here).
        m = np.asarray(mask, bool)
        rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        if len(rows) == 0:
            return np.zeros((0, 2), np.float32)
        pad = int(block_px) // 2 + 2
        y0, x0 = max(int(rows[0]) - pad, 0), max(int(cols[0]) - pad, 0)
        y1, x1 = min(int(rows[-1]) + pad + 1, m.shape[0]), min(int(cols[-1]) + pad + 1, m.shape[1])
        img, m = img[y0:y1, x0:x1], m[y0:y1, x0:x1].astype(np.uint8)
    c = cv2.goodFeaturesToTrack(img, int(max_corners), 0.01, float(min_distance_px), mask=m, blockSize=int(block_px))
    if c is None:
        return np.zeros((0, 2), np.float32)
    c = c.reshape(-1, 2)
    if x0 or y0:
        c += np.array([x0, y0], np.float32)
    return c


@dataclass(frozen=True)
class KltConfig:
    """Settings of :class:`KltTracker`."""

    max_tracks: int = 150            # tracks followed at once
    min_distance_px: float = 20.0    # a new track starts no closer than this to a live one
    window_px: int = 21              # KLT window side, pixels
    levels: int = 3                  # KLT pyramid levels above the image
    fb_max_px: float = 0.5           # forward–backward error above this ends a track
    ransac_px: float = 1.0           # fundamental-matrix RANSAC threshold (pixels at the focal length) …
    min_ransac: int = 12             # … applied when at least this many tracks survive (fewer: none ended by it)
    border_px: int = 8               # a point this close to the image border ends its track
    mask_end_frames: int = 0         # a track whose point lies outside the keep mask in this many frames in a row
                                     #   ends; 0: the mask only says where tracks start, a track lives while KLT
                                     #   and RANSAC keep it; 1: a track ends where it leaves the mask. Validation
                                     #   replays 200/201/202, ATE m: 0 → 0.095/0.093/0.084, 5 → 0.090/0.126/0.100,
                                     #   1 → 0.144 on 200 (the kept cells change from frame to frame)

    seed_corners: Union[Literal["masked", "always", "never"], bool] = "masked"
                                     # where new tracks start: "masked": at Shi–Tomasi corners inside a keep mask (as
                                     #   VINS-Mono's), at the detector's keypoints without one; "always" / "never":
                                     #   corners / keypoints in both cases (true / false read as always / never).
                                     #   Validation replays 200-204, ATE m: corners 0.086/0.088/0.066/0.086/0.089
                                     #   vs keypoints 0.095/0.093/0.084/0.114/0.106 with the learned mask;
                                     #   keypoints 0.116/0.091/0.074 vs corners 0.127/0.089/0.082 on the full image
                                     #   (200-202); on the top 20 % of the learned cells (session 34) keypoints
                                     #   0.083/0.066/0.066/0.089/0.077 vs corners 0.066/0.067/0.066/0.064/0.080

    corner_block_px: int = 3         # Shi–Tomasi seeds: the block (pixels a side) the structure tensor is summed
                                     #   over (OpenCV's default 3). 7 (about ORB's Harris ranking block) on the
                                     #   ten validation replays 200-209, learned mask (session 34): better on 8,
                                     #   median 0.0665 vs 0.0677 m, short of the 3 mm the rule asks: not kept
    max_seed_stretch: float = 2.0    # new tracks start only where the undistortion maps one pixel to at most this
                                     #   many pixels at the focal length (largest singular value of its Jacobian × f):
                                     #   the normalised-plane thresholds and the landmarks' 1 px sigma are then off by
                                     #   at most 2×. EuRoC's radtan cam0 reaches 1.96 in its corners (no effect); a
                                     #   fisheye's rim 6–10, where corner-seeded tracks were gated out (3 s fisheye
                                     #   test sequence, learned mask: 52 of 60 frames without a visual factor at no
                                     #   limit or 3, 25 at 2.5 or 2; ATE 0.20 / 0.11 / 0.07 m)

    def seeds_at_keypoints(self, masked: bool) -> bool:
        """Whether new tracks start at the detector's keypoints (else at Shi–Tomasi corners) on a frame with a
        keep mask (``masked``) or without one."""
        return not (self.seed_corners == "always" or (self.seed_corners == "masked" and masked))

    def __post_init__(self) -> None:
        if not (isinstance(self.corner_block_px, int) and self.corner_block_px >= 3 and self.corner_block_px % 2):
            raise FrontendError(f"KltConfig.corner_block_px must be an odd integer >= 3, got {self.corner_block_px!r}")
        if not self.max_seed_stretch >= 1.0:
            raise FrontendError(f"KltConfig.max_seed_stretch must be >= 1, got {self.max_seed_stretch}")
        if isinstance(self.seed_corners, bool):
            object.__setattr__(self, "seed_corners", "always" if self.seed_corners else "never")
        if self.seed_corners not in ("masked", "always", "never"):
            raise FrontendError(f"KltConfig.seed_corners must be masked, always or never, got {self.seed_corners!r}")
        if self.max_tracks < 1 or self.window_px < 3 or self.levels < 0 or self.mask_end_frames < 0:
            raise FrontendError("KltConfig: max_tracks >= 1, window_px >= 3, levels >= 0 and mask_end_frames >= 0 "
                                "are required")
        if not (self.fb_max_px > 0 and self.ransac_px > 0 and self.min_distance_px >= 0):
            raise FrontendError("KltConfig: fb_max_px and ransac_px must be > 0, min_distance_px >= 0")


class KltTracker:
    """Frame-to-frame KLT tracks (see the module docstring). ``undistort``: pixels (K,2) → normalised (K,2);
    ``focal_px`` turns ``ransac_px`` into normalised units."""

    def __init__(self, config: KltConfig, undistort: Callable[[np.ndarray], np.ndarray], focal_px: float):
        self.config = config
        self._undistort = undistort
        self._focal = float(focal_px)
        self._prev: Optional[np.ndarray] = None      # previous image, uint8 H×W
        self._ids = np.zeros(0, np.int64)            # live track ids
        self._pts = np.zeros((0, 2), np.float32)     # their points in the previous image, px
        self._out = np.zeros(0, np.int32)            # frames in a row each has been outside the keep mask
        self._next_id = 0
        self._criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)

    def step(self, image: np.ndarray, keypoints_px: np.ndarray, mask: Optional[np.ndarray] = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """Follow the live tracks into ``image`` (uint8 H×W) and start new ones at ``keypoints_px`` (K,2), strongest
        first, or at corners (``seed_corners``); ``mask``: bool H×W, where new tracks may start (None = all; the
        keypoints outside it are passed over). Returns (track ids (M,) int64, points (M,2) float64 px) of
        every track alive in this frame (new ones included)."""
        img = np.asarray(image)
        if img.ndim != 2 or img.dtype != np.uint8:
            raise FrontendError(f"KLT needs a uint8 H×W image, got {img.dtype} {img.shape}")
        h, w = img.shape
        if self._prev is not None and len(self._pts):
            ids, pts, out = self._follow(img)
        else:
            ids, pts, out = self._ids[:0], self._pts[:0], self._out[:0]
        if len(pts):
            keep = self._inside(pts, (h, w))
            n_end = self.config.mask_end_frames
            if mask is not None and n_end > 0:
                out = np.where(in_mask(pts, np.asarray(mask, bool)), 0, out + 1).astype(np.int32)
                keep &= out < n_end
            ids, pts, out = ids[keep], pts[keep], out[keep]
        seeds = np.asarray(keypoints_px, np.float32).reshape(-1, 2)
        if not self.config.seeds_at_keypoints(mask is not None) and len(ids) < self.config.max_tracks:
            seeds = shi_tomasi_corners(img, mask, 2 * self.config.max_tracks, self.config.min_distance_px,
                                       self.config.corner_block_px)
        ids, pts = self._seed(ids, pts, seeds, (h, w), mask)
        out = np.concatenate([out, np.zeros(len(ids) - len(out), np.int32)])    # new tracks start inside the mask
        self._prev, self._ids, self._pts, self._out = img, ids, pts, out
        return ids.copy(), pts.astype(np.float64)

    def stretch(self, pts_px: np.ndarray) -> np.ndarray:
        """(K,) how many pixels at the focal length one image pixel at ``pts_px`` (K,2) spans after undistortion: the
        largest singular value of the undistortion's Jacobian (half-pixel differences) × focal (NaN → inf)."""
        p = np.asarray(pts_px, np.float64).reshape(-1, 2)
        if len(p) == 0:
            return np.zeros(0)
        n = self._undistort(np.concatenate([p, p + [0.5, 0.0], p + [0.0, 0.5]]))
        n0, nx, ny = n[: len(p)], n[len(p): 2 * len(p)], n[2 * len(p):]
        J = np.stack([nx - n0, ny - n0], axis=2) * (2.0 * self._focal)      # (K,2,2)
        ok = np.all(np.isfinite(J), axis=(1, 2))
        s = np.full(len(p), np.inf)
        if ok.any():
            s[ok] = np.linalg.svd(J[ok], compute_uv=False)[:, 0]
        return s

    def _inside(self, pts: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
        """bool (K,): the point is at least ``border_px`` inside the image."""
        b = self.config.border_px
        return (pts[:, 0] >= b) & (pts[:, 0] < hw[1] - b) & (pts[:, 1] >= b) & (pts[:, 1] < hw[0] - b)

    def _follow(self, img: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cfg = self.config
        p0 = self._pts.reshape(-1, 1, 2)
        lk = dict(winSize=(cfg.window_px, cfg.window_px), maxLevel=cfg.levels, criteria=self._criteria)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(self._prev, img, p0, None, **lk)
        p0b, st0, _ = cv2.calcOpticalFlowPyrLK(img, self._prev, p1, None, **lk)
        p1, p0b = p1.reshape(-1, 2), p0b.reshape(-1, 2)
        ok = (st1.ravel() == 1) & (st0.ravel() == 1) & np.all(np.isfinite(p1), axis=1)
        ok &= np.linalg.norm(p0b - self._pts, axis=1) <= cfg.fb_max_px
        if ok.sum() >= cfg.min_ransac:
            n0 = self._undistort(self._pts[ok].astype(np.float64))
            n1 = self._undistort(p1[ok].astype(np.float64))
            try:
                _, inl = cv2.findFundamentalMat(n0, n1, cv2.FM_RANSAC, cfg.ransac_px / self._focal, 0.999)
            except cv2.error:                      # degenerate configuration: keep what the KLT check kept
                inl = None
            if inl is not None and len(inl) == ok.sum():
                idx = np.nonzero(ok)[0]
                ok[idx[inl.ravel() == 0]] = False
        return self._ids[ok], p1[ok], self._out[ok]

    def _seed(self, ids: np.ndarray, pts: np.ndarray, kp: np.ndarray, hw: tuple[int, int],
              mask: Optional[np.ndarray] = None):
        """New tracks at the seeds ``kp`` (K,2), strongest first: inside ``mask`` (keypoints found under a wider
        mask start tracks in this one only), inside the border, where the lens stretches little, spaced."""
        cfg = self.config
        room = cfg.max_tracks - len(ids)
        if room <= 0 or len(kp) == 0:
            return ids, pts
        h, w = hw
        if mask is not None:
            kp = kp[in_mask(kp, np.asarray(mask, bool))]
        kp = kp[self._inside(kp, hw)]
        kp = kp[self.stretch(kp) <= cfg.max_seed_stretch]
        occupied = np.zeros((h, w), np.uint8)
        r = max(int(round(cfg.min_distance_px)), 1)
        for xi, yi in np.rint(pts).astype(np.int64).tolist():     # rint = round(): halves to even
            cv2.circle(occupied, (xi, yi), r, 1, -1)
        new = []
        for (x, y), (xi, yi) in zip(kp, np.rint(kp).astype(np.int64).tolist()):
            if occupied[min(yi, h - 1), min(xi, w - 1)]:
                continue
            new.append((x, y))
            cv2.circle(occupied, (xi, yi), r, 1, -1)
            if len(new) >= room:
                break
        if not new:
            return ids, pts
        new_ids = self._next_id + np.arange(len(new), dtype=np.int64)
        self._next_id += len(new)
        return np.concatenate([ids, new_ids]), np.concatenate([pts, np.asarray(new, np.float32)])
