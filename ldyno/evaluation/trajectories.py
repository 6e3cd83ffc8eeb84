"""Trajectory files (TUM, EuRoC ground truth, KITTI poses) ↔ the project's arrays ↔ evo objects.

The project's form of a trajectory is :class:`Trajectory`: ``T_world_body`` (N,4,4) float64 and
``t_ns`` (N,) int64 — or ``t_ns = None`` for a KITTI pose file, which has no timestamps and is paired
with its reference by index (evo's ``PosePath3D``). Seconds appear only at the evo boundary
(:meth:`Trajectory.to_evo`, pairing, and ``t_s``: the float seconds evo would read from the same file) and
in TUM files.

File formats (``#`` starts a comment line; fields may be separated by spaces, tabs or commas):

- ``tum``:   ``timestamp_s tx ty tz qx qy qz qw`` — note TUM's quaternion order is **xyzw**; inside the
  project and evo it is wxyz. Timestamps are parsed exactly to integer nanoseconds from their decimal
  text and written back exactly (``<s>.<9 digits>``), so ``t_ns`` survives a round trip bit for bit.
- ``euroc``: ``mav0/state_groundtruth_estimate0/data.csv`` (``t_ns, px, py, pz, qw, qx, qy, qz, …``),
  or a sequence folder holding ``mav0/`` (or the ``mav0`` folder itself); either header style
  (``#timestamp, p_RS_R_x [m], …`` or ``#timestamp [ns],p_RS_R_x [m],…``, with or without the ``#``).
  ``run`` writes its estimate in this form too (``trajectory.csv``, :func:`write_euroc_csv`).
- ``kitti``: 12 numbers per line, the first three rows of ``T_world_cam`` row by row; no timestamps.

The readers are our own (exact nanoseconds, the line number of the first bad row in the error) and read
every file evo's ``file_interface`` readers read, as evo reads it:

- rows are kept in file order; a repeated or decreasing timestamp is kept too (evo neither sorts nor
  drops rows) and named in one ``logging`` warning per file. evo's association
  (``sync.matching_time_indices``) then pairs each such row with its nearest reference pose, so a
  repeated estimate row counts twice in the APE, as it does in ``evo_ape``;
- each trajectory also keeps its timestamps in float seconds exactly as evo computes them from the file
  (``float(text)`` for TUM, ``float(text) / 1e9`` for EuRoC), :attr:`Trajectory.t_s`, and pairing uses
  those, so ties and the ``max_diff`` border fall the same way as in evo;
- a EuRoC timestamp with a fraction (``1.5``) is read as nanoseconds, as evo does, rounded to whole ns
  in ``t_ns`` (with a warning).

Deliberately stricter than evo: a non-finite number or a zero quaternion is an error (evo would give NaN
or an identity rotation). Tests check the readers against evo's on the real files.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from ldyno.data.euroc import is_float
from ldyno.errors import InputError
from ldyno.outdir import atomic_write_text

log = logging.getLogger(__name__)

FORMATS = ("tum", "euroc", "kitti")
EUROC_CSV_HEADER = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []"
EUROC_GT_CSV = Path("mav0") / "state_groundtruth_estimate0" / "data.csv"

_SPLIT = re.compile(r"[,\s]+")
_DECIMAL = re.compile(r"^([+-]?)(\d*)(?:\.(\d*))?$")


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A sequence of body poses in the world, with or without timestamps."""

    T_world_body: np.ndarray            # (N,4,4) float64 poses, p_world = T_world_body @ p_body
    t_ns: Optional[np.ndarray] = None   # (N,) int64 timestamps; None = untimed path (pair by index)
    name: str = ""                      # label for messages and plots (usually the file path)
    t_s: Optional[np.ndarray] = None    # (N,) float64 seconds as evo reads them from the file; None = from t_ns

    def __post_init__(self) -> None:
        T = np.asarray(self.T_world_body, dtype=np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4) or len(T) == 0:
            raise InputError(f"expected a non-empty (N,4,4) pose array, got shape {T.shape}", self.name or None)
        object.__setattr__(self, "T_world_body", T)
        if self.t_ns is not None:
            t = np.asarray(self.t_ns)
            if t.shape != (len(T),):
                raise InputError(f"{t.shape} timestamps for {len(T)} poses", self.name or None)
            object.__setattr__(self, "t_ns", t.astype(np.int64))
        if self.t_s is not None:
            s = np.asarray(self.t_s, dtype=np.float64)
            if self.t_ns is None or s.shape != (len(T),):
                raise InputError(f"{s.shape} float timestamps for {len(T)} poses"
                                 f"{'' if self.t_ns is not None else ' without t_ns'}", self.name or None)
            object.__setattr__(self, "t_s", s)

    def __len__(self) -> int:
        return len(self.T_world_body)

    @property
    def positions_xyz(self) -> np.ndarray:
        """(N,3) positions of the body in the world."""
        return self.T_world_body[:, :3, 3]

    @property
    def timed(self) -> bool:
        return self.t_ns is not None

    @property
    def seconds(self) -> Optional[np.ndarray]:
        """(N,) float64 timestamps as evo sees them: :attr:`t_s` when read from a file, else from ``t_ns``."""
        if self.t_ns is None:
            return None
        return self.t_s if self.t_s is not None else ns_to_s(self.t_ns)

    def subset(self, indices) -> "Trajectory":
        """The poses at ``indices`` (repeats allowed), timestamps of both kinds kept."""
        i = np.asarray(indices, dtype=np.int64)
        return Trajectory(self.T_world_body[i], None if self.t_ns is None else self.t_ns[i], self.name,
                          None if self.t_s is None else self.t_s[i])

    def to_evo(self):
        """evo ``PoseTrajectory3D`` (timestamps in seconds, :attr:`seconds`) or ``PosePath3D`` when untimed."""
        from evo.core.trajectory import PosePath3D, PoseTrajectory3D
        poses = [np.array(T) for T in self.T_world_body]
        if self.t_ns is None:
            return PosePath3D(poses_se3=poses, name=self.name or None)
        return PoseTrajectory3D(poses_se3=poses, timestamps=self.seconds.copy(), name=self.name or None)

    @classmethod
    def from_evo(cls, traj, name: str | None = None) -> "Trajectory":
        t_ns, T = from_evo(traj)
        t_s = None if t_ns is None else np.asarray(traj.timestamps, dtype=np.float64)
        return cls(T, t_ns, name if name is not None else (traj.name or ""), t_s)


