"""Figures: APE plots, trajectory overlays, training curves, attention heat-map overlays (PNG, video).

Every function draws on its own ``matplotlib.figure.Figure`` with an Agg canvas (no pyplot, no global
backend switch, nothing at import time) and writes its file atomically. Trajectory arguments are
:class:`~ldyno.evaluation.trajectories.Trajectory` or evo paths/trajectories.
"""

from __future__ import annotations

import csv
import io
import os
import tempfile
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from ldyno.errors import InputError
from ldyno.outdir import _umask, atomic_write_bytes

PLANES = ("xy", "xz", "yz", "auto")
_AXIS = {"x": 0, "y": 1, "z": 2}


# ------------------------------------------------------------------------------------ helpers

def _figure(width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, out_png: str | Path, dpi: int = 110) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    out_png = Path(out_png)
    atomic_write_bytes(out_png, buf.getvalue())
    return out_png


def _positions(traj) -> np.ndarray:
    return np.asarray(traj.positions_xyz, dtype=np.float64)


def _times_s(traj, n: int) -> tuple[np.ndarray, str]:
    """Seconds since the first pose (timed trajectories) or the pose index, and the axis label."""
    t_ns = getattr(traj, "t_ns", None)
    if t_ns is None and getattr(traj, "timestamps", None) is not None:
        stamps = np.asarray(traj.timestamps, dtype=np.float64)
        return stamps - stamps[0], "time (s)"
    if t_ns is None:
        return np.arange(n, dtype=np.float64), "pose index"
    t = np.asarray(t_ns, dtype=np.int64)
    return (t - t[0]).astype(np.float64) * 1e-9, "time (s)"


def choose_plane(plane: str, ref_xyz: np.ndarray) -> tuple[int, int, str]:
    """Axis indices and name of the view plane; ``auto`` takes the two axes of largest extent."""
    if plane not in PLANES:
        raise InputError(f"unknown plot plane '{plane}' (one of {', '.join(PLANES)})")
    if plane == "auto":
        ext = np.ptp(ref_xyz, axis=0)
        a, b = sorted(np.argsort(ext)[-2:])
        plane = "xyz"[a] + "xyz"[b]
    return _AXIS[plane[0]], _AXIS[plane[1]], plane


def _colored_path(ax, xy: np.ndarray, values: np.ndarray, vmin: float, vmax: float, cmap: str = "jet"):
    from matplotlib.collections import LineCollection
    segs = np.stack([xy[:-1], xy[1:]], axis=1)
    lc = LineCollection(segs, cmap=cmap, linewidths=2.0)
    lc.set_array(0.5 * (values[:-1] + values[1:]) if len(values) > 1 else values)
    lc.set_clim(vmin, vmax)
    ax.add_collection(lc)
    ax.autoscale_view()
    return lc


# ---------------------------------------------------------------------------------------- ATE

def plot_ate(out_png: str | Path, traj_ref, traj_est_aligned, ape_errors: np.ndarray, title: str = "",
             plane: str = "xy", dpi: int = 110) -> Path:
    """One PNG: the aligned estimate coloured by APE over the reference (left), APE over time (right)."""
    ref_xyz, est_xyz = _positions(traj_ref), _positions(traj_est_aligned)
    err = np.asarray(ape_errors, dtype=np.float64)
    if len(est_xyz) != len(err):
        raise ValueError(f"plot_ate: {len(est_xyz)} poses but {len(err)} errors")
    i, j, name = choose_plane(plane, ref_xyz)
    fig = _figure(11.0, 4.6)
    ax0, ax1 = fig.subplots(1, 2, width_ratios=[1.1, 1.0])
    ax0.plot(ref_xyz[:, i], ref_xyz[:, j], "--", color="0.45", lw=1.2, label="ground truth")
    lc = _colored_path(ax0, est_xyz[:, [i, j]], err, float(err.min()), float(err.max()))
    ax0.plot(*est_xyz[0, [i, j]], "o", color="k", ms=5, label="start")
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.set_xlabel(f"{name[0]} (m)")
    ax0.set_ylabel(f"{name[1]} (m)")
    ax0.legend(loc="best", fontsize=8)
    fig.colorbar(lc, ax=ax0, label="APE (m)")
    t, tlabel = _times_s(traj_est_aligned, len(err))
    ax1.plot(t, err, color="tab:blue", lw=1.2, label="APE")
    rmse, mean, median = np.sqrt(np.mean(err ** 2)), np.mean(err), np.median(err)
    for val, style, lab in ((rmse, "-", "rmse"), (mean, "--", "mean"), (median, ":", "median")):
        ax1.axhline(val, color="tab:red", ls=style, lw=1.0, label=f"{lab} {val:.3f} m")
    _style_ape_axis(ax1, tlabel)
    fig.suptitle(title or "APE (translation)")
    return _save(fig, out_png, dpi)


