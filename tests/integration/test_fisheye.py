"""Fisheye (equidistant / Kannala–Brandt) end to end: ``synth --camera equidistant`` writes a TUM-VI-style ASL
folder, it reads as EuRoC, and ``run`` (VIO backend) tracks it with the full image and with the learned mask."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ldyno.cli import main
from ldyno.data import open_sequence
from ldyno.data.synthetic.config import SynthConfig
from ldyno.data.synthetic.motion import synth_camera
from ldyno.evaluation.trajectories import read_tum


def test_fisheye_render_is_a_tum_vi_style_asl_folder(synth_fisheye_short, capsys):
    text = (synth_fisheye_short / "mav0/cam0/sensor.yaml").read_text()
    assert "distortion_model: equidistant\n" in text and "resolution: [752, 480]" in text
    assert "distortion_coefficients: [0.003482389402, 0.000715034845, -0.002053236141, 0.000202936736]" in text
    cam = open_sequence("euroc", synth_fisheye_short).camera
    truth = synth_camera(SynthConfig(camera="equidistant"))
    assert cam.distortion_model == "equidistant"
    np.testing.assert_allclose(cam.K, truth.K, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cam.distortion, truth.distortion, rtol=0, atol=1e-15)
    assert main(["info", "--dataset", "euroc", "--path", str(synth_fisheye_short), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["cam0"]["distortion_model"] == "equidistant"


@pytest.fixture(scope="module")
def fisheye_runs(synth_fisheye_short, tmp_path_factory) -> dict[str, dict]:
    """``run`` on the fisheye folder: read as EuRoC with the full image, and as synthetic with the learned mask."""
    base = tmp_path_factory.mktemp("fisheye_runs")
    out = {}
    for name, dataset, mask in (("euroc_none", "euroc", "none"), ("synthetic_learned", "synthetic", "learned")):
        d = base / name
        assert main(["run", "--dataset", dataset, "--path", str(synth_fisheye_short), "--mask", mask,
                     "--backend", "vio", "--out", str(d), "--quiet"]) == 0
        out[name] = {"dir": d, "metrics": json.loads((d / "metrics.json").read_text())}
    return out


def test_fisheye_sequence_runs_end_to_end(fisheye_runs):
    for name, run in fisheye_runs.items():
        rec = run["metrics"]
        assert rec["backend"] == "vio" and rec["frames"] == 61, name             # 3 s at 20 Hz, both ends
        assert len(read_tum(run["dir"] / "trajectory.tum").t_ns) == 61, name
        # visual factors enter the VIO graph (measured: 32 of 60 frame pairs; the rest is the still start,
        # the slow ramp-in below the parallax floor and non-keyframes)
        assert 60 - rec["tracking_failures"] >= 20, (name, rec["tracking_failures"])
        # the frontend figures come from every 4th pair (run's default): 3 → 4, 7 → 8, …, 59 → 60: 15 pairs
        assert rec["pairs_measured"] == rec["two_view_results"] == 15, name
        # the same bounds as the radtan pipeline test (tests/integration/test_run_pipeline.py)
        assert rec["rot_err_median_deg"] < 0.5, (name, rec["rot_err_median_deg"])
        assert rec["ate_rmse_m"] < 0.15, (name, rec["ate_rmse_m"])


def test_learned_mask_and_truth_labels_on_fisheye_frames(fisheye_runs):
    rec = fisheye_runs["synthetic_learned"]["metrics"]
    # the 752×480 fisheye frame has the checkpoint's aspect ratio: the learned block mask keeps 51 % of the area
    assert rec["search_space_ratio"] == pytest.approx(0.51, abs=0.02)
    # depth + ground-truth poses label the matches through the fisheye projection: most are true inliers
    assert rec["true_outlier_ratio"] is not None and rec["true_outlier_ratio"] < 0.25, rec["true_outlier_ratio"]


def test_fisheye_as_kitti_is_refused(tmp_path, capsys):
    out = tmp_path / "k"
    rc = main(["synth", "--out", str(out), "--camera", "equidistant", "--format", "kitti", "--duration-s", "1",
               "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and "KITTI" in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
