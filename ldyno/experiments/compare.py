"""``compare`` (paper Table 1): PoseNet's relative poses vs the IMU proxies vs ground truth on one sequence.

Every camera pair (k, k + g), g the checkpoint's ``model.pair_gap`` (1: consecutive frames), gets three relative
camera poses ``T_cam_k_cam_k+g``: PoseNet's prediction,
the windowed IMU proxy (the training target; start states from the full-image VIO unless ``--init`` says) and the
ground truth. Errors: translation ‖Δt‖ (m) and rotation angle (deg). Reported per window of the model's
LSTM (mean over its pairs) and over all pairs (mean, median), JSON + markdown.

The ``zero`` rows are the baseline that predicts no motion for every pair (identity relative pose), scored
the same way: its error is the size of the motion itself, so PoseNet means something only below it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ldyno.data import Sequence
from ldyno.errors import InputError

PAIRS = (("posenet", "proxy"), ("posenet", "groundtruth"), ("zero", "proxy"), ("zero", "groundtruth"),
         ("proxy", "groundtruth"))


def compare(seq: Sequence, checkpoint: str | Path, window: int | None = None, init: str = "vio") -> dict[str, Any]:
    """The comparison as a JSON-ready dict (see the module docstring)."""
    from ldyno.model.inference import predict_relative_poses
    from ldyno.training.geometry import compose_over_gap, pose_errors
    from ldyno.training.targets import groundtruth_rel6, proxy_rel6
    images = seq.require_images()
    frames = np.stack([images.load(i) for i in range(len(images))])
    posenet = predict_relative_poses(checkpoint, frames, window)
    gap = len(frames) - len(posenet)              # PoseNet relates frames k and k + gap (the model's pair_gap)
    est = {"posenet": posenet, "proxy": compose_over_gap(proxy_rel6(seq, init), gap)}
    est["zero"] = np.zeros_like(est["proxy"])       # zero motion: identity relative pose [t = 0, so3 log = 0]
    gt = groundtruth_rel6(seq)
    if gt is not None:
        est["groundtruth"] = compose_over_gap(gt, gap)
    w = window
    if w is None:
        from ldyno.model.checkpoint import load_checkpoint
        w = int((load_checkpoint(checkpoint).get("train_config") or {}).get("window", 5))
    n = len(frames) - gap
    starts = list(range(0, n, w - 1))
    result: dict[str, Any] = {"dataset": seq.dataset, "sequence": seq.name, "checkpoint": str(checkpoint),
                              "pairs": n, "pair_gap": gap, "window": w,
                              "mean_translation_m": float(np.mean(np.linalg.norm(est["proxy"][:, :3], axis=1))),
                              "comparisons": {}}
    for a, b in PAIRS:
        if a not in est or b not in est:
            continue
        t_err, r_err = pose_errors(est[a], est[b])
        per_window = [{"first_pair": s, "t_err_m": float(t_err[s:s + w - 1].mean()),
                       "r_err_deg": float(r_err[s:s + w - 1].mean())} for s in starts]
        result["comparisons"][f"{a}_vs_{b}"] = {
            "t_err_mean_m": float(t_err.mean()), "t_err_median_m": float(np.median(t_err)),
            "r_err_mean_deg": float(r_err.mean()), "r_err_median_deg": float(np.median(r_err)),
            "window_t_err_mean_m": float(np.mean([p["t_err_m"] for p in per_window])),
            "window_t_err_median_m": float(np.median([p["t_err_m"] for p in per_window])),
            "window_r_err_mean_deg": float(np.mean([p["r_err_deg"] for p in per_window])),
            "window_r_err_median_deg": float(np.median([p["r_err_deg"] for p in per_window])),
            "per_window": per_window,
        }
    if not result["comparisons"]:
        raise InputError("nothing to compare", seq.path)
    return result


def markdown(result: dict[str, Any]) -> str:
    """Table 1-style markdown: one row per comparison."""
    lines = [f"### {result['sequence']}: PoseNet vs IMU proxies vs ground truth ({result['pairs']} pairs, "
             f"window {result['window']}, mean proxy step {result['mean_translation_m']:.4f} m)", "",
             "| comparison | t err mean (m) | t err median (m) | r err mean (deg) | r err median (deg) | "
             "per-window t err mean (m) | per-window r err mean (deg) |", "|---|---|---|---|---|---|---|"]
    for name, c in result["comparisons"].items():
        lines.append(f"| {name.replace('_', ' ')} | {c['t_err_mean_m']:.4f} | {c['t_err_median_m']:.4f} | "
                     f"{c['r_err_mean_deg']:.3f} | {c['r_err_median_deg']:.3f} | {c['window_t_err_mean_m']:.4f} | "
                     f"{c['window_r_err_mean_deg']:.3f} |")
    return "\n".join(lines) + "\n"


def write_compare(out: str | Path, result: dict[str, Any], force: bool = False) -> Path:
    from ldyno.evaluation.records import write_json
    from ldyno.outdir import atomic_dir
    with atomic_dir(out, force) as tmp:
        write_json(tmp / "compare.json", result)
        (tmp / "compare.md").write_text(markdown(result))
    return Path(out)
