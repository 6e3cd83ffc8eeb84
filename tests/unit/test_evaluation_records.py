"""metrics.json records: the DESIGN.md key list, validation, strict JSON, markdown tables."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from ldyno.errors import InputError
from ldyno.evaluation.records import (METRICS_KEYS, dumps, empty_record, markdown_table, read_records,
                                      validate_record, write_json, write_record)

DESIGN = Path(__file__).resolve().parents[2] / ".." / "shared" / "DESIGN.md"


def test_keys_are_the_design_md_list():
    if not DESIGN.is_file():
        pytest.skip(f"{DESIGN} not found (shared docs absent)")
    text = DESIGN.read_text()
    block = text[text.index("`metrics.json` (one `run`) holds at least:"):]
    block = block[:block.index("(`null` where")]
    listed = re.findall(r"`?([a-z_]+)`?(?:,|`)", block.split("holds at least:")[1])
    assert tuple(listed) == METRICS_KEYS
    assert len(METRICS_KEYS) == 27 == len(set(METRICS_KEYS))


def test_validate_names_the_missing_keys(tmp_path: Path):
    rec = empty_record(dataset="euroc", frames=95)
    assert validate_record(rec) == rec
    del rec["ate_rmse_m"], rec["tracking_failures"]
    with pytest.raises(InputError, match="lacks key\\(s\\): ate_rmse_m, tracking_failures") as info:
        validate_record(rec, tmp_path / "metrics.json")
    assert info.value.path.endswith("metrics.json")
    with pytest.raises(InputError, match="JSON object"):
        validate_record([1, 2])


def test_json_is_strict_nan_becomes_null(tmp_path: Path):
    rec = empty_record(ate_rmse_m=np.float64(0.125), frames=np.int64(95), rpe_rot_deg=float("nan"),
                       total_s=float("inf"), extra=np.array([1.5, np.nan]), ok=np.bool_(True))
    text = dumps(rec)
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    assert back["ate_rmse_m"] == 0.125 and back["frames"] == 95 and back["ok"] is True
    assert back["rpe_rot_deg"] is None and back["total_s"] is None and back["extra"] == [1.5, None]
    path = write_record(tmp_path / "metrics.json", rec)
    assert read_records(path)[0]["ate_rmse_m"] == 0.125
    write_json(tmp_path / "bench.json", [rec, empty_record(dataset="x")])
    assert [r["dataset"] for r in read_records(tmp_path / "bench.json")] == [None, "x"]
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(InputError, match="malformed JSON"):
        read_records(tmp_path / "bad.json")
    with pytest.raises(InputError, match="lacks key"):
        write_record(tmp_path / "m2.json", {"dataset": "x"})
    assert not (tmp_path / "m2.json").exists()


def test_markdown_table_rows_match_records():
    recs = [empty_record(detector="orb", mask="none", ate_rmse_m=0.12345, frames=95),
            empty_record(detector="sift", mask="learned", ate_rmse_m=2.0, frames=95, keep_ratio=0.51)]
    md = markdown_table(recs, ["detector", "mask", "keep_ratio", "ate_rmse_m", "frames"])
    lines = md.strip().splitlines()
    assert lines[0] == "| detector | mask | keep_ratio | ate_rmse_m | frames |"
    assert lines[1] == "|---|---|---|---|---|"
    assert lines[2] == "| orb | none | – | 0.123 | 95 |"
    assert lines[3] == "| sift | learned | 0.51 | 2 | 95 |"
    full = markdown_table(recs).strip().splitlines()
    assert len(full) == 4 and full[0].count("|") == len(METRICS_KEYS) + 1
    assert markdown_table([{"a": 1e-7, "b": 2.5e7, "c": "x|y"}], ["a", "b", "c"]).splitlines()[2] == \
        "| 1e-07 | 2.5e+07 | x\\|y |"


def test_estimator_keys_default_to_null_and_are_optional_in_old_records():
    from ldyno.evaluation.records import ESTIMATOR_KEYS
    assert "frames_skipped" in ESTIMATOR_KEYS and not set(ESTIMATOR_KEYS) & set(METRICS_KEYS)
    rec = empty_record(frames=95)
    assert rec["frames_skipped"] is None
    if DESIGN.is_file():                                   # DESIGN.md lists it with what the estimator did
        assert "`frames_skipped`" in DESIGN.read_text()
    old = {k: v for k, v in rec.items() if k not in ESTIMATOR_KEYS}
    assert validate_record(old) == old                     # a record written before the key existed
