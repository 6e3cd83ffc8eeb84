"""``info``: counts, rates, duration, stream overlap, gaps and a calibration summary of a sequence.

:func:`sequence_info` builds a JSON-ready dict, :func:`format_info` renders it as text, and
:func:`check_images` decodes every frame (and the depth/dynamic-mask extras) so that undecodable or
wrongly sized images surface as an :class:`~ldyno.errors.InputError` naming the file
(``ldyno-vio info --check-images``; reading a sequence never decodes pixels by itself).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ldyno.data.sequence import Sequence

GAP_PERIODS = 1.5  # an interval longer than this many nominal periods counts as a gap in the summary


def _stream(t_ns: np.ndarray, nominal_hz: float | None = None) -> dict[str, Any]:
    """Count, nominal and measured (median-interval) rate, span, duration and gaps of a timestamp stream."""
    n = len(t_ns)
    d = np.diff(t_ns).astype(np.float64) if n > 1 else np.zeros(0)
    rate = float(1e9 / np.median(d)) if len(d) else None
    period = (1e9 / nominal_hz) if nominal_hz else (float(np.median(d)) if len(d) else None)
    gap_idx = np.flatnonzero(d > GAP_PERIODS * period) if period else np.zeros(0, int)
    largest = gap_idx[np.argsort(-d[gap_idx], kind="stable")][:5] if len(gap_idx) else []
    return {
        "count": n,
        "rate_hz": None if rate is None else round(rate, 3),
        "nominal_rate_hz": None if nominal_hz is None else float(nominal_hz),
        "start_ns": int(t_ns[0]) if n else None,
        "end_ns": int(t_ns[-1]) if n else None,
        "duration_s": float((int(t_ns[-1]) - int(t_ns[0])) / 1e9) if n else 0.0,
        "max_gap_ms": float(d.max() / 1e6) if len(d) else None,
        "gaps": len(gap_idx),  # intervals longer than GAP_PERIODS nominal (or median) periods
        "largest_gaps": [{"after_ns": int(t_ns[i]), "ms": float(d[i] / 1e6)} for i in largest],
    }


def _matrix(T: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T, float)]


def sequence_info(seq: Sequence) -> dict[str, Any]:
    """Summary of ``seq`` as a JSON-ready dict (keys: name, dataset, path, imu, cam0, groundtruth, overlap)."""
    imu = _stream(seq.imu.t_ns, seq.imu.rate_hz)
    n = seq.imu.noise
    imu["noise"] = {
        "gyroscope_noise_density": n.gyro_noise_density,
        "gyroscope_random_walk": n.gyro_random_walk,
        "accelerometer_noise_density": n.accel_noise_density,
        "accelerometer_random_walk": n.accel_random_walk,
    }
    imu["T_body_imu"] = _matrix(seq.imu.T_body_imu)
    out: dict[str, Any] = {"name": seq.name, "dataset": seq.dataset, "path": str(seq.path), "imu": imu}
    if seq.dataset == "rosbag":   # every topic of the bag, not only the two read
        from ldyno.data.rosbag import topic_table
        out["topics"] = topic_table(seq.path)
    spans = [(seq.imu.t_ns[0], seq.imu.t_ns[-1])]
    if seq.images is not None and seq.camera is not None:
        cam = _stream(seq.images.t_ns, seq.camera.rate_hz)
        c = seq.camera
        cam.update({
            "resolution": [c.width, c.height],
            "fx": c.fx, "fy": float(c.K[1, 1]), "cx": float(c.K[0, 2]), "cy": float(c.K[1, 2]),
            "distortion_model": c.distortion_model,
            "distortion": [float(v) for v in c.distortion],
            "T_body_cam": _matrix(c.T_body_cam),
            "T_body_cam_translation_m": [float(v) for v in c.T_body_cam[:3, 3]],
            "has_depth": seq.images.has_depth,
            "has_dynamic_mask": seq.images.has_dynamic_mask,
            "cam_imu_offset_ns": int(seq.cam_imu_offset_ns),
        })
        out["cam0"] = cam
        spans.append((seq.images.t_ns[0], seq.images.t_ns[-1]))
    else:
        out["cam0"] = None
    if seq.groundtruth is not None and len(seq.groundtruth):
        out["groundtruth"] = _stream(seq.groundtruth.t_ns)
        spans.append((seq.groundtruth.t_ns[0], seq.groundtruth.t_ns[-1]))
    else:
        out["groundtruth"] = None
    lo = max(int(s[0]) for s in spans)
    hi = min(int(s[1]) for s in spans)
    out["overlap"] = {"start_ns": lo if hi >= lo else None, "end_ns": hi if hi >= lo else None,
                      "duration_s": max(0.0, (hi - lo) / 1e9)}
    if out["cam0"] is not None:
        t = seq.images.t_ns
        out["overlap"]["imu_covers_images"] = bool(seq.imu.t_ns[0] <= t[0] and seq.imu.t_ns[-1] >= t[-1])
        if seq.groundtruth is not None:
            g = seq.groundtruth.t_ns
            out["overlap"]["groundtruth_covers_images"] = bool(g[0] <= t[0] and g[-1] >= t[-1])
    return out


def check_images(seq: Sequence, progress: bool = False) -> dict[str, int]:
    """Decode every cam0 frame and every depth/dynamic-mask extra; InputError (naming the file) on the first
    that fails to decode or has the wrong size or dtype. Returns how many of each were decoded."""
    images = seq.require_images()
    counts = {"frames": 0, "depth": 0, "dynamic_mask": 0}
    indices = range(len(images))
    if progress:
        from tqdm import tqdm
        indices = tqdm(indices, desc="checking images", unit="frame", leave=False)
    for i in indices:
        images.load(i)
        counts["frames"] += 1
        if images.load_depth_m(i) is not None:
            counts["depth"] += 1
        if images.load_dynamic_mask(i) is not None:
            counts["dynamic_mask"] += 1
    return counts


def _rate_text(s: dict[str, Any]) -> str:
    if s["rate_hz"] is None:
        return "rate unknown" if s["nominal_rate_hz"] is None else f"{s['nominal_rate_hz']:g} Hz (nominal, not measurable)"
    if s["nominal_rate_hz"] is None:
        return f"{s['rate_hz']:g} Hz (measured)"
    return f"{s['nominal_rate_hz']:g} Hz (measured {s['rate_hz']:g} Hz)"


def format_info(info: dict[str, Any]) -> str:
    """Human-readable text of :func:`sequence_info` (plus ``info['image_check']`` when present)."""
    lines = [f"sequence {info['name']} ({info['dataset']}) at {info['path']}"]
    pad = " " * 15
    for t in info.get("topics", []):
        rate = "rate unknown" if t["rate_hz"] is None else f"{t['rate_hz']:g} Hz"
        lines.append(f"  topic {t['topic']:<24} {t['type']:<32} {t['count']:>7} messages at {rate}, "
                     f"{t['duration_s']:.3f} s")

    def stream_line(label: str, s: dict[str, Any], unit: str) -> str:
        gap = "" if s["max_gap_ms"] is None else f", max gap {s['max_gap_ms']:.1f} ms"
        return (f"  {label:<12} {s['count']:>7} {unit} at {_rate_text(s)}, {s['duration_s']:.3f} s{gap}, "
                f"{s['gaps']} gap(s)")

    lines.append(stream_line("imu0", info["imu"], "samples"))
    n = info["imu"]["noise"]
    lines.append(f"{pad}noise: gyro {n['gyroscope_noise_density']:.4e} rad/s/√Hz, "
                 f"walk {n['gyroscope_random_walk']:.4e} rad/s²/√Hz; accel {n['accelerometer_noise_density']:.4e} "
                 f"m/s²/√Hz, walk {n['accelerometer_random_walk']:.4e} m/s³/√Hz")
    cam = info["cam0"]
    if cam:
        lines.append(stream_line("cam0", cam, "images"))
        t = cam["T_body_cam_translation_m"]
        lines.append(f"{pad}{cam['resolution'][0]}x{cam['resolution'][1]}, fx={cam['fx']:.3f} fy={cam['fy']:.3f} "
                     f"cx={cam['cx']:.3f} cy={cam['cy']:.3f}, {cam['distortion_model']} "
                     f"[{', '.join(f'{v:.6g}' for v in cam['distortion'])}]")
        lines.append(f"{pad}T_body_cam translation ({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m; "
                     f"depth: {'yes' if cam['has_depth'] else 'no'}, "
                     f"dynamic_mask: {'yes' if cam['has_dynamic_mask'] else 'no'}")
        if cam.get("cam_imu_offset_ns"):
            lines.append(f"{pad}camera clock offset t_imu = t_cam + {cam['cam_imu_offset_ns'] / 1e6:.3f} ms "
                         f"(recorded, not applied)")
    else:
        lines.append("  cam0         none (IMU-only commands only)")
    gt = info["groundtruth"]
    lines.append(stream_line("groundtruth", gt, "rows") if gt else "  groundtruth  none")
    for label, s in (("imu0", info["imu"]), ("cam0", cam), ("groundtruth", gt)):
        if s and s["largest_gaps"]:
            gaps = ", ".join(f"{g['ms']:.1f} ms after {g['after_ns']}" for g in s["largest_gaps"])
            lines.append(f"  gaps {label:<7} largest: {gaps}")
    ov = info["overlap"]
    extra = ""
    if "imu_covers_images" in ov:
        extra += ", IMU covers images" if ov["imu_covers_images"] else ", IMU does NOT cover all images"
    if "groundtruth_covers_images" in ov:
        extra += (", ground truth covers images" if ov["groundtruth_covers_images"]
                  else ", ground truth does NOT cover all images")
    lines.append(f"  overlap      {ov['duration_s']:.3f} s of all streams{extra}")
    if "image_check" in info:
        c = info["image_check"]
        lines.append(f"  images ok    decoded {c['frames']} frames, {c['depth']} depth, "
                     f"{c['dynamic_mask']} dynamic masks")
    return "\n".join(lines)
