"""Search-space masks: which pixels the detectors may look at.

* :func:`block_mask` — attention scores on an M×N cell grid → keep the highest-scoring cells until
  ``keep_ratio`` of the image AREA is kept (cells may differ in size by a pixel when the grid does not
  divide the image: cell edges are ``round(linspace(0, H, M+1))`` × ``round(linspace(0, W, N+1))``).
  Ties are broken by cell index (row-major), so equal scores give the same mask every time.
* :func:`random_block_mask` — the same with seeded random scores (the control at the same keep ratio).
* :func:`select_cells_spread` — the top cells per block of the grid (each block its share of the area), so a
  selection covers the whole image (``RunConfig.track_spread_regions``; an option, not the default).
* :func:`oracle_mask` — everything except a slightly dilated ``dynamic_mask``.
* :func:`full_mask` — the whole image (mask ``none``).

Masks are ``bool`` H×W, True = keep. A mask that keeps nothing is an error (:class:`FrontendError`).
"""

from __future__ import annotations

import cv2
import numpy as np

from frontend.errors import FrontendError


def cell_edges(grid_mn: tuple[int, int], image_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Row edges (M+1,) and column edges (N+1,) in pixels of an M×N grid over an H×W image."""
    M, N = (int(v) for v in grid_mn)
    H, W = (int(v) for v in image_hw)
    if M < 1 or N < 1 or M > H or N > W:
        raise FrontendError(f"grid {M}x{N} does not fit an image of {H}x{W} pixels")
    ys = np.round(np.linspace(0, H, M + 1)).astype(np.int64)
    xs = np.round(np.linspace(0, W, N + 1)).astype(np.int64)
    return ys, xs


def keypoint_cells(kp_px: np.ndarray, grid_mn: tuple[int, int], image_hw: tuple[int, int]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Row and column (each (K,) int) of the M×N grid cell (:func:`cell_edges`) holding each keypoint (K,2 px x, y);
    points on or past the image border go to the nearest edge cell."""
    ys, xs = cell_edges(grid_mn, image_hw)
    kp = np.asarray(kp_px, np.float64).reshape(-1, 2)
    rows = np.clip(np.searchsorted(ys, kp[:, 1], side="right") - 1, 0, len(ys) - 2)
    cols = np.clip(np.searchsorted(xs, kp[:, 0], side="right") - 1, 0, len(xs) - 2)
    return rows, cols


def check_mask(mask: np.ndarray, image_hw: tuple[int, int] | None = None) -> np.ndarray:
    """Validate a keep-mask: bool-convertible H×W with at least one kept pixel; returns it as bool."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise FrontendError(f"mask must be a 2-D H×W array, got shape {m.shape}")
    if image_hw is not None and tuple(m.shape) != tuple(int(v) for v in image_hw):
        raise FrontendError(f"mask is {m.shape[1]}x{m.shape[0]}, image is {image_hw[1]}x{image_hw[0]}")
    m = np.ascontiguousarray(m.astype(bool, copy=False))
    if cv2.countNonZero(m.view(np.uint8)) == 0:
        raise FrontendError("mask keeps no pixel (empty or all-zero mask)")
    return m


def kept_ratio(mask: np.ndarray) -> float:
    """Kept area / full area (the DESIGN's ``search_space_ratio``)."""
    return float(np.count_nonzero(mask)) / float(np.asarray(mask).size)


def _check_keep_ratio(keep_ratio: float) -> float:
    r = float(keep_ratio)
    if not np.isfinite(r) or not 0.0 < r <= 1.0:
        raise FrontendError(f"keep_ratio must be in (0, 1], got {keep_ratio}")
    return r


def _check_scores(scores: np.ndarray) -> np.ndarray:
    """``scores`` as a float64 M×N grid; a FrontendError unless it is non-empty, finite and not all zero."""
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 2 or s.size == 0:
        raise FrontendError(f"attention scores must be a non-empty M×N grid, got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise FrontendError("attention scores contain NaN or infinity")
    if not np.any(s != 0):
        raise FrontendError("attention scores are all zero (no cell to prefer)")
    return s


def select_cells(scores: np.ndarray, keep_ratio: float, image_hw: tuple[int, int]) -> np.ndarray:
    """Bool (M,N): the top cells by score whose summed pixel area is closest to ``keep_ratio`` × H×W."""
    s = _check_scores(scores)
    r = _check_keep_ratio(keep_ratio)
    ys, xs = cell_edges(s.shape, image_hw)
    area = np.outer(np.diff(ys), np.diff(xs)).ravel().astype(np.float64)
    order = np.lexsort((np.arange(s.size), -s.ravel()))      # descending score, ties by index
    cum = np.cumsum(area[order])
    target = r * float(area.sum())
    n = int(np.searchsorted(cum, target))                    # first count reaching the target (0-based)
    n = min(n, s.size - 1)
    if n > 0 and abs(cum[n - 1] - target) <= abs(cum[n] - target):
        n -= 1
    keep = np.zeros(s.size, bool)
    keep[order[: n + 1]] = True
    return keep.reshape(s.shape)


def _top_by_area(s: np.ndarray, area: np.ndarray, idx: np.ndarray, target: float) -> np.ndarray:
    """The cells ``idx`` (flat) in descending score (ties by index), cut at the count whose summed area is closest
    to ``target`` (none when even one cell is further from it than none)."""
    if idx.size == 0 or target <= 0:
        return idx[:0]
    idx = idx[np.lexsort((idx, -s[idx]))]
    cum = np.concatenate([[0.0], np.cumsum(area[idx])])
    return idx[: int(np.argmin(np.abs(cum - target)))]


def select_cells_spread(scores: np.ndarray, keep_ratio: float, image_hw: tuple[int, int], regions: int,
                        allowed: np.ndarray | None = None) -> np.ndarray:
    """Bool (M,N): ``keep_ratio`` of the image area in top-scored cells, spread over the image: the grid is cut into
    ``regions`` × ``regions`` blocks of cells and each block takes its own share (``keep_ratio`` of its area) from
    its highest-scoring ``allowed`` cells; the area a block cannot fill (too few allowed cells) goes to the
    highest-scoring allowed cells left anywhere. ``allowed``: bool (M,N), None = every cell. ``regions`` 1 is
    :func:`select_cells` restricted to ``allowed``."""
    s = _check_scores(scores)
    r = _check_keep_ratio(keep_ratio)
    M, N = s.shape
    if not 1 <= int(regions) <= min(M, N):
        raise FrontendError(f"regions must be in [1, {min(M, N)}] for a {M}x{N} grid, got {regions}")
    ok = np.ones(s.size, bool) if allowed is None else np.asarray(allowed, bool).ravel()
    if ok.size != s.size:
        raise FrontendError(f"allowed cells {np.shape(allowed)} do not match the {M}x{N} grid")
    ys, xs = cell_edges(s.shape, image_hw)
    area = np.outer(np.diff(ys), np.diff(xs)).ravel().astype(np.float64)
    flat = s.ravel()
    rows = np.arange(s.size) // N
    cols = np.arange(s.size) % N
    rb = np.round(np.linspace(0, M, int(regions) + 1)).astype(int)
    cb = np.round(np.linspace(0, N, int(regions) + 1)).astype(int)
    keep = np.zeros(s.size, bool)
    for i in range(int(regions)):
        for j in range(int(regions)):
            block = (rows >= rb[i]) & (rows < rb[i + 1]) & (cols >= cb[j]) & (cols < cb[j + 1])
            keep[_top_by_area(flat, area, np.flatnonzero(block & ok), r * area[block].sum())] = True
    rest = r * area.sum() - area[keep].sum()
    keep[_top_by_area(flat, area, np.flatnonzero(ok & ~keep), rest)] = True
    if not keep.any():
        raise FrontendError("the spread selection keeps no cell (no allowed cell)")
    return keep.reshape(s.shape)


def cells_to_mask(cells: np.ndarray, image_hw: tuple[int, int]) -> np.ndarray:
    """Upsample a bool (M,N) cell selection to a bool H×W pixel mask (linspace cell edges)."""
    c = np.asarray(cells, dtype=bool)
    ys, xs = cell_edges(c.shape, image_hw)
    # two np.repeat passes (contiguous copies) instead of one 2-D fancy index: ~10× faster at 752×480
    return np.ascontiguousarray(np.repeat(np.repeat(c, np.diff(ys), axis=0), np.diff(xs), axis=1))


def block_mask(scores: np.ndarray, keep_ratio: float, image_hw: tuple[int, int]) -> np.ndarray:
    """Attention scores (M,N) → bool H×W mask keeping the top cells until ``keep_ratio`` of the area."""
    return check_mask(cells_to_mask(select_cells(scores, keep_ratio, image_hw), image_hw))


def random_scores(grid_mn: tuple[int, int], seed: int) -> np.ndarray:
    """(M,N) seeded random cell scores in (0, 1]: what :func:`random_cells` ranks."""
    rng = np.random.default_rng(int(seed))
    return rng.random(tuple(int(v) for v in grid_mn)) + 1e-12


def random_cells(grid_mn: tuple[int, int], keep_ratio: float, image_hw: tuple[int, int], seed: int) -> np.ndarray:
    """Bool (M,N): seeded random cells at the same keep ratio as :func:`select_cells`."""
    return select_cells(random_scores(grid_mn, seed), keep_ratio, image_hw)


def random_block_mask(grid_mn: tuple[int, int], keep_ratio: float, image_hw: tuple[int, int],
                      seed: int) -> np.ndarray:
    """Seeded random cells on the same grid and at the same keep ratio as :func:`block_mask`."""
    return check_mask(cells_to_mask(random_cells(grid_mn, keep_ratio, image_hw, seed), image_hw))


def oracle_mask(dynamic_mask: np.ndarray, dilate_px: int = 8) -> np.ndarray:
    """Keep everything except ``dynamic_mask`` (True = moving) dilated by ``dilate_px`` pixels."""
    dyn = np.asarray(dynamic_mask)
    if dyn.ndim != 2:
        raise FrontendError(f"dynamic_mask must be H×W, got shape {dyn.shape}")
    if dilate_px < 0:
        raise FrontendError(f"dilate_px must be >= 0, got {dilate_px}")
    dyn = dyn.astype(np.uint8)
    if dilate_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1, 2 * dilate_px + 1))
        dyn = cv2.dilate(dyn, k)
    return check_mask(dyn == 0)


def full_mask(image_hw: tuple[int, int]) -> np.ndarray:
    """The whole image (mask ``none``)."""
    H, W = (int(v) for v in image_hw)
    if H < 1 or W < 1:
        raise FrontendError(f"image size must be positive, got {W}x{H}")
    return np.ones((H, W), bool)