# ------------------------------------------------------------------------------- evo boundary

def to_evo(t_ns: np.ndarray | None, T_world_body: np.ndarray, name: str | None = None):
    """Project arrays → evo ``PoseTrajectory3D`` (``t_ns`` given, stamps in seconds) or ``PosePath3D``."""
    from evo.core.trajectory import PosePath3D, PoseTrajectory3D
    poses = [np.array(T, dtype=np.float64) for T in np.asarray(T_world_body, dtype=np.float64)]
    if t_ns is None:
        return PosePath3D(poses_se3=poses, name=name)
    return PoseTrajectory3D(poses_se3=poses, timestamps=ns_to_s(t_ns), name=name)


def from_evo(traj) -> tuple[np.ndarray | None, np.ndarray]:
    """evo trajectory/path → (``t_ns`` int64 or None, ``T_world_body`` (N,4,4))."""
    T = np.stack([np.asarray(p, dtype=np.float64) for p in traj.poses_se3])
    stamps = getattr(traj, "timestamps", None)
    t_ns = None if stamps is None else s_to_ns(np.asarray(stamps, dtype=np.float64))
    return t_ns, T


def ns_to_s(t_ns: np.ndarray) -> np.ndarray:
    """int64 nanoseconds → float64 seconds (whole and fractional parts converted separately)."""
    t = np.asarray(t_ns, dtype=np.int64)
    return (t // 1_000_000_000).astype(np.float64) + (t % 1_000_000_000).astype(np.float64) * 1e-9


def s_to_ns(t_s: np.ndarray) -> np.ndarray:
    """float64 seconds → int64 nanoseconds (rounded; float seconds carry ~0.2 µs at Unix epochs)."""
    t = np.asarray(t_s, dtype=np.float64)
    whole = np.floor(t)
    return whole.astype(np.int64) * 1_000_000_000 + np.round((t - whole) * 1e9).astype(np.int64)


# ------------------------------------------------------------------------------------ reading

def detect_format(path: str | Path) -> str:
    """``euroc`` for a folder or a ``.csv``; otherwise ``tum`` (8 fields) or ``kitti`` (12 fields)."""
    path = Path(path)
    if path.is_dir() or path.suffix.lower() == ".csv":
        return "euroc"
    for _, fields in _rows(path):
        if len(fields) == 8:
            return "tum"
        if len(fields) == 12:
            return "kitti"
        raise InputError(f"cannot tell the format from a row of {len(fields)} fields "
                         "(tum has 8, kitti 12; use --format)", path)
    raise InputError("no pose rows", path)


def read_trajectory(path: str | Path, fmt: str | None = None) -> Trajectory:
    """Read a trajectory file in ``fmt`` (``tum``/``euroc``/``kitti``; None = :func:`detect_format`)."""
    path = Path(path)
    if not path.exists():
        raise InputError("does not exist", path)
    fmt = fmt or detect_format(path)
    if fmt == "tum":
        return read_tum(path)
    if fmt == "euroc":
        return read_euroc_groundtruth(path)
    if fmt == "kitti":
        return read_kitti_poses(path)
    raise InputError(f"unknown trajectory format '{fmt}' (one of {', '.join(FORMATS)})", path)


def read_tum(path: str | Path) -> Trajectory:
    """TUM file → timed :class:`Trajectory` (quaternion xyzw in the file)."""
    path = Path(path)
    t_ns, t_s, vals, lines = [], [], [], []
    for lineno, fields in _rows(path):
        if len(fields) != 8:
            raise InputError(f"line {lineno}: expected 8 fields (t tx ty tz qx qy qz qw), found {len(fields)}", path)
        t_ns.append(_seconds_text_to_ns(fields[0], path, lineno))
        t_s.append(float(fields[0]))                    # what evo reads (float(text))
        vals.append(_floats(fields[1:], path, lineno))
        lines.append(lineno)
    if not vals:
        raise InputError("no pose rows", path)
    v = np.array(vals)
    quat_wxyz = np.concatenate([v[:, 6:7], v[:, 3:6]], axis=1)
    return _make(path, np.array(t_ns, dtype=np.int64), v[:, :3], quat_wxyz, np.array(t_s), lines)


def read_euroc_groundtruth(path: str | Path) -> Trajectory:
    """EuRoC ``state_groundtruth_estimate0/data.csv`` (or a sequence / ``mav0`` folder) → Trajectory."""
    path = euroc_groundtruth_csv(path)
    t_ns, t_s, vals, lines = [], [], [], []
    fractional = None                                   # first row whose timestamp is not whole ns
    for lineno, fields in _rows(path):
        if len(fields) < 8:
            raise InputError(f"line {lineno}: expected at least 8 fields (t_ns px py pz qw qx qy qz), "
                             f"found {len(fields)}", path)
        try:
            t_ns.append(int(fields[0]))
        except ValueError:                              # evo reads float(text) as ns: so do we, rounded
            t_ns.append(_seconds_text_to_ns(fields[0], path, lineno, scale_digits=0))
            fractional = fractional or (lineno, fields[0])
        t_s.append(float(fields[0]))
        vals.append(_floats(fields[1:8], path, lineno))
        lines.append(lineno)
    if not vals:
        raise InputError("no pose rows", path)
    if fractional:
        log.warning("%s: line %d: timestamp '%s' is not whole nanoseconds; read as nanoseconds (as evo does), "
                    "rounded to the nearest ns", path, *fractional)
    v = np.array(vals)
    t_s_evo = np.divide(np.array(t_s), 1e9)             # evo: float(text) / 1e9
    return _make(path, np.array(t_ns, dtype=np.int64), v[:, :3], v[:, 3:7], t_s_evo, lines)


def euroc_groundtruth_csv(path: str | Path) -> Path:
    """Resolve a sequence folder, a ``mav0`` folder or the csv itself to the ground-truth csv."""
    path = Path(path)
    if path.is_dir():
        for cand in (path / EUROC_GT_CSV, path / EUROC_GT_CSV.relative_to("mav0")):
            if cand.is_file():
                return cand
        raise InputError(f"folder has no {EUROC_GT_CSV}", path)
    if not path.is_file():
        raise InputError("does not exist", path)
    return path


def read_kitti_poses(path: str | Path) -> Trajectory:
    """KITTI pose file (12 numbers a line) → untimed :class:`Trajectory`."""
    path = Path(path)
    rows = []
    for lineno, fields in _rows(path):
        if len(fields) != 12:
            raise InputError(f"line {lineno}: expected 12 fields (3×4 pose row by row), found {len(fields)}", path)
        rows.append(_floats(fields, path, lineno))
    if not rows:
        raise InputError("no pose rows", path)
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :] = np.array(rows).reshape(-1, 3, 4)
    return Trajectory(T, None, str(path))


