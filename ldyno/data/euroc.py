"""EuRoC ASL folder layout: reader (:func:`read_euroc`) and writer (:func:`write_euroc_skeleton`).

Layout (``SEQ/mav0/…``): ``cam0/data.csv`` + ``cam0/data/*.png`` + ``cam0/sensor.yaml``,
``imu0/data.csv`` + ``imu0/sensor.yaml``, ``state_groundtruth_estimate0/data.csv`` (+ yaml), and our
extras ``cam0/depth/<t_ns>.png`` (uint16 mm) and ``cam0/dynamic_mask/<t_ns>.png`` (uint8, 255 = moving).

Every problem with the input raises :class:`ldyno.errors.InputError` naming the file: missing
folder/file, malformed CSV (column count, non-numbers, NaN/inf), malformed YAML or missing/invalid
fields, duplicated or decreasing timestamps, IMU gaps longer than ``MAX_IMU_GAP_PERIODS`` sample
periods, cam0 ``data.csv`` rows naming files that do not exist. Image pixels are decoded lazily
(:meth:`ImageStream.load`), which raises InputError naming the image when it fails to decode or has
the wrong size.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import yaml

from ldyno.data.sequence import (CameraModel, GroundTruth, ImageStream, ImuData, ImuNoise, Sequence)
from ldyno.errors import InputError

MAX_IMU_GAP_PERIODS = 5  # an IMU gap longer than this many nominal sample periods is an error

IMU_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
              "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
CAM_HEADER = "#timestamp [ns],filename"
GT_HEADER = "#timestamp,p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z [],v_RS_R_x [m s^-1],v_RS_R_y [m s^-1],v_RS_R_z [m s^-1],b_w_RS_S_x [rad s^-1],b_w_RS_S_y [rad s^-1],b_w_RS_S_z [rad s^-1],b_a_RS_S_x [m s^-2],b_a_RS_S_y [m s^-2],b_a_RS_S_z [m s^-2]"


# ------------------------------------------------------------------------------------------ yaml

def read_text(path: Path) -> str:
    """Text of ``path``; InputError when it is missing or unreadable (never a raw OSError)."""
    if not path.is_file():
        raise InputError("file does not exist", path)
    try:
        return path.read_text(errors="replace")
    except OSError as exc:
        raise InputError(f"cannot read file ({exc.strerror or exc})", path) from None


def read_sensor_yaml(path: Path) -> dict:
    """Parse an EuRoC/OpenCV ``sensor.yaml`` (its ``%YAML:1.0`` line is dropped; PyYAML rejects it)."""
    text = read_text(path)
    text = re.sub(r"^%YAML:1\.0\s*$", "", text, count=1, flags=re.M)
    text = text.replace("!!opencv-matrix", "")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(f"malformed YAML ({str(exc).splitlines()[0]})", path) from None
    if not isinstance(data, dict):
        raise InputError("malformed YAML (top level is not a mapping)", path)
    return data


def _matrix(data: dict, key: str, path: Path, shape=(4, 4)) -> np.ndarray:
    """``data[key]`` (an OpenCV matrix node ``{rows, cols, data}`` or a plain list) as a float array."""
    node = data.get(key)
    if node is None:
        raise InputError(f"missing '{key}'", path)
    values = node.get("data") if isinstance(node, dict) else node
    try:
        arr = np.asarray(values, dtype=np.float64).reshape(shape)
    except (TypeError, ValueError):
        raise InputError(f"'{key}' is not a {shape[0]}x{shape[1]} matrix", path) from None
    if not np.all(np.isfinite(arr)):
        raise InputError(f"'{key}' holds NaN/inf", path)
    return arr


def check_rigid(T: np.ndarray, what: str, path: Path, tol: float = 1e-4) -> np.ndarray:
    """Reject a 4×4 that is not a rigid transform (rotation block orthonormal within ``tol``, det +1,
    last row 0 0 0 1); return it unchanged."""
    R = T[:3, :3]
    if (np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9 or np.abs(R @ R.T - np.eye(3)).max() > tol
            or np.linalg.det(R) < 0):
        raise InputError(f"'{what}' is not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)", path)
    return T


def _number(data: dict, key: str, path: Path, *, positive: bool = False) -> float:
    if key not in data:
        raise InputError(f"missing '{key}'", path)
    value = data[key]
    try:
        if isinstance(value, bool):
            raise TypeError
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"'{key}' is not a number: {value!r}", path) from None
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        kind = "positive" if positive else "non-negative"
        raise InputError(f"'{key}' must be a finite {kind} number, got {v}", path)
    return v


def _numbers(data: dict, key: str, path: Path, n: int) -> np.ndarray:
    if key not in data:
        raise InputError(f"missing '{key}'", path)
    try:
        arr = np.asarray(data[key], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"'{key}' is not a list of numbers: {data[key]!r}", path) from None
    if len(arr) != n or not np.all(np.isfinite(arr)):
        raise InputError(f"'{key}' must hold {n} finite numbers, got {data[key]!r}", path)
    return arr


DISTORTION_MODELS = {  # sensor.yaml spelling → CameraModel.distortion_model
    "radial-tangential": "radtan", "radtan": "radtan", "plumb_bob": "radtan",
    "equidistant": "equidistant", "fisheye": "equidistant", "kannala-brandt": "equidistant",
    "none": "none",
}


def camera_intrinsics(data: dict, path: Path, *, where: str = "", coeffs_key: str = "distortion_coefficients",
                      model_names: str = "radial-tangential, equidistant or none"):
    """(width, height, K 3×3, distortion model, coefficients (4,)) of a camera section: ``camera_model`` (pinhole
    only), ``intrinsics`` [fu, fv, cu, cv], ``resolution`` [w, h], ``distortion_model`` and ``coeffs_key``.
    ``where`` prefixes the error messages (e.g. ``"cam0: "``); ``model_names`` lists the accepted models there."""
    camera_model = str(data.get("camera_model", "pinhole")).lower()
    if camera_model != "pinhole":
        raise InputError(f"{where}unsupported camera_model '{camera_model}' (only pinhole)", path)
    fx, fy, cx, cy = _numbers(data, "intrinsics", path, 4)
    if fx <= 0 or fy <= 0:
        raise InputError(f"{where}'intrinsics' focal lengths must be positive, got fu={fx}, fv={fy}", path)
    res = _numbers(data, "resolution", path, 2)
    if np.any(res != np.round(res)) or np.any(res < 1):
        raise InputError(f"{where}'resolution' must be two positive integers, got {data['resolution']!r}", path)
    raw_model = str(data.get("distortion_model", "none")).lower()
    model = DISTORTION_MODELS.get(raw_model)
    if model is None:
        raise InputError(f"{where}unsupported distortion_model '{raw_model}' ({model_names})", path)
    dist = np.zeros(4) if model == "none" else _numbers(data, coeffs_key, path, 4)
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    return int(res[0]), int(res[1]), K, model, dist


def read_camera_yaml(path: Path) -> CameraModel:
    """cam0 ``sensor.yaml`` → :class:`CameraModel`: ``T_BS`` (= ``T_body_cam``), ``rate_hz``,
    ``resolution`` [w, h], ``camera_model`` (pinhole only), ``intrinsics`` [fu, fv, cu, cv],
    ``distortion_model`` (radial-tangential k1 k2 p1 p2 | equidistant k1..k4 | none) and
    ``distortion_coefficients``."""
    data = read_sensor_yaml(path)
    width, height, K, model, dist = camera_intrinsics(data, path)
    T = check_rigid(_matrix(data, "T_BS", path), "T_BS", path)
    return CameraModel(width=width, height=height, K=K, distortion_model=model, distortion=dist,
                       T_body_cam=T, rate_hz=_number(data, "rate_hz", path, positive=True))


def read_imu_yaml(path: Path) -> tuple[ImuNoise, float, np.ndarray]:
    """imu0 ``sensor.yaml`` → (noise densities and random walks, ``rate_hz``, ``T_BS`` = ``T_body_imu``)."""
    data = read_sensor_yaml(path)
    noise = ImuNoise(
        gyro_noise_density=_number(data, "gyroscope_noise_density", path),
        gyro_random_walk=_number(data, "gyroscope_random_walk", path),
        accel_noise_density=_number(data, "accelerometer_noise_density", path),
        accel_random_walk=_number(data, "accelerometer_random_walk", path),
    )
    T = check_rigid(_matrix(data, "T_BS", path), "T_BS", path)
    return noise, _number(data, "rate_hz", path, positive=True), T


# ------------------------------------------------------------------------------------------- csv

def _data_lines(path: Path):
    """Yield (line number, [stripped fields]) of every non-empty, non-comment line of a CSV file."""
    for lineno, line in enumerate(read_text(path).splitlines(), 1):
        line = line.strip()
        if line and not line.startswith("#"):
            yield lineno, [p.strip() for p in line.split(",")]


_INT64_MAX = 2**63 - 1


def _timestamp(text: str, lineno: int, path: Path) -> int:
    """A decimal integer nanosecond timestamp (digits only, optional sign) or InputError."""
    body = text[1:] if text[:1] in "+-" else text
    if not body.isdigit():  # rejects '', '1.5e9', 'nan', '1_000'
        raise InputError(f"line {lineno}: timestamp is not an integer number of nanoseconds: {text!r}", path)
    v = int(text)
    if abs(v) > _INT64_MAX:
        raise InputError(f"line {lineno}: timestamp {text} does not fit in int64", path)
    return v


def read_csv_table(path: Path, ncols: int, *, min_rows: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Read an EuRoC CSV of ``ncols`` numeric columns → (t_ns int64 (N,), values float64 (N, ncols-1)).

    Rejects wrong column counts, non-numbers, NaN/inf, too few rows, and timestamps that are not
    strictly increasing (messages name the file line).
    """
    times: list[int] = []
    rows: list[list[float]] = []
    linenos: list[int] = []
    for lineno, parts in _data_lines(path):
        if len(parts) != ncols:
            raise InputError(f"line {lineno}: expected {ncols} columns, got {len(parts)}", path)
        times.append(_timestamp(parts[0], lineno, path))
        try:
            vals = [float(p) for p in parts[1:]]
        except ValueError:
            bad = next(p for p in parts[1:] if not is_float(p))
            raise InputError(f"line {lineno}: not a number: {bad[:40]!r}", path) from None
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"line {lineno}: NaN or inf value", path)
        rows.append(vals)
        linenos.append(lineno)
    if len(times) < min_rows:
        raise InputError(f"has {len(times)} data rows, need at least {min_rows}", path)
    t = np.asarray(times, dtype=np.int64)
    check_increasing(t, path, np.asarray(linenos))
    return t, np.asarray(rows, dtype=np.float64).reshape(len(t), ncols - 1)