def _style_ape_axis(ax, time_label: str) -> None:
    """Labels, grid and legend of an APE-over-time panel."""
    ax.set_xlabel(time_label)
    ax.set_ylabel("APE (m)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def plot_ate_result(out_png: str | Path, result, title: str = "", plane: str = "xy") -> Path:
    """:func:`plot_ate` from an :class:`~ldyno.evaluation.metrics.ApeResult`."""
    suffix = f"APE {result.alignment}: rmse {result['rmse']:.3f} m, max {result['max']:.3f} m, n={result.n}"
    return plot_ate(out_png, result.ref, result.est_aligned, result.errors_m,
                    f"{title} — {suffix}" if title else suffix, plane=plane)


def plot_overlay(runs: Sequence[tuple[str, object]], out_png: str | Path, title: str = "",
                 plane: str = "xy", dpi: int = 110) -> Path:
    """Several runs in one PNG: aligned estimates over the ground truth (left), APE over time (right).

    ``runs``: ``(label, ApeResult)`` pairs; the first run's reference is drawn as ground truth (and any
    other run's reference when it is a different trajectory).
    """
    if not runs:
        raise ValueError("plot_overlay: no runs")
    i, j, name = choose_plane(plane, _positions(runs[0][1].ref))
    fig = _figure(11.0, 4.6)
    ax0, ax1 = fig.subplots(1, 2, width_ratios=[1.1, 1.0])
    drawn: list[np.ndarray] = []
    colors = [f"C{k % 10}" for k in range(len(runs))]
    for (label, res), color in zip(runs, colors):
        ref_xyz = _positions(res.ref)
        if not any(r.shape == ref_xyz.shape and np.allclose(r, ref_xyz) for r in drawn):
            ax0.plot(ref_xyz[:, i], ref_xyz[:, j], "--", color="0.35", lw=1.2,
                     label="ground truth" if not drawn else None)
            drawn.append(ref_xyz)
        est_xyz = _positions(res.est_aligned)
        ax0.plot(est_xyz[:, i], est_xyz[:, j], color=color, lw=1.3, label=label)
        t, tlabel = _times_s(res.est_aligned, res.n)
        ax1.plot(t, res.errors_m, color=color, lw=1.2, label=f"{label}: rmse {res['rmse']:.3f} m")
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.set_xlabel(f"{name[0]} (m)")
    ax0.set_ylabel(f"{name[1]} (m)")
    ax0.legend(loc="best", fontsize=8)
    _style_ape_axis(ax1, tlabel)
    fig.suptitle(title or "trajectories (aligned) and APE")
    return _save(fig, out_png, dpi)


# ----------------------------------------------------------------------------- training curves

def read_numeric_csv(path: str | Path) -> dict[str, np.ndarray]:
    """A CSV with a header row → ``{column: float array}`` of the columns whose every value is a number."""
    path = Path(path)
    if not path.is_file():
        raise InputError("does not exist", path)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if len(rows) < 2:
        raise InputError("needs a header row and at least one data row", path)
    header = [h.strip() for h in rows[0]]
    out: dict[str, np.ndarray] = {}
    for c, name in enumerate(header):
        vals = []
        for r in rows[1:]:
            try:
                vals.append(float(r[c]) if c < len(r) and r[c].strip() else np.nan)
            except ValueError:
                break
        else:
            if not np.all(np.isnan(vals)):
                out[name] = np.array(vals)
    if not out:
        raise InputError("no numeric columns", path)
    return out


# Panels of a training log, in order: (title, test on the lower-case column name, log scale allowed)
_CURVE_PANELS = (
    ("losses", lambda k: "loss" in k, True),
    ("translation error (m)", lambda k: k.endswith("_m"), True),
    ("rotation error (deg)", lambda k: k.endswith("_deg"), True),
    ("validation mask metric", lambda k: k.startswith("val_"), False),
    ("other", lambda k: True, True),
)
_LOG_SPAN = 20.0         # ... and when its values span more than this factor (a narrow range reads better linear)
_BEST_FLAG = "best"      # train_log.csv: 1 on the epochs that wrote RUN/best.pt (marked on every panel, not plotted)


def plot_training_curves(train_log_csv: str | Path, out_png: str | Path, title: str = "", dpi: int = 110) -> Path:
    """Training log → PNG, one panel per kind of column against ``epoch`` (or ``step``/row): ``*loss*``,
    translation errors ``*_m``, rotation errors ``*_deg``, the validation mask metric ``val_*`` (recalls, ratios,
    informedness) and any other numeric column (lr, seconds); log scale where a panel is all positive and spans
    more than 20×, so one column does not flatten the others of its panel. A ``best`` flag column is drawn as
    dotted lines at the epochs that improved the selection (the last one solid). All-NaN columns are left out. Up
    to three panels side by side, more in two rows."""
    cols = read_numeric_csv(train_log_csv)
    xname = next((c for c in ("epoch", "step", "iteration") if c in cols), None)
    x = cols.pop(xname) if xname else np.arange(len(next(iter(cols.values()))), dtype=float)
    best = cols.pop(_BEST_FLAG, None)
    if not cols:
        raise InputError(f"no numeric columns besides '{xname}'", train_log_csv)
    panels, left = [], dict(cols)
    for name, take, log_ok in _CURVE_PANELS:
        group = {k: v for k, v in left.items() if take(k.lower()) and np.isfinite(v).any()}
        left = {k: v for k, v in left.items() if k not in group}
        if group:
            panels.append((name, group, log_ok))
    if not panels:
        raise InputError("no column has a finite value", train_log_csv)
    n_cols = len(panels) if len(panels) <= 3 else -(-len(panels) // 2)
    n_rows = -(-len(panels) // n_cols)
    fig = _figure(5.5 * n_cols, 4.0 * n_rows)
    axes = np.atleast_1d(fig.subplots(n_rows, n_cols)).ravel()
    best_x = x[np.nan_to_num(best) > 0] if best is not None else np.zeros(0)
    for ax, (name, panel, log_ok) in zip(axes, panels):
        for k, v in panel.items():
            ok = np.isfinite(v)
            ax.plot(x[ok], v[ok], marker="o" if ok.sum() < 30 else None, ms=3, lw=1.3, label=k)
        finite = np.concatenate([v[np.isfinite(v)] for v in panel.values()])
        if log_ok and np.all(finite > 0) and finite.max() > _LOG_SPAN * finite.min():
            ax.set_yscale("log")
        for i, bx in enumerate(best_x):
            ax.axvline(bx, color="0.4", lw=0.8, ls="-" if i == len(best_x) - 1 else ":")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(xname or "row")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(title or f"training curves ({Path(train_log_csv).name})")
    return _save(fig, out_png, dpi)


# ---------------------------------------------------------------------------- attention overlays

def block_keep_to_pixels(keep_cells: np.ndarray, image_hw: tuple[int, int]) -> np.ndarray:
    """(M,N) bool kept cells → bool H×W (cell (m,n) covers rows m·H/M…(m+1)·H/M, same for columns)."""
    keep_cells = np.asarray(keep_cells, dtype=bool)
    M, N = keep_cells.shape
    H, W = image_hw
    rows = np.minimum((np.arange(H) * M) // H, M - 1)
    cols = np.minimum((np.arange(W) * N) // W, N - 1)
    return keep_cells[rows[:, None], cols[None, :]]


def overlay_attention(frame: np.ndarray, scores: np.ndarray, keep: Optional[np.ndarray] = None,
                      alpha: float = 0.45) -> np.ndarray:
    """uint8 RGB H×W×3: ``frame`` (uint8 gray) under a jet heat map of ``scores`` (M,N, scaled by their
    maximum, one colour per cell); where ``keep`` (bool H×W) is given, the dropped area is dimmed and the
    kept area outlined in white."""
    import cv2
    frame = np.asarray(frame)
    if frame.ndim != 2 or frame.dtype != np.uint8:
        raise ValueError(f"overlay_attention: expected uint8 H×W frame, got {frame.dtype} {frame.shape}")
    H, W = frame.shape
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 2:
        raise ValueError(f"overlay_attention: expected (M,N) scores, got {s.shape}")
    top = float(np.max(s)) if s.size and np.max(s) > 0 else 1.0
    heat8 = np.clip(np.round(255 * s / top), 0, 255).astype(np.uint8)
    heat8 = cv2.resize(heat8, (W, H), interpolation=cv2.INTER_NEAREST)
    heat = cv2.cvtColor(cv2.applyColorMap(heat8, cv2.COLORMAP_JET), cv2.COLOR_BGR2RGB)
    gray = cv2.cvtColor(frame, cv2.COLOR_GRAY2RGB)
    out = cv2.addWeighted(gray, 1.0 - alpha, heat, alpha, 0.0)
    if keep is not None:
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != (H, W):
            raise ValueError(f"overlay_attention: keep mask {keep.shape} vs frame {(H, W)}")
        out[~keep] = (out[~keep] * 0.45).astype(np.uint8)          # dropped blocks dimmed
        contours, _ = cv2.findContours(keep.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, (255, 255, 255), max(1, round(min(H, W) / 160)))
    return out


def _check_lists(frames, score_grids, keep_masks) -> list:
    if len(frames) == 0 or len(frames) != len(score_grids):
        raise ValueError(f"need as many score grids as frames (≥ 1), got {len(frames)} and {len(score_grids)}")
    keeps = list(keep_masks) if keep_masks is not None else [None] * len(frames)
    if len(keeps) != len(frames):
        raise ValueError(f"{len(keeps)} keep masks for {len(frames)} frames")
    return keeps


def plot_attention_grid(frames: Sequence[np.ndarray], score_grids: Sequence[np.ndarray],
                        keep_masks: Optional[Sequence[Optional[np.ndarray]]], out_png: str | Path,
                        titles: Optional[Sequence[str]] = None, ncols: int = 4, title: str = "",
                        dpi: int = 100) -> Path:
    """A PNG grid of frames with their attention heat map; kept blocks outlined where masks are given."""
    from matplotlib import cm, colors
    keeps = _check_lists(frames, score_grids, keep_masks)
    n = len(frames)
    ncols = max(1, min(ncols, n))
    nrows = (n + ncols - 1) // ncols
    H, W = np.asarray(frames[0]).shape
    cell_w = 3.2
    fig = _figure(cell_w * ncols + 0.8, cell_w * H / W * nrows + 0.6)
    axes = np.atleast_1d(fig.subplots(nrows, ncols)).reshape(-1)
    for k, ax in enumerate(axes):
        ax.axis("off")
        if k < n:
            ax.imshow(overlay_attention(frames[k], score_grids[k], keeps[k]))
            if titles is not None:
                ax.set_title(titles[k], fontsize=8)
    fig.colorbar(cm.ScalarMappable(norm=colors.Normalize(0, 1), cmap="jet"), ax=list(axes),
                 label="attention / frame max", shrink=0.8)
    fig.suptitle(title or "attention (outlined: kept blocks; dimmed: dropped)")
    return _save(fig, out_png, dpi)


def write_attention_video(frames: Sequence[np.ndarray], score_grids: Sequence[np.ndarray],
                          keep_masks: Optional[Sequence[Optional[np.ndarray]]], out_path: str | Path,
                          fps: float = 10.0) -> Path:
    """The overlays as a video (``.mp4`` → mp4v, ``.avi`` → MJPG), written to a temporary name first."""
    import cv2
    out_path = Path(out_path)
    fourcc = {".mp4": "mp4v", ".avi": "MJPG"}.get(out_path.suffix.lower())
    if fourcc is None:
        raise InputError("video must end in .mp4 or .avi", out_path)
    keeps = _check_lists(frames, score_grids, keep_masks)
    H, W = np.asarray(frames[0]).shape
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out_path.stem}.tmp-", suffix=out_path.suffix, dir=out_path.parent)
    os.close(fd)
    try:
        writer = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*fourcc), float(fps), (W, H))
        if not writer.isOpened():
            raise InputError(f"OpenCV cannot write {out_path.suffix} video here", out_path)
        for f, s, k in zip(frames, score_grids, keeps):
            writer.write(cv2.cvtColor(overlay_attention(f, s, k), cv2.COLOR_RGB2BGR))
        writer.release()
        os.chmod(tmp, 0o666 & ~_umask())                        # mkstemp gives 0600
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out_path