def _rows(path: Path):
    """Yield (line number, fields) of the non-empty, non-comment lines of a text file."""
    if not path.is_file():
        raise InputError("does not exist" if not path.exists() else
                         "is a folder (only the euroc format reads folders)", path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError("is not a text file", path) from None
    first = True
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f for f in _SPLIT.split(line) if f]
        if first and not is_float(fields[0]):  # one header row such as "timestamp tx ty …"
            first = False
            continue
        first = False
        yield lineno, fields


def _floats(fields: list[str], path: Path, lineno: int) -> list[float]:
    try:
        vals = [float(f) for f in fields]
    except ValueError:
        bad = next(f for f in fields if not is_float(f))
        raise InputError(f"line {lineno}: '{bad}' is not a number", path) from None
    if not all(np.isfinite(vals)):
        raise InputError(f"line {lineno}: non-finite value", path)
    return vals


def _seconds_text_to_ns(text: str, path: Path, lineno: int, scale_digits: int = 9) -> int:
    """Decimal timestamp text → int ns, exactly from its digits (rounded half up past the last ns digit):
    in seconds (``scale_digits=9``) or in nanoseconds (``0``). Exponent notation goes through float."""
    m = _DECIMAL.match(text)
    if m and (m.group(2) or m.group(3)):
        sign = -1 if m.group(1) == "-" else 1
        whole = int(m.group(2) or 0)
        frac = (m.group(3) or "")[:scale_digits + 1].ljust(scale_digits + 1, "0")   # one extra digit: rounding
        ns = whole * 10 ** scale_digits + (int(frac) + 5) // 10
        return sign * ns
    try:                                                      # exponent notation: float precision
        value = float(text)
    except ValueError:
        raise InputError(f"line {lineno}: timestamp '{text}' is not a number", path) from None
    if not np.isfinite(value):
        raise InputError(f"line {lineno}: non-finite timestamp", path)
    if scale_digits == 0:
        return int(round(value))
    return int(s_to_ns(np.array([value]))[0])