def is_float(text: str) -> bool:
    """True if ``text`` parses as a float (used to name the offending field of a malformed row)."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def check_increasing(t_ns: np.ndarray, path: Path, linenos: np.ndarray | None = None) -> None:
    """InputError naming the first duplicated or decreasing timestamp (by file line when ``linenos`` given)."""
    d = np.diff(t_ns)
    bad = np.flatnonzero(d <= 0)
    if len(bad):
        i = int(bad[0])
        what = "duplicated" if d[i] == 0 else "decreasing"
        where = f"line {int(linenos[i + 1])}" if linenos is not None else f"row {i + 2}"
        raise InputError(f"{where}: timestamps not strictly increasing ({what}: {t_ns[i]} then {t_ns[i + 1]})", path)


def check_imu_gaps(t_ns: np.ndarray, rate_hz: float, path: Path) -> None:
    """InputError at the first gap longer than ``MAX_IMU_GAP_PERIODS`` nominal sample periods."""
    if rate_hz <= 0 or len(t_ns) < 2:
        return
    period_ns = 1e9 / rate_hz
    d = np.diff(t_ns)
    bad = np.flatnonzero(d > MAX_IMU_GAP_PERIODS * period_ns)
    if len(bad):
        i = int(bad[0])
        raise InputError(f"IMU gap of {d[i] / 1e6:.1f} ms after t={t_ns[i]} ns (more than {MAX_IMU_GAP_PERIODS} "
                         f"sample periods of {period_ns / 1e6:.3g} ms)", path)


# ---------------------------------------------------------------------------------------- reader

def read_euroc(path: str | Path, *, dataset: str = "euroc") -> Sequence:
    """Read an EuRoC ASL sequence folder (``path`` holds ``mav0/``; ``path`` = ``mav0`` works too).

    ``imu0`` is required; ``cam0`` and ``state_groundtruth_estimate0`` are optional (None when absent),
    but a folder that is present must be complete.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("folder does not exist", path)
    if not path.is_dir():
        raise InputError("is not a folder (expected an EuRoC sequence folder holding mav0/)", path)
    mav0 = path / "mav0" if (path / "mav0").is_dir() else path
    if not (mav0 / "imu0").is_dir():
        raise InputError("not an EuRoC sequence: no mav0/imu0 folder (expected SEQ/mav0/{imu0,cam0,…})", path)

    imu_dir = mav0 / "imu0"
    noise, imu_rate, T_body_imu = read_imu_yaml(imu_dir / "sensor.yaml")
    t_imu, vals = read_csv_table(imu_dir / "data.csv", 7, min_rows=2)
    check_imu_gaps(t_imu, imu_rate, imu_dir / "data.csv")
    imu = ImuData(t_ns=t_imu, gyro_rad_s=vals[:, 0:3].copy(), accel_m_s2=vals[:, 3:6].copy(),
                  noise=noise, rate_hz=imu_rate, T_body_imu=T_body_imu)

    camera = images = None
    cam_dir = mav0 / "cam0"
    if cam_dir.is_dir():  # optional: IMU-only folders have no cam0
        camera = read_camera_yaml(cam_dir / "sensor.yaml")
        images = _read_cam_csv(cam_dir, camera)

    gt = None
    gt_dir = mav0 / "state_groundtruth_estimate0"
    if gt_dir.is_dir():
        gt = _read_groundtruth_csv(gt_dir / "data.csv")
    name = path.resolve().name
    return Sequence(name=path.resolve().parent.name if name == "mav0" else name, dataset=dataset,
                    path=path, imu=imu, camera=camera, images=images, groundtruth=gt)


