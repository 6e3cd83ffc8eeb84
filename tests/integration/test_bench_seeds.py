"""``bench --seeds``: synthetic sequences rendered into a cache, medians and min–max over them, per-sequence rows."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import yaml

from ldyno.cli import main
from ldyno.errors import InputError
from ldyno.experiments.bench import parse_seeds, seed_distractors

MASKS = ("none", "learned", "random", "oracle")


@pytest.fixture(scope="module")
def bench_two(tmp_path_factory):
    base = tmp_path_factory.mktemp("bench_seeds")
    out, cache = base / "out", base / "cache"
    argv = ["bench", "--seeds", "300,301", "--seq-duration-s", "1.5", "--cache", str(cache), "--detectors", "orb",
            "--masks", ",".join(MASKS), "--backend", "vo", "--max-frames", "10", "--quiet"]
    assert main(argv + ["--out", str(out)]) == 0
    return out, cache, argv


def test_bench_seeds_renders_each_seed_once(bench_two, capsys):
    out, cache, argv = bench_two
    dirs = sorted(p for p in cache.iterdir() if p.is_dir())
    assert [d.name.split("-")[0] for d in dirs] == ["s300_d2_1.5s", "s301_d3_1.5s"]
    for d, seed in zip(dirs, (300, 301)):
        synth = yaml.safe_load((d / "synth.yaml").read_text())
        assert synth["seed"] == seed and synth["distractors"] == seed_distractors(seed) and synth["duration_s"] == 1.5
    stamp = [(d / "mav0" / "cam0" / "data.csv").stat().st_mtime_ns for d in dirs]
    assert main(argv + ["--out", str(out.parent / "again")]) == 0        # the cache is reused, not re-rendered
    assert [(d / "mav0" / "cam0" / "data.csv").stat().st_mtime_ns for d in dirs] == stamp
    again = json.loads((out.parent / "again" / "bench.json").read_text())
    first = json.loads((out / "bench.json").read_text())
    assert [r["inliers_mean"] for r in again] == [r["inliers_mean"] for r in first]   # same inputs, same figures
    capsys.readouterr()


def test_bench_seeds_medians_and_spread_come_from_the_per_sequence_rows(bench_two):
    out, _, _ = bench_two
    rows = json.loads((out / "bench.json").read_text())
    assert [(r["sequence"].split("-")[0], r["mask"]) for r in rows] == [
        (s, m) for s in ("s300_d2_1.5s", "s301_d3_1.5s") for m in MASKS]
    assert [r["mask_seeds"] for r in rows if r["mask"] == "random"] == ["0", "1"]   # a draw per sequence
    assert len(list(csv.DictReader((out / "bench.csv").open()))) == len(rows)
    summary = json.loads((out / "bench_summary.json").read_text())
    assert summary["spread"] == "min–max" and len(summary["sequences"]) == 2
    for cell in summary["cells"]:
        vals = [r[k] for r in rows if r["mask"] == cell["mask"] for k in ["inliers_mean"]]
        assert cell["sequences"] == 2
        assert cell["inliers_mean_median"] == pytest.approx(np.median(vals), rel=1e-12)
        assert (cell["inliers_mean_min"], cell["inliers_mean_max"]) == (min(vals), max(vals))
    assert len(list(csv.DictReader((out / "bench_summary.csv").open()))) == len(MASKS)
    by = {(r["sequence"], r["mask"]): r for r in rows}
    ratios = list(csv.DictReader((out / "bench_ratios.csv").open()))
    dyn = [r for r in ratios if r["figure"] == "dynamic_keypoint_ratio" and r["denominator"] == "random"]
    assert len(dyn) == 2
    for r in dyn:
        expect = by[(r["sequence"], "learned")]["dynamic_keypoint_ratio"] / by[(r["sequence"], "random")][
            "dynamic_keypoint_ratio"]
        assert float(r["ratio"]) == pytest.approx(expect, rel=1e-9)
    med = next(r for r in summary["ratios"] if r["figure"] == "dynamic_keypoint_ratio" and r["denominator"] == "random")
    assert med["median"] == pytest.approx(np.median([float(r["ratio"]) for r in dyn]), rel=1e-9)
    md = (out / "bench.md").read_text()
    assert "median [min–max] over 2 sequences" in md and "dynamic_keypoint_ratio ours / random" in md
    assert md.count("keypoints per frame pair (paper Table 2)") == 3     # summary + one per sequence


def test_parse_seeds_names_ranges_and_bad_input():
    from ldyno.splits import DEFAULT_TEST_SEEDS
    assert parse_seeds("test") == list(DEFAULT_TEST_SEEDS) and parse_seeds("300-302,310") == [300, 301, 302, 310]
    for bad in ("3-1", "x", "1,1", "-3", ""):
        with pytest.raises(InputError):
            parse_seeds(bad)


def test_bench_seeds_refuses_a_path(tmp_path, capsys):
    assert main(["bench", "--seeds", "300", "--dataset", "euroc", "--path", str(tmp_path), "--out",
                 str(tmp_path / "o")]) == 2
    assert "--seeds renders its own" in capsys.readouterr().err
