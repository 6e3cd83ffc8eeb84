"""Result folders (what ``ldyno-vio run`` writes) and ``ldyno-vio plot`` over several of them.

Result-folder contract — one folder per run; the pipeline writes it, ``plot``/``compare``/``bench`` read it:

==========================  ==========================================================================
``trajectory.tum``          required. The estimate: ``T_world_body`` of the body (IMU) frame, TUM format
                            (``t_s tx ty tz qx qy qz qw``, exact nanoseconds as ``<s>.<9 digits>``), written
                            with :func:`ldyno.evaluation.trajectories.write_tum`.
``trajectory.csv``          the same estimate in EuRoC ground-truth CSV (``#timestamp [ns],p_RS_R_x [m],…,
                            q_RS_z []``, the same digits), for tools that read EuRoC files (evo's
                            ``read_euroc_csv_trajectory``); written by :func:`score_run`, read by no one here.
``groundtruth.tum``         the ground truth the run was scored against, same format, same frame (absent
                            when the sequence has none: then no APE figures for that run).
``metrics.json``            one record with every key of :data:`ldyno.evaluation.records.METRICS_KEYS`;
                            ``alignment`` (``se3``/``sim3``/``none``) is reused to recompute the APE for the
                            plots (``se3`` when the file or the key is missing).
``config.yaml``             the merged run configuration. The sequence is located by its ``dataset`` and
                            ``path`` keys, at the top level or inside one top-level section
                            (e.g. ``data: {dataset: euroc, path: /seq}``); needed only for attention overlays.
``attention/scores.npz``    optional: ``t_ns`` (F,) int64 frame timestamps (cam0 ``t_ns`` of the sequence),
                            ``scores`` (F,M,N) float attention per cell, and optionally ``keep`` (F,M,N)
                            bool, the cells the mask kept (outlined in the overlays).
``train_log.csv``           optional (training runs): header row, numeric columns such as ``epoch,
                            train_loss, val_loss, …``; ``epoch`` (or ``step``) is the x-axis.
``ate.png``                 written by the pipeline with :func:`ldyno.evaluation.plots.plot_ate_result`.
==========================  ==========================================================================

The pipeline can write ``trajectory.tum``, ``groundtruth.tum`` and ``ate.png`` and get the trajectory
keys of its record with :func:`score_run`.

``plot`` writes into ``--out`` (default ``RESULT_DIR/plots`` for a single folder): ``overlay.png`` (all
runs with ground truth, aligned, and their APE over time), per run ``<label>/ate.png``,
``<label>/training_curves.png`` (when ``train_log.csv`` exists), ``<label>/attention_grid.png`` (+
``attention.mp4`` with ``--video``) when scores exist and the sequence opens, and ``plots.json`` (per-run
APE statistics as recomputed, the files written, and warnings).
"""

from __future__ import annotations

import json
import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from tqdm import tqdm

from ldyno.errors import InputError, LdynoError

log = logging.getLogger(__name__)

TRAJECTORY = "trajectory.tum"
TRAJECTORY_CSV = "trajectory.csv"
GROUNDTRUTH = "groundtruth.tum"
METRICS = "metrics.json"
CONFIG = "config.yaml"
SCORES = Path("attention") / "scores.npz"
TRAIN_LOG = "train_log.csv"


@dataclass
class RunFolder:
    """What :func:`load_result` found in one result folder."""

    path: Path
    label: str
    estimate: object                        # Trajectory
    groundtruth: Optional[object] = None    # Trajectory
    metrics: Optional[dict] = None
    ape: Optional[object] = None            # ApeResult
    train_log: Optional[Path] = None
    attention: Optional[dict] = None        # {"t_ns", "scores", "keep"?}
    frames: Optional[list] = None           # uint8 frames matching attention["t_ns"] (None: not opened)
    warnings: list = field(default_factory=list)

    def warn(self, message: str) -> None:
        log.warning("%s: %s", self.path, message)
        self.warnings.append(message)


def find_sequence_in_config(config: dict) -> tuple[str, str] | None:
    """``(dataset, path)`` from a run config (top level, or one top-level section), or None."""
    for section in [config, *[v for v in config.values() if isinstance(v, dict)]]:
        ds, p = section.get("dataset"), section.get("path")
        if isinstance(ds, str) and isinstance(p, (str, list)) and p:
            return ds, p[0] if isinstance(p, list) else p
    return None


def _load_scores(path: Path) -> dict:
    try:
        with np.load(path) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:  # noqa: BLE001 — any unreadable npz is bad input
        raise InputError(f"cannot read: {exc}", path) from None
    if "t_ns" not in data or "scores" not in data:
        raise InputError(f"needs arrays t_ns and scores, has {sorted(data)}", path)
    t, s = np.asarray(data["t_ns"]), np.asarray(data["scores"])
    if s.ndim != 3 or t.shape != (len(s),) or len(s) == 0:
        raise InputError(f"scores must be (F,M,N) with t_ns (F,), got {s.shape} and {t.shape}", path)
    out = {"t_ns": t.astype(np.int64), "scores": s.astype(np.float64)}
    if "keep" in data:
        if data["keep"].shape != s.shape:
            raise InputError(f"keep {data['keep'].shape} must match scores {s.shape}", path)
        out["keep"] = data["keep"].astype(bool)
    return out