def _read_groundtruth_csv(csv: Path) -> GroundTruth:
    """``state_groundtruth_estimate0/data.csv``: t, p xyz, q wxyz, v xyz, gyro bias xyz, accel bias xyz."""
    t_gt, g = read_csv_table(csv, 17)
    q = g[:, 3:7]
    norms = np.linalg.norm(q, axis=1)
    if np.any(norms < 1e-6):
        raise InputError(f"data row {int(np.argmin(norms)) + 1}: zero quaternion", csv)
    return GroundTruth(t_ns=t_gt, positions_xyz=g[:, 0:3].copy(), quat_wxyz=q / norms[:, None],
                       velocity_m_s=g[:, 7:10].copy(), gyro_bias=g[:, 10:13].copy(), accel_bias=g[:, 13:16].copy())


def _read_cam_csv(cam_dir: Path, camera: CameraModel) -> ImageStream:
    """``cam0/data.csv`` (timestamp, file name under ``cam0/data/``) → lazy :class:`ImageStream`.

    Every named file must exist (checked here, cheaply); pixels are decoded only on ``load``.
    Extras ``cam0/depth/<t_ns>.png`` and ``cam0/dynamic_mask/<t_ns>.png`` are attached when their
    folder exists (frames without a file get None).
    """
    csv = cam_dir / "data.csv"
    times: list[int] = []
    names: list[str] = []
    linenos: list[int] = []
    for lineno, parts in _data_lines(csv):
        if len(parts) != 2:
            raise InputError(f"line {lineno}: expected 2 columns (timestamp,filename), got {len(parts)}", csv)
        times.append(_timestamp(parts[0], lineno, csv))
        if not parts[1]:
            raise InputError(f"line {lineno}: empty file name", csv)
        names.append(parts[1])
        linenos.append(lineno)
    if not times:
        raise InputError("has no frames", csv)
    t = np.asarray(times, dtype=np.int64)
    check_increasing(t, csv, np.asarray(linenos))
    paths = tuple(cam_dir / "data" / n for n in names)
    missing = [i for i, p in enumerate(paths) if not p.is_file()]
    if missing:
        i = missing[0]
        more = f" ({len(missing) - 1} more missing)" if len(missing) > 1 else ""
        raise InputError(f"line {linenos[i]}: image file {paths[i]} does not exist{more}", csv)
    depth = _extras(cam_dir / "depth", t)
    dyn = _extras(cam_dir / "dynamic_mask", t)
    return ImageStream(t_ns=t, paths=paths, width=camera.width, height=camera.height,
                       depth_paths=depth, dynamic_mask_paths=dyn)


