"""The rerun viewer file of one run (``ldyno-vio run --viz`` → ``OUT/run.rrd``; open it with ``rerun OUT/run.rrd``).

It shows what the run computed (a :class:`~ldyno.pipeline.RunResult` with its per-frame
:class:`~ldyno.pipeline.FrameRecord` list); images are re-read from the sequence while writing. Nothing is
spawned and nothing goes over a network: the recording streams straight into the file. The rerun SDK is the
optional extra ``ldyno-vio[viz]`` and is imported only by :func:`write_rrd`; :func:`render_png` draws the
same content with matplotlib (the README screenshot, since rerun cannot render headless).

Entities (timelines ``frame``: index in the run, and ``time``: since the run's first frame):

================================  =============================================================================
``world/groundtruth``             static line strip: ground-truth body positions at the frame times (if any)
``world/estimate``                static line strip: the estimate, one point per frame, aligned to the ground
                                  truth as the run was scored (SE(3), or Sim(3) for scale-free VO)
``world/estimate/body``           per frame: the current body pose (transform + axes)
``camera/image``                  per frame: cam0 (JPEG)
``camera/attention``              per frame: segmentation image over cam0 — dropped area dark; with a learned
                                  mask, kept cells in ten jet colour bins of attention / frame max (every
                                  cell's class names its bin, dropped ones too)
``camera/keypoints/kept``         per frame: the keypoints the run used (green)
``camera/keypoints/dropped``      per frame: keypoints a full-image detection finds where the mask drops (red)
``series/inliers``                per frame pair: two-view inliers, previous frame → this one
``series/parallax_px``            per frame pair (vio): parallax to the keyframe
``series/visual_factor``          per frame pair (vio): 1 when the smoother took a visual factor, else 0
``series/backend_ms``             per frame pair: backend time
================================  =============================================================================

A value that a frame does not have (no two-view result, unknown parallax, no mask) is not logged.
"""

from __future__ import annotations

import functools
import logging
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import numpy as np

from ldyno.errors import InputError

if TYPE_CHECKING:
    from ldyno.data import Sequence
    from ldyno.pipeline import RunConfig, RunResult

log = logging.getLogger(__name__)

RRD_NAME = "run.rrd"
INSTALL_HINT = "pip install 'ldyno-vio[viz]'"
SERIES = ("inliers", "parallax_px", "visual_factor", "backend_ms")
ATTENTION_BINS = 10                   # colour bins of attention / frame max in the overlay
DROPPED_ID = 0                        # segmentation class of the dropped area without attention scores
KEPT_ID = 2 * ATTENTION_BINS + 1      # … and of the kept area without scores (transparent)
KEPT_RGB = (40, 220, 60)
DROPPED_RGB = (235, 40, 40)
JPEG_QUALITY = 85


def require_rerun():
    """The ``rerun`` module; InputError (one ``error:`` line, exit 2) naming the extra when it is missing."""
    try:
        import rerun
    except ImportError:
        raise InputError(f"--viz needs the rerun SDK, which is not installed: {INSTALL_HINT}") from None
    return rerun


# ------------------------------------------------------------------------------------ content

@dataclass(frozen=True)
class Trajectories:
    """The 3-D part: estimate (aligned as scored) and ground truth."""

    t_ns: np.ndarray                  # (F,) estimate timestamps
    est_xyz_m: np.ndarray             # (F,3) aligned estimate positions
    est_R: np.ndarray                 # (F,3,3) aligned estimate rotations (world ← body)
    gt_xyz_m: Optional[np.ndarray]    # (G,3) ground-truth positions, None without ground truth
    alignment: str                    # se3 | sim3 | none (none also without ground truth)


def trajectories(result: "RunResult") -> Trajectories:
    """The estimate aligned to the ground truth with the run's own scoring alignment (the APE's ``T_align``)."""
    from ldyno.evaluation.metrics import ate_from_arrays
    from ldyno.pipeline import with_alignment_fallback
    T = np.asarray(result.T_world_body, dtype=np.float64)
    gt_xyz = None
    T_align, alignment = np.eye(4), "none"
    if result.gt_t_ns is not None and len(result.gt_t_ns) >= 3:
        ape = with_alignment_fallback(lambda align: ate_from_arrays(result.gt_t_ns, result.gt_T_world_body,
                                                                    result.t_ns, T, align=align), result)
        T_align, alignment = ape.T_align, ape.alignment
        gt_xyz = np.asarray(result.gt_T_world_body)[:, :3, 3]
    elif result.gt_t_ns is not None and len(result.gt_t_ns):
        gt_xyz = np.asarray(result.gt_T_world_body)[:, :3, 3]
    sR, t = T_align[:3, :3], T_align[:3, 3]
    s = float(np.cbrt(np.linalg.det(sR)))
    xyz = T[:, :3, 3] @ sR.T + t
    R = np.einsum("ij,fjk->fik", sR / s, T[:, :3, :3])
    return Trajectories(np.asarray(result.t_ns, np.int64), xyz, R, gt_xyz, alignment)