def _make(path: Path, t_ns: np.ndarray, xyz: np.ndarray, quat_wxyz: np.ndarray, t_s: np.ndarray,
          lines: list[int]) -> Trajectory:
    from ldyno.data.sequence import quat_wxyz_to_matrix
    norms = np.linalg.norm(quat_wxyz, axis=1)
    bad = np.flatnonzero(norms < 1e-6)
    if len(bad):
        raise InputError(f"pose row {bad[0] + 1}: zero quaternion", path)
    _warn_time_order(path, t_ns, lines)
    T = np.tile(np.eye(4), (len(t_ns), 1, 1))
    T[:, :3, :3] = quat_wxyz_to_matrix(quat_wxyz)
    T[:, :3, 3] = xyz
    return Trajectory(T, t_ns, str(path), t_s)


def _warn_time_order(path: Path, t_ns: np.ndarray, lines: list[int]) -> None:
    """One warning line per kind (repeated / decreasing timestamps) naming the file and the first row.

    Such rows are kept, in file order, as evo keeps them; what evo's pairing then does with them is said."""
    d = np.diff(t_ns)
    for mask, what, then in (
            (d == 0, "repeats the timestamp of the row before",
             "kept, as evo does: its nearest-time pairing pairs both rows when this is the trajectory with fewer "
             "poses (the usual estimate), so the pose counts twice, and the nearer one otherwise"),
            (d < 0, "has a timestamp earlier than the row before",
             "kept in file order, as evo does (it neither sorts nor drops rows; pairing is by nearest time)")):
        k = np.flatnonzero(mask)
        if len(k):
            row = int(k[0]) + 1                         # 0-based index of the offending pose row
            more = f" ({len(k)} such rows)" if len(k) > 1 else ""
            log.warning("%s: line %d (pose row %d) %s%s; %s", path, lines[row], row + 1, what, more, then)