def _load_frames(run: RunFolder, t_ns: np.ndarray) -> Optional[list]:
    """Frames of the run's sequence at ``t_ns`` (nearest within 1 ms), or None with a warning."""
    import yaml
    cfg_path = run.path / CONFIG
    if not cfg_path.is_file():
        run.warn(f"no {CONFIG}; attention overlays skipped")
        return None
    try:
        cfg = yaml.safe_load(cfg_path.read_text()) or {}
    except yaml.YAMLError:
        run.warn(f"{CONFIG} is not valid YAML; attention overlays skipped")
        return None
    found = find_sequence_in_config(cfg) if isinstance(cfg, dict) else None
    if found is None:
        run.warn(f"{CONFIG} names no dataset/path; attention overlays skipped")
        return None
    from ldyno.config import merge
    from ldyno.data import open_sequence
    from ldyno.data.rosbag import BagConfig
    bag = cfg.get("rosbag") if found[0] == "rosbag" else None   # the Kalibr files and topics of a bag run
    try:
        seq = open_sequence(*found, merge(BagConfig(), bag, source=str(cfg_path)) if isinstance(bag, dict) else None)
        images = seq.require_images()
        frames = []
        for t in t_ns:
            k = int(np.argmin(np.abs(images.t_ns - t)))
            if abs(int(images.t_ns[k]) - int(t)) > 1_000_000:
                raise InputError(f"no frame at t_ns {int(t)}", found[1])
            frames.append(images.load(k))
    except LdynoError as exc:
        run.warn(f"cannot open the sequence ({exc}); attention overlays skipped")
        return None
    return frames


def load_result(path: str | Path, label: str | None = None, max_frames: int = 8, video: bool = False) -> RunFolder:
    """Read one result folder; APE is recomputed when ``groundtruth.tum`` is present."""
    from ldyno.evaluation.metrics import ape
    from ldyno.evaluation.trajectories import read_tum
    path = Path(path)
    if not path.is_dir():
        raise InputError("result folder does not exist", path)
    if not (path / TRAJECTORY).is_file():
        raise InputError(f"not a result folder: no {TRAJECTORY}", path)
    run = RunFolder(path=path, label=label or path.name, estimate=read_tum(path / TRAJECTORY))
    if (path / METRICS).is_file():
        try:
            run.metrics = json.loads((path / METRICS).read_text())
        except json.JSONDecodeError as exc:
            raise InputError(f"malformed JSON: {exc}", path / METRICS) from None
    align = (run.metrics or {}).get("alignment") or "se3"
    if (path / GROUNDTRUTH).is_file():
        run.groundtruth = read_tum(path / GROUNDTRUTH)
        run.ape = ape(run.groundtruth, run.estimate, align=align)
    else:
        run.warn(f"no {GROUNDTRUTH}; no APE plots for this run")
    if (path / TRAIN_LOG).is_file():
        run.train_log = path / TRAIN_LOG
    if (path / SCORES).is_file():
        att = _load_scores(path / SCORES)
        F = len(att["t_ns"])
        pick = np.arange(F) if video else np.unique(np.linspace(0, F - 1, min(max_frames, F)).round().astype(int))
        frames = _load_frames(run, att["t_ns"][pick])
        if frames is not None:
            run.attention = {k: v[pick] for k, v in att.items()}
            run.frames = frames
    return run


def trajectory_metrics(ape_result=None, rpe_result=None) -> dict:
    """The trajectory keys of a metrics record: ``alignment, ate_rmse_m, ate_mean_m, ate_max_m`` from an
    :class:`~ldyno.evaluation.metrics.ApeResult`, ``rpe_trans_m, rpe_rot_deg`` (RMSE over pairs) from an
    :class:`~ldyno.evaluation.metrics.RpeResult`; None where the result is missing."""
    rec = {"alignment": None, "ate_rmse_m": None, "ate_mean_m": None, "ate_max_m": None,
           "rpe_trans_m": None, "rpe_rot_deg": None}
    if ape_result is not None:
        rec.update(alignment=ape_result.alignment, ate_rmse_m=ape_result["rmse"], ate_mean_m=ape_result["mean"],
                   ate_max_m=ape_result["max"])
    if rpe_result is not None:
        st = rpe_result.stats()
        rec.update(rpe_trans_m=st["trans_m"]["rmse"], rpe_rot_deg=st["rot_deg"]["rmse"])
    return rec