def series(result: "RunResult") -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per frame pair figures: name → (frame indices j ≥ 1 in the run, values), only where known."""
    frames = result.frames or []
    out: dict[str, tuple[list[int], list[float]]] = {name: ([], []) for name in SERIES}
    for j, fr in enumerate(frames):
        if j == 0:
            continue
        vals = {"inliers": fr.inliers, "parallax_px": fr.parallax_px,
                "visual_factor": None if fr.visual_factor is None else float(fr.visual_factor),
                "backend_ms": fr.backend_ms}
        for name, v in vals.items():
            if v is not None:
                out[name][0].append(j)
                out[name][1].append(float(v))
    return {k: (np.asarray(js, np.int64), np.asarray(vs, np.float64)) for k, (js, vs) in out.items()}


@dataclass(frozen=True)
class FrameView:
    """The 2-D part of one frame."""

    image: np.ndarray                 # uint8 H×W
    keep: Optional[np.ndarray]        # bool H×W kept area (None: the full image, mask none)
    scores: Optional[np.ndarray]      # (M,N) attention (learned mask)
    kept_px: np.ndarray               # (K,2) keypoints the run used
    dropped_px: np.ndarray            # (D,2) keypoints of a full-image detection outside the kept area


class FrameViews:
    """:class:`FrameView` of frame ``j`` of a run: the mask rebuilt as the run built it (kept cells, or the
    oracle's dilated dynamic mask), the dropped keypoints from one full-image detection, the kept ones the run's
    (detected here, inside the mask, on a frame where the run's detector did not run)."""

    def __init__(self, seq: "Sequence", cfg: "RunConfig", result: "RunResult"):
        if not result.frames:
            raise ValueError("the run kept no per-frame records (run_sequence(..., record_frames=True))")
        self.seq, self.cfg, self.result = seq, cfg, result
        self.images = seq.require_images()
        self.hw = (seq.camera.height, seq.camera.width)

    def __len__(self) -> int:
        return len(self.result.frames)

    @functools.cached_property
    def detector(self):
        """The run's detector, built when a frame first needs it (the dropped keypoints, or the kept ones of a
        frame where the run's detector did not run)."""
        from frontend import detectors
        return detectors.create_detector(self.cfg.detector, self.cfg.detectors)

    def keep(self, j: int) -> Optional[np.ndarray]:
        from frontend import masking
        res, k = self.result, self.result.frames[j].index
        if res.keep_cells is not None:
            return masking.cells_to_mask(res.keep_cells[j], self.hw)
        if self.cfg.mask == "oracle":
            return masking.oracle_mask(self.images.load_dynamic_mask(k), self.cfg.oracle_dilate_px)
        return None

    def __getitem__(self, j: int) -> FrameView:
        from frontend.detectors import in_mask
        fr = self.result.frames[j]
        img = self.images.load(fr.index)
        keep = self.keep(j)
        dropped = np.zeros((0, 2), np.float32)
        if keep is not None:
            full = self.detector.detect(img, None).keypoints_px
            dropped = full[~in_mask(full, keep)]
        scores = self.result.scores[j] if self.result.scores is not None else None
        kept = fr.keypoints_px
        if kept is None:      # the run's detector skipped this frame (it measures every N-th pair): the same call
            kept = self.detector.detect(img, keep).keypoints_px
        return FrameView(img, keep, scores, np.asarray(kept, np.float32), dropped)


def attention_classes(view: FrameView) -> Optional[np.ndarray]:
    """uint8 H×W segmentation of the overlay (None without a mask): with scores, ``1 + bin + B·kept`` (bin of
    attention / frame max in B = ATTENTION_BINS bins); without, DROPPED_ID / KEPT_ID."""
    if view.keep is None:
        return None
    if view.scores is None:
        return np.where(view.keep, KEPT_ID, DROPPED_ID).astype(np.uint8)
    from frontend.masking import cells_to_mask
    s = np.asarray(view.scores, np.float64)
    top = float(s.max()) if s.size and s.max() > 0 else 1.0
    bins = np.clip((s / top * ATTENTION_BINS).astype(np.int64), 0, ATTENTION_BINS - 1)
    H, W = view.keep.shape
    per_px = np.zeros((H, W), np.uint8)
    for b in range(ATTENTION_BINS):                       # the bin map at pixel resolution, cell by cell
        per_px[cells_to_mask(bins == b, (H, W))] = b
    return (1 + per_px + ATTENTION_BINS * view.keep).astype(np.uint8)


def class_colors() -> dict[int, tuple[str, tuple[int, int, int, int]]]:
    """Segmentation class → (label, RGBA): kept cells in jet by attention bin, the dropped area dark (its labels
    still say the attention bin)."""
    from matplotlib import colormaps
    jet = colormaps["jet"]
    out = {DROPPED_ID: ("dropped", (0, 0, 0, 150)), KEPT_ID: ("kept", (0, 0, 0, 0))}
    for b in range(ATTENTION_BINS):
        r, g, bl, _ = (np.asarray(jet((b + 0.5) / ATTENTION_BINS)) * 255).astype(int)
        lo, hi = b / ATTENTION_BINS, (b + 1) / ATTENTION_BINS
        out[1 + b] = (f"dropped, attention {lo:.1f}-{hi:.1f}", (0, 0, 0, 150))
        out[1 + b + ATTENTION_BINS] = (f"kept, attention {lo:.1f}-{hi:.1f}", (int(r), int(g), int(bl), 90))
    return out


# ---------------------------------------------------------------------------------------- rrd

def _blueprint(rrb, has_frames: bool):
    views = [rrb.Spatial3DView(origin="world", name="trajectory (aligned estimate, ground truth)")]
    if has_frames:
        views.append(rrb.Vertical(
            rrb.Spatial2DView(origin="camera", name="cam0: kept (green) / dropped (red), attention"),
            rrb.Grid(*[rrb.TimeSeriesView(origin=f"series/{name}", name=name) for name in SERIES]),
            row_shares=[3, 2]))
    return rrb.Blueprint(rrb.Horizontal(*views, column_shares=[2, 3][: len(views)]), collapse_panels=True)


def write_rrd(path: str | Path, seq: "Sequence", cfg: "RunConfig", result: "RunResult",
              progress: bool = False) -> Path:
    """Write the recording of ``result`` to ``path`` (an ``.rrd`` file; its folder must exist)."""
    rr = require_rerun()
    import rerun.blueprint as rrb
    from tqdm import tqdm

    from ldyno.config import dump_yaml
    path = Path(path)
    traj = trajectories(result)
    figs = series(result)
    frames = result.frames or []
    rec_id = uuid.uuid5(uuid.NAMESPACE_URL, f"ldyno-vio/{seq.name}/{dump_yaml(cfg)}")
    rec = rr.RecordingStream("ldyno-vio", recording_id=rec_id)
    rec.set_log_time_enabled(False)    # the frame and time timelines are what matter; no wall clock
    with rec:
        rec.save(path, default_blueprint=_blueprint(rrb, bool(frames)))
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if traj.gt_xyz_m is not None:
            rec.log("world/groundtruth", rr.LineStrips3D([traj.gt_xyz_m], colors=[(90, 90, 90)], radii=[0.004],
                                                         labels=["ground truth"]), static=True)
        rec.log("world/estimate", rr.LineStrips3D([traj.est_xyz_m], colors=[(30, 110, 230)], radii=[0.006],
                                                  labels=[f"estimate ({traj.alignment}-aligned)"]), static=True)
        rec.log("world/estimate/body", rr.TransformAxes3D(0.1), static=True)
        if frames:
            rec.log("camera", rr.AnnotationContext([(i, label, rgba) for i, (label, rgba) in class_colors().items()]),
                    static=True)
            styles = {"inliers": (40, 160, 40), "parallax_px": (200, 120, 0), "visual_factor": (120, 60, 200),
                      "backend_ms": (200, 40, 40)}
            for name, rgb in styles.items():
                rec.log(f"series/{name}", rr.SeriesLines(colors=[rgb], names=[name]), static=True)
            series_at = {name: dict(zip(js.tolist(), vs.tolist())) for name, (js, vs) in figs.items()}
        t0 = int(traj.t_ns[0])
        pose_at = {int(t): i for i, t in enumerate(traj.t_ns)}
        views = FrameViews(seq, cfg, result) if frames else None
        times = [fr.t_ns for fr in frames] if frames else traj.t_ns.tolist()
        for j, t in enumerate(tqdm(times, desc="viewer", unit="frame", disable=not progress, leave=False)):
            rec.set_time("frame", sequence=j)
            rec.set_time("time", duration=(int(t) - t0) * 1e-9)
            i = pose_at.get(int(t))
            if i is not None:
                rec.log("world/estimate/body", rr.Transform3D(translation=traj.est_xyz_m[i], mat3x3=traj.est_R[i]))
            if views is None:
                continue
            v = views[j]
            rec.log("camera/image", rr.Image(v.image, color_model="L").compress(jpeg_quality=JPEG_QUALITY))
            classes = attention_classes(v)
            if classes is not None:
                rec.log("camera/attention", rr.SegmentationImage(classes, opacity=1.0, draw_order=1.0))
            rec.log("camera/keypoints/kept", rr.Points2D(v.kept_px, colors=[KEPT_RGB], radii=[2.0], draw_order=2.0))
            if v.keep is not None:
                rec.log("camera/keypoints/dropped", rr.Points2D(v.dropped_px, colors=[DROPPED_RGB], radii=[2.0],
                                                                draw_order=2.0))
            for name in SERIES:
                val = series_at[name].get(j)
                if val is not None:
                    rec.log(f"series/{name}", rr.Scalars(val))
    return path


# ------------------------------------------------------------------------------ static figure

def render_png(out_png: str | Path, seq: "Sequence", cfg: "RunConfig", result: "RunResult", frame: int,
               dpi: int = 80) -> Path:
    """The viewer's content drawn with matplotlib: the 3-D trajectories, frame ``frame`` with its kept / dropped
    keypoints and the attention overlay, and the inliers and parallax / visual-factor series up to that frame."""
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    from ldyno.evaluation.plots import _figure, _save
    traj = trajectories(result)
    figs = series(result)
    views = FrameViews(seq, cfg, result)
    v = views[frame]
    fig = _figure(13.0, 6.4)
    gs = fig.add_gridspec(2, 3, width_ratios=[1.15, 1, 1], height_ratios=[1.5, 1])

    ax = fig.add_subplot(gs[:, 0], projection="3d")
    if traj.gt_xyz_m is not None:
        ax.plot(*traj.gt_xyz_m.T, color="0.35", lw=1.2, label="ground truth")
    ax.plot(*traj.est_xyz_m.T, color="tab:blue", lw=1.5, label=f"estimate ({traj.alignment}-aligned)")
    ax.scatter(*traj.est_xyz_m[frame], color="tab:blue", s=30, depthshade=False)
    for axis, color in zip(traj.est_R[frame].T, ("r", "g", "b")):
        ax.quiver(*traj.est_xyz_m[frame], *axis, length=0.15, color=color)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    extent = np.ptp(np.vstack([traj.est_xyz_m] + ([traj.gt_xyz_m] if traj.gt_xyz_m is not None else [])), axis=0)
    ax.set_box_aspect(np.maximum(extent, 0.3 * extent.max() + 1e-6))   # metric, but a flat path stays visible
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("world/", fontsize=9)

    ax = fig.add_subplot(gs[0, 1:])
    rgb = np.repeat(v.image[:, :, None], 3, axis=2).astype(np.float64)
    classes = attention_classes(v)
    if classes is not None:
        lut = np.zeros((256, 4))
        for i, (_, rgba) in class_colors().items():
            lut[i] = rgba
        over = lut[classes]
        a = over[:, :, 3:] / 255.0
        rgb = rgb * (1 - a) + over[:, :, :3] * a
    ax.imshow(rgb.astype(np.uint8))
    ax.scatter(*v.dropped_px.T, s=5, color=np.asarray(DROPPED_RGB) / 255)
    ax.scatter(*v.kept_px.T, s=5, color=np.asarray(KEPT_RGB) / 255)
    ax.set_axis_off()
    ax.legend(handles=[Line2D([], [], ls="", marker="o", color=np.asarray(c) / 255, label=f"{n} ({len(p)})")
                       for n, c, p in (("kept", KEPT_RGB, v.kept_px), ("dropped", DROPPED_RGB, v.dropped_px))],
              loc="lower right", fontsize=8, framealpha=0.8)
    ax.set_title(f"camera/ — frame {frame}: {cfg.mask} mask (dark: dropped; colour: attention, jet)", fontsize=9)

    def plot_series(ax, name, label, **kw):
        js, vs = figs[name]
        ax.plot(js, vs, **kw, label=label)
        ax.axvline(frame, color="0.5", lw=0.8, ls="--")
        ax.set_xlabel("frame")
        ax.grid(alpha=0.3)

    ax = fig.add_subplot(gs[1, 1])
    plot_series(ax, "inliers", "inliers", color="tab:green")
    ax.set_ylabel("two-view inliers")
    ax.set_title("series/inliers", fontsize=9)
    ax = fig.add_subplot(gs[1, 2])
    plot_series(ax, "parallax_px", "parallax to keyframe (px)", color="tab:orange")
    js, vs = figs["visual_factor"]
    if len(js):
        no = js[vs == 0]
        ax.scatter(no, np.zeros(len(no)), marker="x", color="tab:purple", s=18, label="no visual factor")
    ax.set_ylabel("px")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("series/parallax_px, series/visual_factor", fontsize=9)
    return _save(fig, out_png, dpi)
