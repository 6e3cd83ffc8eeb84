"""Trajectory error metrics through evo: APE (absolute, after alignment) and RPE (relative drift).

- :func:`ape` — evo ``APE`` on the translation part after pairing the poses (timestamps within
  ``max_diff_s`` via ``evo.core.sync.associate_trajectories``; by index when either side is an untimed
  KITTI path) and aligning the estimate to the reference with Umeyama: ``se3`` (rotation +
  translation, for metric estimates), ``sim3`` (plus scale, for scale-free VO) or ``none``.
- :func:`rpe` — evo ``RPE`` between poses ``delta`` frames (or metres of path) apart: translation (m)
  and rotation angle (deg).
- :func:`ate_from_arrays` / :func:`rpe_from_arrays` — the same on the project's arrays (``t_ns`` int64,
  ``T_world_body`` (N,4,4)), for the pipeline.
- :func:`constant_pose_ape` — the baseline that never leaves the first pose, scored the same way.

Results are dataclasses; ``result["rmse"]`` and :meth:`ApeResult.stats` give the statistics as a dict
(``rmse, mean, median, std, min, max, sse, n`` and the ``alignment`` used).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Union

import numpy as np

from ldyno.errors import InputError
from ldyno.evaluation.trajectories import Trajectory

ALIGNMENTS = ("se3", "sim3", "none")
STAT_KEYS = ("rmse", "mean", "median", "std", "min", "max", "sse")
MIN_POSES_TO_ALIGN = 3

TrajLike = Union[Trajectory, object]  # a Trajectory or an evo PosePath3D / PoseTrajectory3D


def _stats(errors: np.ndarray) -> dict[str, float]:
    """The evo statistics of a per-pose error vector (same definitions as evo's ``PE``)."""
    e = np.asarray(errors, dtype=np.float64)
    return {"rmse": float(np.sqrt(np.mean(e ** 2))), "mean": float(np.mean(e)),
            "median": float(np.median(e)), "std": float(np.std(e)), "min": float(np.min(e)),
            "max": float(np.max(e)), "sse": float(np.sum(e ** 2))}


@dataclass(frozen=True, eq=False)
class ApeResult:
    """APE of an estimate against a reference, with what a plot needs."""

    alignment: str                    # "se3" | "sim3" | "none"
    errors_m: np.ndarray              # (n,) per-pose translation error after alignment, m
    ref: Trajectory                   # reference poses paired with the estimate (n poses)
    est_aligned: Trajectory           # estimate after alignment (n poses)
    T_align: np.ndarray               # 4×4 [s·R t; 0 1] applied to the estimate (identity for "none")
    scale: float                      # Umeyama scale (1 unless sim3)
    stats_: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if not self.stats_:
            object.__setattr__(self, "stats_", _stats(self.errors_m))

    @property
    def n(self) -> int:
        return len(self.errors_m)

    @property
    def t_ns(self) -> Optional[np.ndarray]:
        """Timestamps of the paired poses (the estimate's), or None for index-paired paths."""
        return self.est_aligned.t_ns

    def stats(self) -> dict:
        """``rmse, mean, median, std, min, max, sse`` (m) plus ``n`` and ``alignment``."""
        return {**self.stats_, "n": self.n, "alignment": self.alignment}

    def __getitem__(self, key: str):
        return self.stats()[key]


@dataclass(frozen=True, eq=False)
class RpeResult:
    """RPE over pose pairs ``delta`` apart: translation (m) and rotation angle (deg) statistics."""

    alignment: str                    # alignment applied before (only sim3's scale changes RPE)
    delta: float                      # pair spacing
    delta_unit: str                   # "frames" | "m"
    trans_errors_m: np.ndarray        # (K,) per pair
    rot_errors_deg: np.ndarray        # (K,) per pair

    @property
    def n(self) -> int:
        return len(self.trans_errors_m)

    def stats(self) -> dict:
        """``{"trans_m": {rmse…}, "rot_deg": {rmse…}, n, delta, delta_unit, alignment}``."""
        return {"trans_m": _stats(self.trans_errors_m), "rot_deg": _stats(self.rot_errors_deg),
                "n": self.n, "delta": self.delta, "delta_unit": self.delta_unit, "alignment": self.alignment}

    def __getitem__(self, key: str):
        return self.stats()[key]


# ------------------------------------------------------------------------------ pairing + alignment

def _as_trajectory(traj: TrajLike) -> Trajectory:
    return traj if isinstance(traj, Trajectory) else Trajectory.from_evo(traj)


def paired(traj_ref: TrajLike, traj_est: TrajLike, max_diff_s: float = 0.01,
           min_poses: int = 1) -> tuple[Trajectory, Trajectory]:
    """(ref, est) reduced to corresponding poses, exact ``t_ns`` kept.

    Timestamps are associated as ``evo.core.sync.associate_trajectories`` does (nearest within
    ``max_diff_s``, searched from the trajectory with fewer poses — the estimate on a tie — with evo's
    ``matching_time_indices`` on :attr:`Trajectory.seconds`; repeated or unsorted timestamps are paired as
    evo pairs them) when both are timed; otherwise poses
    are paired by index, which needs equal counts. InputError names the estimate when too few remain.
    """
    from evo.core import sync
    ref, est = _as_trajectory(traj_ref), _as_trajectory(traj_est)
    where = est.name or None
    if ref.timed and est.timed:
        est_shorter = len(est) <= len(ref)
        short, long_ = (est, ref) if est_shorter else (ref, est)
        # evo's own matcher on the seconds evo would see (the file's float seconds when read from a file)
        i_short, i_long = sync.matching_time_indices(short.seconds, long_.seconds, max_diff_s)
        if not i_short:
            raise InputError(f"no timestamps match the reference within {max_diff_s} s", where)
        i_est, i_ref = (i_short, i_long) if est_shorter else (i_long, i_short)
        ref, est = ref.subset(i_ref), est.subset(i_est)
    elif len(ref) != len(est):
        raise InputError(f"{len(est)} poses vs {len(ref)} in the reference: untimed (KITTI) "
                         "poses pair by index and need equal counts", where)
    if len(est) < min_poses:
        raise InputError(f"only {len(est)} poses match the reference within {max_diff_s} s "
                         f"(need {min_poses})", where)
    return ref, est


def _align(ref, est, align: str, where: str | None) -> tuple[np.ndarray, float]:
    """Align evo ``est`` to ``ref`` in place; return (4×4 sim3 matrix, scale)."""
    from evo.core.geometry import GeometryException
    if align not in ALIGNMENTS:
        raise InputError(f"unknown alignment '{align}' (one of {', '.join(ALIGNMENTS)})")
    if align == "none":
        return np.eye(4), 1.0
    try:
        R, t, s = est.align(ref, correct_scale=(align == "sim3"))
    except GeometryException as exc:
        raise InputError(f"cannot align ({align}): {exc} — positions are static or collinear", where) from None
    T = np.eye(4)
    T[:3, :3] = s * R
    T[:3, 3] = t
    return T, float(s)


# ---------------------------------------------------------------------------------------- APE

def ape(traj_ref: TrajLike, traj_est: TrajLike, align: str = "se3", max_diff_s: float = 0.01) -> ApeResult:
    """Absolute (translation) pose error of ``traj_est`` against ``traj_ref`` after ``align``.

    Inputs are :class:`Trajectory` or evo trajectories (not modified). Raises InputError (naming the
    estimate) when fewer than 3 poses pair up for se3/sim3 (1 for none) or the alignment is degenerate.
    """
    from evo.core import metrics
    if align not in ALIGNMENTS:
        raise InputError(f"unknown alignment '{align}' (one of {', '.join(ALIGNMENTS)})")
    ref_t, est_t = paired(traj_ref, traj_est, max_diff_s, 1 if align == "none" else MIN_POSES_TO_ALIGN)
    ref, est = ref_t.to_evo(), est_t.to_evo()
    T_align, scale = _align(ref, est, align, est_t.name or None)
    metric = metrics.APE(metrics.PoseRelation.translation_part)
    metric.process_data((ref, est))
    stats = metric.get_all_statistics()
    aligned = Trajectory(np.stack(est.poses_se3), est_t.t_ns, est_t.name, est_t.t_s)
    return ApeResult(alignment=align, errors_m=np.asarray(metric.error, dtype=np.float64),
                     ref=ref_t, est_aligned=aligned, T_align=T_align, scale=scale,
                     stats_={k: float(stats[k]) for k in STAT_KEYS})


def ate_from_arrays(t_ref_ns: np.ndarray, T_ref: np.ndarray, t_est_ns: np.ndarray, T_est: np.ndarray,
                    align: str = "se3", max_diff_s: float = 0.01) -> ApeResult:
    """:func:`ape` on the project's arrays (``t_ns`` int64 (N,), ``T_world_body`` (N,4,4))."""
    return ape(Trajectory(T_ref, t_ref_ns, "reference"), Trajectory(T_est, t_est_ns, "estimate"),
               align=align, max_diff_s=max_diff_s)


def constant_pose_ape(traj_ref: TrajLike, align: str = "se3") -> ApeResult:
    """APE of the baseline that never moves: the reference's first pose held at every reference pose, scored
    like any estimate (evo ``APE``, translation part) — what an ATE figure must beat to mean anything.

    ``align="none"``: the held first pose as is (drift from the common start). ``se3``/``sim3``: evo's Umeyama
    is degenerate for one repeated position, but the alignment it seeks is known in closed form — a rotation or
    scale maps a single point to a single point, and the summed squared distance to the reference positions is
    least at their centroid — so the held pose is moved to the centroid (``T_align`` is that translation) and
    scored with no further alignment. Then RMSE = the RMS distance of the reference from its centroid.
    """
    if align not in ALIGNMENTS:
        raise InputError(f"unknown alignment '{align}' (one of {', '.join(ALIGNMENTS)})")
    ref = _as_trajectory(traj_ref)
    if len(ref) < (1 if align == "none" else MIN_POSES_TO_ALIGN):
        raise InputError(f"only {len(ref)} reference poses (need {1 if align == 'none' else MIN_POSES_TO_ALIGN})",
                         ref.name or None)
    T_align = np.eye(4)
    if align != "none":
        T_align[:3, 3] = ref.positions_xyz.mean(axis=0) - ref.positions_xyz[0]
    held = np.repeat((T_align @ ref.T_world_body[0])[None], len(ref), axis=0)
    est = Trajectory(held, ref.t_ns, "constant pose", ref.t_s)
    res = ape(ref, est, align="none")
    return ApeResult(alignment=align, errors_m=res.errors_m, ref=res.ref, est_aligned=res.est_aligned,
                     T_align=T_align, scale=1.0, stats_=res.stats_)


def constant_pose_file(gt_path, fmt: str | None = None, align: str = "se3") -> dict:
    """:func:`constant_pose_ape` statistics of a ground-truth file (``ate --constant-pose``)."""
    from ldyno.evaluation.trajectories import read_trajectory
    return constant_pose_ape(read_trajectory(gt_path, fmt), align=align).stats()


# ---------------------------------------------------------------------------------------- RPE

def rpe(traj_ref: TrajLike, traj_est: TrajLike, delta: float = 1, delta_unit: str = "frames",
        align: str = "none", max_diff_s: float = 0.01, all_pairs: bool = False) -> RpeResult:
    """Relative pose error between poses ``delta`` frames (``delta_unit="frames"``) or metres of path
    (``"m"``) apart: translation norm (m) and rotation angle (deg) of ``(Q_i⁻¹Q_j)⁻¹(P_i⁻¹P_j)``.

    ``align="sim3"`` first fixes a scale-free estimate's scale (needs non-collinear positions); ``se3`` and
    ``none`` give the same RPE (relative poses do not change under a rigid alignment), so se3 is not run.
    """
    from evo.core import filters, metrics
    units = {"frames": metrics.Unit.frames, "m": metrics.Unit.meters}
    if delta_unit not in units:
        raise InputError(f"unknown RPE delta unit '{delta_unit}' (frames or m)")
    if not delta > 0:
        raise InputError(f"RPE delta must be > 0, got {delta}")
    if delta_unit == "frames":
        if float(delta) != int(delta):
            raise InputError(f"RPE delta in frames must be a whole number, got {delta}")
        delta = int(delta)
    if align not in ALIGNMENTS:
        raise InputError(f"unknown alignment '{align}' (one of {', '.join(ALIGNMENTS)})")
    ref_t, est_t = paired(traj_ref, traj_est, max_diff_s, MIN_POSES_TO_ALIGN if align == "sim3" else 2)
    where = est_t.name or None
    ref, est = ref_t.to_evo(), est_t.to_evo()
    if align == "sim3":                     # only a scale change alters relative poses
        _align(ref, est, align, where)
    out = {}
    for key, rel in (("t", metrics.PoseRelation.translation_part), ("r", metrics.PoseRelation.rotation_angle_deg)):
        metric = metrics.RPE(rel, delta=delta, delta_unit=units[delta_unit], all_pairs=all_pairs)
        try:
            metric.process_data((ref, est))
        except (filters.FilterException, metrics.MetricsException) as exc:
            raise InputError(f"RPE: {exc}", where) from None
        out[key] = np.asarray(metric.error, dtype=np.float64)
    return RpeResult(alignment=align, delta=delta, delta_unit=delta_unit,
                     trans_errors_m=out["t"], rot_errors_deg=out["r"])


def rpe_from_arrays(t_ref_ns: np.ndarray, T_ref: np.ndarray, t_est_ns: np.ndarray, T_est: np.ndarray,
                    delta: float = 1, delta_unit: str = "frames", align: str = "none",
                    max_diff_s: float = 0.01) -> RpeResult:
    """:func:`rpe` on the project's arrays."""
    return rpe(Trajectory(T_ref, t_ref_ns, "reference"), Trajectory(T_est, t_est_ns, "estimate"),
               delta=delta, delta_unit=delta_unit, align=align, max_diff_s=max_diff_s)


# ------------------------------------------------------------------------------------ files/CLI

def ate_files(gt_path, est_path, fmt: str | None = None, align: str = "se3", max_diff_s: float = 0.01) -> dict:
    """APE statistics of two trajectory files (the ``ate`` subcommand); ``fmt`` None = detect each."""
    from ldyno.evaluation.trajectories import read_trajectory
    ref = read_trajectory(gt_path, fmt)
    est = read_trajectory(est_path, fmt)
    return ape(ref, est, align=align, max_diff_s=max_diff_s).stats()


def rpe_files(gt_path, est_path, fmt: str | None = None, delta: float = 1, delta_unit: str = "frames",
              align: str = "none", max_diff_s: float = 0.01, all_pairs: bool = False) -> dict:
    """RPE statistics of two trajectory files (the ``rpe`` subcommand); ``fmt`` None = detect each."""
    from ldyno.evaluation.trajectories import read_trajectory
    ref = read_trajectory(gt_path, fmt)
    est = read_trajectory(est_path, fmt)
    return rpe(ref, est, delta=delta, delta_unit=delta_unit, align=align, max_diff_s=max_diff_s,
               all_pairs=all_pairs).stats()


def format_rpe(stats: dict) -> str:
    """Human-readable lines for :meth:`RpeResult.stats`."""
    if stats["delta_unit"] == "frames":
        unit = "frame" if stats["delta"] == 1 else "frames"
    else:
        unit = "m of path"
    lines = [f"RPE over pose pairs {stats['delta']:g} {unit} apart, alignment {stats['alignment']}, "
             f"{stats['n']} pairs"]
    for key, name in (("trans_m", "translation (m)"), ("rot_deg", "rotation (deg)")):
        lines.append(f"  {name}")
        lines += _stat_lines(stats[key], "    ")
    return "\n".join(lines)


def _stat_lines(stats: dict, indent: str) -> list[str]:
    """One line per printed statistic of an evo statistics dict."""
    return [f"{indent}{k:<7s}{stats[k]:.6f}" for k in ("rmse", "mean", "median", "std", "min", "max")]


def format_ape(stats: dict) -> str:
    """Human-readable lines for :meth:`ApeResult.stats`."""
    lines = [f"APE translation (m), alignment {stats['alignment']}, {stats['n']} poses"]
    lines += _stat_lines(stats, "  ")
    return "\n".join(lines)
