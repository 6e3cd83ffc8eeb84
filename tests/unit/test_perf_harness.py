"""scripts/bench's harness (ldyno.experiments.perf): the JSON schema of a tiny --quick run, never timings."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

TOP_KEYS = ("render_fps", "attention_ms_1thread", "attention_ms_all_threads", "backend_ms", "e2e_fps_synthetic",
            "e2e_fps_euroc", "train_samples_per_s")
FRONT_KEYS = ("full", "masked", "ratio", "detect_full", "detect_masked", "detect_ratio", "keypoints_full",
              "keypoints_masked", "mask_kept_ratio")


def _positive(v) -> bool:
    return isinstance(v, float) and math.isfinite(v) and v > 0


@pytest.fixture(scope="module")
def quick_json(tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("perf")
    out = tmp / "perf.json"
    proc = subprocess.run([sys.executable, "-m", "ldyno.experiments.perf", "--quick", "--width", "192", "--height",
                           "120", "--synthetic-s", "1.5", "--detectors", "orb,fast", "--no-memory",
                           "--cache", str(tmp / "cache"), "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "frontend ms/frame" in proc.stdout and f"wrote {out}" in proc.stdout
    return json.loads(out.read_text())


def test_quick_json_has_every_contract_key_with_min_max(quick_json):
    r = quick_json
    assert r["quick"] is True
    for key in TOP_KEYS:
        assert key in r and f"{key}_min" in r and f"{key}_max" in r, key
    for key in ("render_fps", "attention_ms_1thread", "attention_ms_all_threads", "backend_ms",
                "e2e_fps_synthetic", "train_samples_per_s"):
        assert _positive(r[key]), (key, r[key])
        assert r[f"{key}_min"] <= r[key] <= r[f"{key}_max"], key
    # no --euroc: the EuRoC figure is null and a note says why
    assert r["e2e_fps_euroc"] is None and any("--euroc" in n for n in r["notes"])
    assert "peak_rss_mb_run" in r and "peak_rss_mb_train" in r     # --no-memory: present, null
    assert r["e2e_fps_synthetic_frames"] == 31                      # 1.5 s at 20 Hz: frames at 0, 50, …, 1500 ms


def test_quick_json_frontend_and_machine(quick_json):
    r = quick_json
    assert set(r["frontend_ms"]) == {"orb", "fast"}
    for name, d in r["frontend_ms"].items():
        for key in FRONT_KEYS:
            assert _positive(d[key]), (name, key, d[key])
        assert 0 < d["keypoints_masked"] <= d["keypoints_full"]     # the fixed budget: at most the full count
        assert abs(d["mask_kept_ratio"] - 0.51) < 0.05
        assert d["ratio_min"] <= d["ratio"] <= d["ratio_max"]
    m = r["machine"]
    assert m["cores"] == os.cpu_count() and m["torch_threads"] >= 1 and isinstance(m["cpu_model"], str)
    assert len(m["loadavg_start"]) == 3 and len(m["loadavg_end"]) == 3


def test_child_peak_rss_is_the_childs_own(tmp_path):
    """VmHWM of a fresh `ldyno-vio --help`-sized process: far below this (torch-loaded) test process's."""
    from ldyno.experiments.perf import child_peak_rss_mb
    peak, wall, err = child_peak_rss_mb(["info", "--dataset", "euroc", "--path", str(tmp_path / "missing")])
    assert peak is not None and 5 < peak < 1000 and wall > 0
    assert "error:" in err                                          # the failing command's stderr comes back


def test_e2e_replay_reports_fps_p99_and_the_first_and_last_frames(euroc_micro, tmp_path):
    """bench_e2e_replay on a 2 s replay (41 frames): every frame timed, the percentiles ordered, the ATE scored."""
    from ldyno.data.synthetic.replay import ReplayConfig, generate_replay
    from ldyno.experiments.perf import PerfConfig, bench_e2e_replay, checkpoint_for
    path = generate_replay(ReplayConfig(source=str(euroc_micro), duration_s=2.0), tmp_path / "rp", progress=False)
    ckpt, _ = checkpoint_for(PerfConfig(), tmp_path)
    r = bench_e2e_replay(PerfConfig(replay=str(path)), path, ckpt)
    assert r["e2e_replay_frames"] == 41
    assert abs(r["e2e_fps_replay"] - 41 / r["e2e_replay_s"]) < 1e-9
    assert 0 < r["backend_ms_replay"] <= r["backend_ms_p99_replay"] <= r["backend_ms_max_replay"]
    assert r["backend_ms_first500"] == r["backend_ms_last500"]          # fewer than 500 frames: the same ones
    assert r["smoother_resets_replay"] == 0
    assert 0 < r["ate_rmse_m_replay"] < 0.05                            # the still start: millimetres
