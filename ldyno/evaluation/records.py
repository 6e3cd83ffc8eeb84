"""``metrics.json`` records (one per ``run``; ``bench.json`` is a list of them): keys, checks, JSON, markdown.

A record is a flat ``dict`` holding at least every key of :data:`METRICS_KEYS` (DESIGN.md); a value
is ``None`` (JSON ``null``) where the figure cannot be known (no ground truth, no dynamic masks…).
Extra keys are allowed and kept.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ldyno.errors import InputError
from ldyno.outdir import atomic_write_text

METRICS_KEYS: tuple[str, ...] = (
    "dataset", "sequence", "detector", "mask", "keep_ratio", "backend", "frames", "alignment",
    "ate_rmse_m", "ate_mean_m", "ate_max_m", "rpe_trans_m", "rpe_rot_deg",
    "inliers_mean", "inliers_std", "outliers_mean", "outliers_std", "true_outlier_ratio",
    "dynamic_keypoint_ratio", "rot_err_median_deg", "reproj_error_px", "search_space_ratio",
    "frontend_ms_per_frame", "attention_ms_per_frame", "backend_ms_per_frame", "total_s",
    "tracking_failures",
)
# Keys of what the estimator did (DESIGN.md, after the list above): every new record has them (None where
# unknown), but a record written before they existed is still valid without them.
ESTIMATOR_KEYS: tuple[str, ...] = (
    "frames_skipped",   # frames in the run's range whose cam0 image did not decode and were skipped (None: imu)
)


def empty_record(**values: Any) -> dict:
    """A record with every key (:data:`METRICS_KEYS`, :data:`ESTIMATOR_KEYS`) set to None, then ``values``
    (unknown keys are kept as extras)."""
    rec = {k: None for k in METRICS_KEYS + ESTIMATOR_KEYS}
    rec.update(values)
    return rec


def validate_record(record: Mapping[str, Any], where: str | Path | None = None) -> dict:
    """Check ``record`` has every :data:`METRICS_KEYS` key (None allowed); return it as a plain dict."""
    if not isinstance(record, Mapping):
        raise InputError(f"a metrics record must be a JSON object, got {type(record).__name__}", where)
    missing = [k for k in METRICS_KEYS if k not in record]
    if missing:
        raise InputError(f"metrics record lacks key(s): {', '.join(missing)}", where)
    return dict(record)


def jsonable(value: Any) -> Any:
    """Plain JSON types: numpy scalars/arrays → Python, NaN/±inf → None, tuples → lists, Paths → str."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return [jsonable(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, Path):
        return str(value)
    return value


def dumps(obj: Any) -> str:
    """Strict JSON text (NaN → null, no ``NaN`` tokens), indented, with a final newline."""
    return json.dumps(jsonable(obj), indent=2, allow_nan=False) + "\n"


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as strict JSON atomically."""
    path = Path(path)
    atomic_write_text(path, dumps(obj))
    return path


def write_record(path: str | Path, record: Mapping[str, Any]) -> Path:
    """Validate and write one ``metrics.json`` record."""
    return write_json(path, validate_record(record))


def read_records(path: str | Path) -> list[dict]:
    """Read ``metrics.json`` (one object) or ``bench.json`` (a list) → validated records."""
    path = Path(path)
    if not path.is_file():
        raise InputError("does not exist", path)
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"malformed JSON: {exc}", path) from None
    items = data if isinstance(data, list) else [data]
    return [validate_record(r, path) for r in items]


def _cell(value: Any, digits: int) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (float, np.floating)):
        f = float(value)
        if not math.isfinite(f):
            return "–"
        if f != 0 and (abs(f) >= 1e6 or abs(f) < 10.0 ** -digits):
            return f"{f:.{digits}g}"                      # very large or small: significant digits
        text = f"{f:.{digits}f}"
        return text.rstrip("0").rstrip(".") if "." in text else text
    return str(value).replace("|", "\\|")


def markdown_table(records: Sequence[Mapping[str, Any]], columns: Iterable[str] | None = None,
                   digits: int = 3) -> str:
    """A GitHub markdown table, one row per record; ``columns`` default to :data:`METRICS_KEYS`.

    Numbers are rounded to ``digits`` decimals (trailing zeros dropped); None/NaN show as ``–``.
    """
    cols = list(columns) if columns is not None else list(METRICS_KEYS)
    head = "| " + " | ".join(cols) + " |"
    sep = "|" + "|".join("---" for _ in cols) + "|"
    rows = ["| " + " | ".join(_cell(r.get(c), digits) for c in cols) + " |" for r in records]
    return "\n".join([head, sep, *rows]) + "\n"