def _extras(folder: Path, t: np.ndarray):
    if not folder.is_dir():
        return None
    return tuple((folder / image_name(ti)) if (folder / image_name(ti)).is_file() else None for ti in t)


# ---------------------------------------------------------------------------------------- writer

def _yaml_matrix(T: np.ndarray) -> str:
    vals = [f"{v:.12g}" for v in np.asarray(T, float).reshape(-1)]
    rows = [", ".join(vals[i:i + 4]) for i in range(0, 16, 4)]
    return "  cols: 4\n  rows: 4\n  data: [" + ",\n         ".join(rows) + "]\n"


def write_camera_yaml(path: Path, camera: CameraModel, comment: str = "ldyno-vio cam0") -> None:
    fx, fy, cx, cy = camera.K[0, 0], camera.K[1, 1], camera.K[0, 2], camera.K[1, 2]
    model = {"radtan": "radial-tangential", "equidistant": "equidistant", "none": "none"}[camera.distortion_model]
    d = ", ".join(f"{v:.12g}" for v in camera.distortion)
    path.write_text(
        "%YAML:1.0\nsensor_type: camera\n"
        f"comment: {comment}\n\nT_BS:\n{_yaml_matrix(camera.T_body_cam)}\n"
        f"rate_hz: {camera.rate_hz:g}\nresolution: [{camera.width}, {camera.height}]\n"
        f"camera_model: pinhole\nintrinsics: [{fx:.12g}, {fy:.12g}, {cx:.12g}, {cy:.12g}]\n"
        f"distortion_model: {model}\ndistortion_coefficients: [{d}]\n")


