"""``run --viz``: the ``.rrd`` it writes, read back with rerun's own Python API (rerun.chunk.RrdReader), against
the run's own files (metrics.json, trajectory.tum) and the sequence's images."""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest

from ldyno.cli import main
from ldyno.evaluation import viewer

FRAMES = 12


def _read_rrd(path: Path) -> dict:
    """(entity path, static) → {column: list of values} over all its chunks, rows sorted by frame."""
    from rerun.chunk import RrdReader
    cols: dict = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream():
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            if name != "rerun.controls.RowId":
                cols[(chunk.entity_path, chunk.is_static)][name].extend(rb.column(name).to_pylist())
    out = {}
    for key, c in cols.items():
        if "frame" in c:
            order = np.argsort(c["frame"], kind="stable")
            c = {name: [vals[i] for i in order] for name, vals in c.items()}
        out[key] = dict(c)
    return out


@pytest.fixture(scope="module")
def viz_run(euroc_micro, tmp_path_factory):
    pytest.importorskip("rerun", reason="rerun-sdk not installed (pip install 'ldyno-vio[viz]')")
    out = tmp_path_factory.mktemp("viz") / "run"
    rc = main(["run", "--dataset", "euroc", "--path", str(euroc_micro), "--max-frames", str(FRAMES), "--viz",
               "--quiet", "--out", str(out)])
    assert rc == 0
    return out, _read_rrd(out / "run.rrd"), json.loads((out / "metrics.json").read_text())


def test_rrd_holds_the_entities_it_promises(viz_run):
    _, rrd, _ = viz_run
    timed = {e for e, static in rrd if not static}
    assert timed == {"/world/estimate/body", "/camera/image", "/camera/attention", "/camera/keypoints/kept",
                     "/camera/keypoints/dropped", "/series/inliers", "/series/parallax_px",
                     "/series/visual_factor", "/series/backend_ms"}
    assert {("/world/estimate", True), ("/world/groundtruth", True), ("/camera", True)} <= set(rrd)
    for entity in ("/world/estimate/body", "/camera/image", "/camera/attention", "/camera/keypoints/kept"):
        assert rrd[(entity, False)]["frame"] == list(range(FRAMES)), entity   # one row per frame


def test_trajectories_are_the_scored_ones(viz_run):
    """One point per frame; the estimate is aligned as scored: its distance to the ground truth has evo's RMSE."""
    out, rrd, metrics = viz_run
    est = np.asarray(rrd[("/world/estimate", True)]["LineStrips3D:strips"][0][0])
    gt = np.asarray(rrd[("/world/groundtruth", True)]["LineStrips3D:strips"][0][0])
    assert est.shape == gt.shape == (FRAMES, 3)
    rmse = float(np.sqrt(np.mean(np.sum((est - gt) ** 2, axis=1))))
    assert rmse == pytest.approx(metrics["ate_rmse_m"], abs=2e-6)        # float32 positions in the file
    gt_tum = np.loadtxt(out / "groundtruth.tum")
    np.testing.assert_allclose(gt, gt_tum[:, 1:4], atol=1e-6)
    body = np.asarray([t[0] for t in rrd[("/world/estimate/body", False)]["Transform3D:translation"]])
    np.testing.assert_allclose(body, est, atol=1e-6)                     # the current pose walks the path
    R = np.asarray([m[0] for m in rrd[("/world/estimate/body", False)]["Transform3D:mat3x3"]]).reshape(-1, 3, 3)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)


def test_series_have_one_value_per_frame_pair_and_match_the_metrics(viz_run):
    _, rrd, metrics = viz_run
    pairs = list(range(1, FRAMES))
    measured = [j for j in pairs if j % metrics["pair_figures_every"] == 0]    # run's default: every 4th pair
    assert metrics["pair_figures_every"] == 4 and measured == [4, 8]
    values = {}
    for name in viewer.SERIES:
        col = rrd[(f"/series/{name}", False)]
        values[name] = np.asarray([v[0] for v in col["Scalars:scalars"]])
        if name != "parallax_px":
            assert col["frame"] == (measured if name == "inliers" else pairs), name
    assert metrics["two_view_results"] == len(measured)
    assert values["inliers"].mean() == pytest.approx(metrics["inliers_mean"], rel=1e-12)
    assert np.median(values["backend_ms"]) == pytest.approx(metrics["backend_ms_per_frame"], rel=1e-12)
    assert set(values["visual_factor"]) <= {0.0, 1.0}
    assert np.sum(values["visual_factor"] == 0) == metrics["tracking_failures"]
    assert np.all(values["parallax_px"] >= 0) and len(values["parallax_px"]) <= FRAMES - 1


def _segmentation(row_buffer, row_format) -> np.ndarray:
    fmt = row_format[0]
    return np.asarray(row_buffer[0], np.uint8).reshape(fmt["height"], fmt["width"])


def test_frame_image_overlay_and_keypoints(viz_run, euroc_micro):
    from ldyno.data import open_sequence
    _, rrd, metrics = viz_run
    seq = open_sequence("euroc", euroc_micro)
    img = rrd[("/camera/image", False)]
    att = rrd[("/camera/attention", False)]
    kept = rrd[("/camera/keypoints/kept", False)]["Points2D:positions"]
    dropped = rrd[("/camera/keypoints/dropped", False)]["Points2D:positions"]
    kept_fraction = []
    for j in range(FRAMES):
        assert img["EncodedImage:media_type"][j] == ["image/jpeg"]
        decoded = cv2.imdecode(np.asarray(img["EncodedImage:blob"][j][0], np.uint8), cv2.IMREAD_GRAYSCALE)
        assert np.mean(np.abs(decoded.astype(float) - seq.images.load(j))) < 3.0   # JPEG of the real frame
        classes = _segmentation(att["SegmentationImage:buffer"][j], att["SegmentationImage:format"][j])
        keep = classes > viewer.ATTENTION_BINS            # learned mask: 1+bin dropped, 1+bin+B kept
        assert classes.min() >= 1
        kept_fraction.append(keep.mean())
        k, d = np.asarray(kept[j]), np.asarray(dropped[j])
        assert len(k) > 100 and len(d) > 100
        for pts, want in ((k, True), (d, False)):
            r = np.clip(np.rint(pts[:, 1]).astype(int), 0, keep.shape[0] - 1)
            c = np.clip(np.rint(pts[:, 0]).astype(int), 0, keep.shape[1] - 1)
            assert np.all(keep[r, c] == want)
    assert np.mean(kept_fraction) == pytest.approx(metrics["search_space_ratio"], abs=1e-12)


def test_viz_is_an_output_not_a_setting(viz_run, euroc_micro, tmp_path):
    """The same run without --viz: the same trajectory and config bytes, no run.rrd."""
    out, _, _ = viz_run
    plain = tmp_path / "plain"
    assert main(["run", "--dataset", "euroc", "--path", str(euroc_micro), "--max-frames", str(FRAMES), "--quiet",
                 "--out", str(plain)]) == 0
    for name in ("trajectory.tum", "config.yaml"):
        assert (plain / name).read_bytes() == (out / name).read_bytes(), name
    assert not (plain / viewer.RRD_NAME).exists()


def test_viz_without_rerun_is_one_error_line(euroc_micro, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)        # `import rerun` raises ImportError
    out = tmp_path / "run"
    rc = main(["run", "--dataset", "euroc", "--path", str(euroc_micro), "--max-frames", "3", "--viz", "--quiet",
               "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err[-1].startswith("error: ") and "pip install 'ldyno-vio[viz]'" in err[-1]
    assert not out.exists()