def score_run(out_dir: str | Path, t_est_ns: np.ndarray, T_est: np.ndarray, t_gt_ns: np.ndarray | None = None,
              T_gt: np.ndarray | None = None, align: str = "se3", title: str = "", max_diff_s: float = 0.01,
              rpe_delta_frames: int = 1) -> dict:
    """For the pipeline: write ``trajectory.tum`` and ``trajectory.csv`` into ``out_dir`` (an existing, e.g.
    temporary, folder) and, with ground truth, ``groundtruth.tum`` and ``ate.png``; return
    :func:`trajectory_metrics`."""
    from ldyno.evaluation import plots
    from ldyno.evaluation.metrics import ate_from_arrays, rpe_from_arrays
    from ldyno.evaluation.trajectories import write_euroc_csv, write_tum
    out_dir = Path(out_dir)
    write_tum(out_dir / TRAJECTORY, t_est_ns, T_est)
    write_euroc_csv(out_dir / TRAJECTORY_CSV, t_est_ns, T_est)
    if t_gt_ns is None or T_gt is None:
        return trajectory_metrics()
    write_tum(out_dir / GROUNDTRUTH, t_gt_ns, T_gt)
    res = ate_from_arrays(t_gt_ns, T_gt, t_est_ns, T_est, align=align, max_diff_s=max_diff_s)
    rpe_res = rpe_from_arrays(t_gt_ns, T_gt, t_est_ns, T_est, delta=rpe_delta_frames, align=align,
                              max_diff_s=max_diff_s) if res.n > rpe_delta_frames else None
    plots.plot_ate_result(out_dir / "ate.png", res, title=title, plane="auto")
    return trajectory_metrics(res, rpe_res)


def _labels(paths: Sequence[Path]) -> list[str]:
    labels: list[str] = []
    for p in paths:
        base = p.resolve().name or "run"
        lab, k = base, 2
        while lab in labels:
            lab, k = f"{base}_{k}", k + 1
        labels.append(lab)
    return labels


def plot_results(result_dirs: Sequence[str | Path], out: str | Path | None = None, force: bool = False,
                 video: bool = False, max_frames: int = 8, plane: str = "auto", progress: bool = False) -> dict:
    """``ldyno-vio plot``: read every folder first (bad input → InputError, nothing written), then write
    all figures into ``out`` atomically. Returns the ``plots.json`` summary."""
    from ldyno.evaluation import plots
    from ldyno.evaluation.records import dumps
    from ldyno.outdir import atomic_dir, check_out_dir
    if not result_dirs:
        raise InputError("give at least one result folder")
    paths = [Path(p) for p in result_dirs]
    if out is None:
        if len(paths) > 1:
            raise InputError("several result folders: say where the plots go with --out")
        out = paths[0] / "plots"
    out = check_out_dir(out, force)
    runs = [load_result(p, lab, max_frames=max_frames, video=video) for p, lab in zip(paths, _labels(paths))]
    summary: dict = {"overlay": None, "runs": []}
    with atomic_dir(out, force) as tmp:
        scored = [(r.label, r.ape) for r in runs if r.ape is not None]
        if scored:
            plots.plot_overlay(scored, tmp / "overlay.png", plane=plane)
            summary["overlay"] = "overlay.png"
        for r in tqdm(runs, desc="plot", unit="run", disable=not progress, file=sys.stderr):
            files: list[str] = []
            d = tmp / r.label
            d.mkdir()
            if r.ape is not None:
                plots.plot_ate_result(d / "ate.png", r.ape, title=r.label, plane=plane)
                files.append(f"{r.label}/ate.png")
            if r.train_log is not None:
                plots.plot_training_curves(r.train_log, d / "training_curves.png", title=f"{r.label} training")
                files.append(f"{r.label}/training_curves.png")
            if r.attention is not None:
                att, hw = r.attention, r.frames[0].shape
                keeps = [plots.block_keep_to_pixels(k, hw) for k in att["keep"]] if "keep" in att else None
                if video:
                    plots.write_attention_video(r.frames, list(att["scores"]), keeps, d / "attention.mp4")
                    files.append(f"{r.label}/attention.mp4")
                    pick = np.unique(np.linspace(0, len(r.frames) - 1, min(max_frames, len(r.frames)))
                                     .round().astype(int))
                else:
                    pick = np.arange(len(r.frames))
                t0 = int(att["t_ns"][0])
                plots.plot_attention_grid([r.frames[k] for k in pick], [att["scores"][k] for k in pick],
                                          None if keeps is None else [keeps[k] for k in pick],
                                          d / "attention_grid.png",
                                          titles=[f"t = {(int(att['t_ns'][k]) - t0) * 1e-9:.2f} s" for k in pick],
                                          title=f"{r.label}: attention (outlined: kept blocks; dimmed: dropped)")
                files.append(f"{r.label}/attention_grid.png")
            summary["runs"].append({"dir": str(r.path), "label": r.label,
                                    "ape": None if r.ape is None else r.ape.stats(),
                                    "files": files, "warnings": r.warnings})
        (tmp / "plots.json").write_text(dumps(summary))
    summary["out"] = str(out)
    return summary