def write_imu_yaml(path: Path, imu: ImuData, comment: str = "ldyno-vio imu0") -> None:
    n = imu.noise
    path.write_text(
        "%YAML:1.0\nsensor_type: imu\n"
        f"comment: {comment}\n\nT_BS:\n{_yaml_matrix(imu.T_body_imu)}\nrate_hz: {imu.rate_hz:g}\n\n"
        f"gyroscope_noise_density: {n.gyro_noise_density:.6e}\n"
        f"gyroscope_random_walk: {n.gyro_random_walk:.6e}\n"
        f"accelerometer_noise_density: {n.accel_noise_density:.6e}\n"
        f"accelerometer_random_walk: {n.accel_random_walk:.6e}\n")


def write_imu_csv(path: Path, imu: ImuData) -> None:
    data = np.concatenate([imu.gyro_rad_s, imu.accel_m_s2], axis=1)
    lines = [IMU_HEADER] + [f"{int(t)}," + ",".join(f"{v:.17g}" for v in row) for t, row in zip(imu.t_ns, data)]
    path.write_text("\n".join(lines) + "\n")


def write_groundtruth_csv(path: Path, gt: GroundTruth) -> None:
    data = np.concatenate([gt.positions_xyz, gt.quat_wxyz, gt.velocity_m_s, gt.gyro_bias, gt.accel_bias], axis=1)
    lines = [GT_HEADER] + [f"{int(t)}," + ",".join(f"{v:.17g}" for v in row) for t, row in zip(gt.t_ns, data)]
    path.write_text("\n".join(lines) + "\n")


def write_euroc_skeleton(root: Path, imu: ImuData, camera: CameraModel | None, cam_t_ns: np.ndarray | None,
                         groundtruth: GroundTruth | None) -> Path:
    """Write everything but the image pixels under ``root/mav0`` and return the cam0 folder.

    Images go to ``cam0/data/<t_ns>.png`` (and extras to ``cam0/depth``, ``cam0/dynamic_mask``),
    written by the caller, e.g. frame by frame while rendering (see :func:`image_name`).
    """
    mav0 = root / "mav0"
    (mav0 / "imu0").mkdir(parents=True, exist_ok=True)
    write_imu_yaml(mav0 / "imu0" / "sensor.yaml", imu)
    write_imu_csv(mav0 / "imu0" / "data.csv", imu)
    (mav0 / "body.yaml").write_text("%YAML:1.0\ncomment: ldyno-vio sequence\n")
    cam_dir = mav0 / "cam0"
    if camera is not None and cam_t_ns is not None:
        (cam_dir / "data").mkdir(parents=True, exist_ok=True)
        write_camera_yaml(cam_dir / "sensor.yaml", camera)
        lines = [CAM_HEADER] + [f"{int(t)},{image_name(t)}" for t in cam_t_ns]
        (cam_dir / "data.csv").write_text("\n".join(lines) + "\n")
    if groundtruth is not None:
        gdir = mav0 / "state_groundtruth_estimate0"
        gdir.mkdir(parents=True, exist_ok=True)
        write_groundtruth_csv(gdir / "data.csv", groundtruth)
        (gdir / "sensor.yaml").write_text(
            "%YAML:1.0\nsensor_type: visual-inertial\ncomment: ground truth\n\nT_BS:\n" + _yaml_matrix(np.eye(4)))
    return cam_dir


def image_name(t_ns: int) -> str:
    return f"{int(t_ns)}.png"