# ------------------------------------------------------------------------------------ writing

def format_tum(t_ns: np.ndarray, T_world_body: np.ndarray) -> str:
    """TUM text: ``<s>.<9 digits> tx ty tz qx qy qz qw`` one pose a line (exact nanoseconds)."""
    from ldyno.data.sequence import matrix_to_quat_wxyz
    t = np.asarray(t_ns, dtype=np.int64)
    T = np.asarray(T_world_body, dtype=np.float64)
    if t.ndim != 1 or T.shape != (len(t), 4, 4):
        raise ValueError(f"format_tum: t_ns {t.shape} and T_world_body {T.shape} do not match")
    q = matrix_to_quat_wxyz(T[:, :3, :3])
    lines = ["# timestamp_s tx ty tz qx qy qz qw"]
    for ti, Ti, qi in zip(t, T, q):
        sec, frac = divmod(int(ti), 1_000_000_000)
        p = Ti[:3, 3]
        lines.append(f"{sec}.{frac:09d} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} "
                     f"{qi[1]:.12f} {qi[2]:.12f} {qi[3]:.12f} {qi[0]:.12f}")
    return "\n".join(lines) + "\n"


def write_tum(path: str | Path, t_ns: np.ndarray, T_world_body: np.ndarray) -> Path:
    """Write a TUM trajectory file atomically (temporary name, then rename)."""
    path = Path(path)
    atomic_write_text(path, format_tum(t_ns, T_world_body))
    return path


def format_euroc_csv(t_ns: np.ndarray, T_world_body: np.ndarray) -> str:
    """EuRoC ground-truth style CSV: :data:`EUROC_CSV_HEADER` then ``t_ns,px,py,pz,qw,qx,qy,qz`` a line
    (the same digits as :func:`format_tum`, so both files hold the same poses)."""
    from ldyno.data.sequence import matrix_to_quat_wxyz
    t = np.asarray(t_ns, dtype=np.int64)
    T = np.asarray(T_world_body, dtype=np.float64)
    if t.ndim != 1 or T.shape != (len(t), 4, 4):
        raise ValueError(f"format_euroc_csv: t_ns {t.shape} and T_world_body {T.shape} do not match")
    q = matrix_to_quat_wxyz(T[:, :3, :3])
    lines = [EUROC_CSV_HEADER]
    for ti, Ti, qi in zip(t, T, q):
        p = Ti[:3, 3]
        lines.append(f"{int(ti)},{p[0]:.9f},{p[1]:.9f},{p[2]:.9f},{qi[0]:.12f},{qi[1]:.12f},{qi[2]:.12f},{qi[3]:.12f}")
    return "\n".join(lines) + "\n"


def write_euroc_csv(path: str | Path, t_ns: np.ndarray, T_world_body: np.ndarray) -> Path:
    """Write a EuRoC-style trajectory CSV atomically (evo: ``file_interface.read_euroc_csv_trajectory``)."""
    path = Path(path)
    atomic_write_text(path, format_euroc_csv(t_ns, T_world_body))
    return path


def write_trajectory_tum(path: str | Path, traj: Trajectory) -> Path:
    if traj.t_ns is None:
        raise InputError("an untimed pose path cannot be written as TUM", traj.name or None)
    return write_tum(path, traj.t_ns, traj.T_world_body)
