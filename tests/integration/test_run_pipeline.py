"""``ldyno-vio run`` end to end: result folder contract, metrics against the synthetic truth, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ldyno.cli import main
from ldyno.evaluation.records import METRICS_KEYS
from ldyno.evaluation.trajectories import read_tum


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.fixture(scope="module")
def runs(synth_short: Path, tmp_path_factory) -> dict[str, dict]:
    """none / random / oracle VIO runs and the IMU-only baseline on the short synthetic sequence."""
    out = {}
    base = tmp_path_factory.mktemp("runs")
    for mask, backend in (("none", "vio"), ("random", "vio"), ("oracle", "vio"), ("none", "imu")):
        d = base / f"{mask}_{backend}"
        rc = main(["run", "--dataset", "synthetic", "--path", str(synth_short), "--mask", mask,   # these check
                   "--backend", backend, "--init", "groundtruth", "--out", str(d), "--quiet"])  # from a known start
        assert rc == 0
        out[f"{mask}_{backend}"] = {"dir": d, "metrics": json.loads((d / "metrics.json").read_text())}
    return out


def test_result_folder_contract(runs):
    d = runs["none_vio"]["dir"]
    for name in ("trajectory.tum", "groundtruth.tum", "metrics.json", "ate.png", "config.yaml"):
        assert (d / name).is_file(), name
    rec = runs["none_vio"]["metrics"]
    assert set(METRICS_KEYS) <= set(rec)
    est = read_tum(d / "trajectory.tum")
    assert len(est.t_ns) == rec["frames"] == 81          # 4 s at 20 Hz, both ends included
    assert rec["alignment"] == "se3" and rec["backend"] == "vio" and rec["detector"] == "orb"


def test_masks_keep_what_they_say(runs):
    assert runs["none_vio"]["metrics"]["search_space_ratio"] == pytest.approx(1.0)
    assert runs["random_vio"]["metrics"]["search_space_ratio"] == pytest.approx(0.51, abs=0.02)
    # the oracle cuts out every moving pixel (dilated): no kept keypoint lies on a distractor
    assert runs["oracle_vio"]["metrics"]["dynamic_keypoint_ratio"] == 0.0
    assert runs["none_vio"]["metrics"]["dynamic_keypoint_ratio"] > 0.02   # the distractors are in view
    # ground-truth labels: removing the distractors removes true outliers
    assert runs["oracle_vio"]["metrics"]["true_outlier_ratio"] < runs["none_vio"]["metrics"]["true_outlier_ratio"]


def test_two_view_rotation_is_accurate_on_rendered_frames(runs):
    # rendered frames with exact poses: the frame-to-frame essential-matrix rotation agrees with the truth to a
    # fraction of a degree (2–4 cm steps leave ~1.5 px of parallax, so ~0.2° is the floor here, not 0.02°);
    # cutting out the moving objects does not make it worse
    oracle = runs["oracle_vio"]["metrics"]["rot_err_median_deg"]
    assert oracle < 0.5
    assert oracle <= runs["none_vio"]["metrics"]["rot_err_median_deg"] + 1e-9


def test_vio_stays_on_the_rendered_trajectory(runs):
    # 4 s of rendered frames from the true start state: the VIO estimate stays within 0.15 m RMSE (SE(3)-aligned)
    # of the truth with and without distractors. (Over 4 s, IMU-only dead reckoning from the true start is still
    # better — about 1 cm; vision pays off over longer runs: see the README's 30 s figures and the backend tests.)
    for key in ("none_vio", "oracle_vio", "random_vio"):
        assert runs[key]["metrics"]["ate_rmse_m"] < 0.15, key
    assert runs["none_imu"]["metrics"]["ate_rmse_m"] < 0.05


def test_vio_beats_imu_only_on_real_euroc(euroc_micro, tmp_path, capsys):
    """Acceptance (issue 6): on the real V1_01 slice the VIO drift from the ground-truth start state is at most
    0.3 × the IMU-only drift (the slice is the hover before take-off: the zero-velocity update does the work)."""
    from ldyno.evaluation.metrics import ate_files
    drift = {}
    for backend in ("vio", "imu"):
        out = tmp_path / backend
        rc, _, _ = _run(capsys, "run", "--dataset", "euroc", "--path", str(euroc_micro), "--mask", "none",
                        "--backend", backend, "--init", "groundtruth", "--out", str(out), "--quiet")
        assert rc == 0
        drift[backend] = ate_files(out / "groundtruth.tum", out / "trajectory.tum", align="none")["rmse"]
    assert 0.2 < drift["imu"] < 0.35          # ~0.27 m: the figure measured independently (shared/data/README.md)
    assert drift["vio"] <= 0.3 * drift["imu"], drift


def test_the_hover_of_the_real_slice_is_held_still(euroc_micro, tmp_path, capsys):
    """On the real V1_01 slice (the hover before take-off, the camera moves < 0.5 mm per frame) a default run
    (init auto, no ground truth read) finds most frames stationary from its tracks: 60 of 94 measured, ATE 1.8 mm
    (holding the first true pose: 0.8 mm). Sessions 14-28's test (``zupt_test: keyframe``, the parallax to the
    keyframe after removing the IMU-predicted rotation; still what the training proxies use) found 9: 5.5 mm."""
    rec = {}
    for test in ("tracks", "keyframe"):
        cfg = tmp_path / f"{test}.yaml"
        cfg.write_text(f"zupt_test: {test}\n")
        out = tmp_path / test
        rc, _, _ = _run(capsys, "run", "--dataset", "euroc", "--path", str(euroc_micro), "--mask", "none",
                        "--config", str(cfg), "--out", str(out), "--quiet")
        assert rc == 0
        rec[test] = json.loads((out / "metrics.json").read_text())
        assert rec[test]["init"] == "still" and rec[test]["frames"] == 95
    assert rec["tracks"]["zero_velocity_updates"] >= 45, rec["tracks"]["zero_velocity_updates"]
    assert rec["tracks"]["ate_rmse_m"] < 0.003, rec["tracks"]["ate_rmse_m"]
    assert rec["keyframe"]["zero_velocity_updates"] <= 15 and rec["keyframe"]["ate_rmse_m"] > 0.004


def test_run_refuses_non_empty_out_and_keeps_it(runs, synth_short, capsys):
    d = runs["none_vio"]["dir"]
    before = (d / "metrics.json").read_bytes()
    rc, _, err = _run(capsys, "run", "--dataset", "synthetic", "--path", str(synth_short), "--mask", "none",
                      "--out", str(d), "--quiet")
    assert rc == 2 and err.startswith("error: ") and "not empty" in err and "--force" in err
    assert (d / "metrics.json").read_bytes() == before


def test_oracle_without_dynamic_masks_is_an_error(euroc_micro, tmp_path, capsys):
    rc, _, err = _run(capsys, "run", "--dataset", "euroc", "--path", str(euroc_micro), "--mask", "oracle",
                      "--out", str(tmp_path / "o"), "--quiet")
    assert rc == 2 and "dynamic_mask" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_missing_checkpoint_is_an_error(synth_short, tmp_path, capsys):
    rc, _, err = _run(capsys, "run", "--dataset", "synthetic", "--path", str(synth_short), "--mask", "learned",
                      "--checkpoint", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "o"), "--quiet")
    assert rc == 2 and "nope.pt" in err and err.startswith("error: ")


def test_euroc_without_path_says_what_it_wants(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("LDYNO_DATA", str(tmp_path))
    rc, _, err = _run(capsys, "run", "--dataset", "euroc", "--sequence", "MH_01_easy", "--out",
                      str(tmp_path / "o"), "--quiet")
    assert rc == 2 and "MH_01_easy" in err and "mav0" in err


def test_yaml_config_maps_onto_run_config_and_unknown_keys_fail(synth_short, tmp_path, capsys):
    cfg = tmp_path / "run.yaml"
    cfg.write_text("mask: random\nkeep_ratio: 0.3\nfirst_frame: 20\nmax_frames: 10\ndetectors:\n  max_keypoints: 400\n")
    out = tmp_path / "o"
    rc, _, _ = _run(capsys, "run", "--dataset", "synthetic", "--path", str(synth_short), "--config", str(cfg),
                    "--out", str(out), "--quiet")
    assert rc == 0
    rec = json.loads((out / "metrics.json").read_text())
    assert rec["mask"] == "random" and rec["frames"] == 10
    assert rec["search_space_ratio"] == pytest.approx(0.3, abs=0.02)
    saved = (out / "config.yaml").read_text()
    assert "max_keypoints: 400" in saved and "keep_ratio: 0.3" in saved
    cfg.write_text("mask: random\nkeep_ratoi: 0.3\n")
    rc, _, err = _run(capsys, "run", "--dataset", "synthetic", "--path", str(synth_short), "--config", str(cfg),
                      "--out", str(tmp_path / "o2"), "--quiet")
    assert rc == 2 and "keep_ratoi" in err and str(cfg) in err


def test_still_segment_is_scored_without_alignment(synth_short, tmp_path, capsys):
    # the first 10 frames are the still start: no SE(3) alignment exists, the APE is taken from the common start
    out = tmp_path / "still"
    rc, _, _ = _run(capsys, "run", "--dataset", "synthetic", "--path", str(synth_short), "--init", "groundtruth", "--mask", "none",
                    "--max-frames", "8", "--out", str(out), "--quiet")
    assert rc == 0
    rec = json.loads((out / "metrics.json").read_text())
    assert rec["alignment"] == "none" and rec["ate_rmse_m"] < 0.01


def test_vo_backend_with_and_without_scale(synth_short, tmp_path, capsys):
    recs = {}
    for scale in ("groundtruth", "none"):
        out = tmp_path / scale
        rc, _, _ = _run(capsys, "run", "--dataset", "synthetic", "--path", str(synth_short), "--mask", "oracle",
                        "--backend", "vo", "--scale", scale, "--out", str(out), "--quiet")
        assert rc == 0
        recs[scale] = json.loads((out / "metrics.json").read_text())
    assert recs["groundtruth"]["alignment"] == "se3" and recs["none"]["alignment"] == "sim3"
    # 3.5 s of motion at ≤ 1.5 m/s: VO with true step lengths stays within about half a metre of the truth
    # (frame-to-frame chaining accumulates the ~0.25° rotation error of every pair)
    assert recs["groundtruth"]["ate_rmse_m"] < 0.6
    assert recs["groundtruth"]["tracking_failures"] < 0.2 * recs["groundtruth"]["frames"]


def test_bench_writes_three_consistent_files(synth_short, tmp_path, capsys):
    out = tmp_path / "bench"
    rc, stdout, _ = _run(capsys, "bench", "--dataset", "synthetic", "--path", str(synth_short), "--detectors",
                         "orb,fast,superpoint", "--masks", "none,random,oracle", "--max-frames", "12",
                         "--out", str(out), "--quiet")
    assert rc == 0
    records = json.loads((out / "bench.json").read_text())
    assert [(r["detector"], r["mask"]) for r in records] == [
        (d, m) for d in ("orb", "fast") for m in ("none", "random", "oracle")]
    csv_rows = (out / "bench.csv").read_text().strip().splitlines()
    assert len(csv_rows) == 1 + len(records)
    md = (out / "bench.md").read_text()
    assert "superpoint" in md and "--superpoint-weights" in md     # skipped, with the reason
    for r in records:   # every table cell comes from the JSON
        row = next(line for line in md.splitlines() if line.startswith(f"| {r['detector']} |"))
        assert f"{r['inliers_mean']:.1f}" in row or f"{r['inliers_mean']:.2f}" in row


def test_figures_on_every_nth_pair_are_those_pairs_figures(synth_short):
    """pair_figures_every N (run's default 4) measures the pairs k−1 → k with k a multiple of N: exactly the
    figures those pairs get when every pair is measured, means over them, the same trajectory; the vo backend,
    which estimates from every pair, measures every pair whatever N says."""
    import dataclasses

    import numpy as np

    from ldyno.data import open_sequence
    from ldyno.pipeline import RunConfig, run_sequence, summary_table
    seq = open_sequence("synthetic", synth_short)
    base = RunConfig(dataset="synthetic", path=str(synth_short), mask="random", init="groundtruth")
    assert base.pair_figures_every == 4
    every = run_sequence(seq, dataclasses.replace(base, pair_figures_every=1), progress=False)
    fourth = run_sequence(seq, base, progress=False)
    assert np.array_equal(every.t_ns, fourth.t_ns) and np.array_equal(every.T_world_body, fourth.T_world_body)
    n = every.record["frames"]
    assert len(every.per_pair) == every.record["pairs_measured"] == n - 1 == 80
    want = [p for j, p in enumerate(every.per_pair, start=1) if j % 4 == 0]       # pairs 3→4, 7→8, …, 79→80
    assert len(want) == 20 and fourth.per_pair == want and fourth.record["pairs_measured"] == 20
    assert [p["t1_ns"] for p in want] == [int(t) for t in every.t_ns[4::4]]
    inl = [p["inliers"] for p in want]
    assert fourth.record["inliers_mean"] == pytest.approx(float(np.mean(inl)), rel=1e-12)
    assert fourth.record["true_outlier_ratio"] == pytest.approx(
        float(np.mean([p["true_outlier_ratio"] for p in want])), rel=1e-12)
    assert fourth.record["pair_figures_every"] == 4 and every.record["pair_figures_every"] == 1
    table = summary_table([every.record, fourth.record], ["every", "fourth"]).splitlines()
    assert next(line for line in table if line.startswith("pairs measured")).split()[2:] == ["80", "20"]
    vo = run_sequence(seq, dataclasses.replace(base, backend="vo", max_frames=21), progress=False)
    assert vo.record["pairs_measured"] == 20 and vo.record["pair_figures_every"] == 1


def test_the_prefetcher_decodes_depth_only_for_the_frames_asked(synth_short, monkeypatch):
    """``prefetch(depth={…})`` decodes the depth of those frames with them and no other; a frame outside the set
    still gets its depth, decoded on the spot, the same array."""
    import numpy as np

    from ldyno.data import open_sequence
    from ldyno.data.sequence import ImageStream
    images = open_sequence("synthetic", synth_short).images
    decode = ImageStream.load_depth_m
    calls: list[int] = []
    monkeypatch.setattr(ImageStream, "load_depth_m", lambda self, i: calls.append(int(i)) or decode(self, i))
    with images.prefetch(range(8), depth={2, 5}, dynamic_mask=True) as frames:
        for i in range(8):
            assert frames.load(i) is not None
        assert sorted(calls) == [2, 5]
        np.testing.assert_array_equal(frames.load_depth_m(5), decode(images, 5))
        assert sorted(calls) == [2, 5]                      # the prefetched one, not decoded again
        np.testing.assert_array_equal(frames.load_depth_m(3), decode(images, 3))
        assert calls[-1] == 3 and frames.load_dynamic_mask(6).shape == frames.load(6).shape


def test_without_pair_figures_the_trajectory_is_the_same(runs, synth_short, tmp_path, capsys):
    """--no-pair-figures skips the per-pair frontend figures (and the detector where it seeds no KLT track): the
    VIO's trajectory is the same bytes, the figures are null; the vo backend, which estimates from them, refuses."""
    for mask in ("random", "none"):       # random: tracks start at corners in the mask; none: at the keypoints
        d = tmp_path / mask
        rc, _, _ = _run(capsys, "run", "--dataset", "synthetic", "--path", str(synth_short), "--mask", mask,
                        "--init", "groundtruth", "--no-pair-figures", "--out", str(d), "--quiet")
        assert rc == 0
        assert (d / "trajectory.tum").read_bytes() == (runs[f"{mask}_vio"]["dir"] / "trajectory.tum").read_bytes()
        rec = json.loads((d / "metrics.json").read_text())
        full = runs[f"{mask}_vio"]["metrics"]
        assert full["inliers_mean"] > 50 and full["true_outlier_ratio"] is not None     # the default computes them
        for key in ("inliers_mean", "true_outlier_ratio", "rot_err_median_deg", "reproj_error_px",
                    "dynamic_keypoint_ratio"):
            assert rec[key] is None, key
        assert rec["ate_rmse_m"] == full["ate_rmse_m"] and rec["visual_factors"] == full["visual_factors"]
    rc, _, err = _run(capsys, "run", "--dataset", "synthetic", "--path", str(synth_short), "--backend", "vo",
                      "--no-pair-figures", "--out", str(tmp_path / "vo"), "--quiet")
    assert rc == 2 and "pair_figures false needs backend vio" in err
    assert not (tmp_path / "vo").exists()


def test_learned_mask_on_another_aspect_ratio(tmp_path, capsys, caplog):
    """A KITTI-shaped sequence (620×188, square pixels): the shipped checkpoint runs at an input of its aspect
    ratio (about the trained area, 10×34 cells) instead of refusing, says so once, keeps 51 % of the area, and
    the VIO tracks (visual factors on most frames)."""
    from ldyno.data.synthetic.config import SynthConfig
    from ldyno.data.synthetic.generate import generate
    seq = tmp_path / "wide"
    generate(SynthConfig(seed=12, duration_s=3.0, still_s=0.5, ramp_s=0.5, width=620, height=188, format="kitti"),
             seq, progress=False)
    with caplog.at_level("WARNING"):
        rc, _, _ = _run(capsys, "run", "--dataset", "kitti", "--path", str(seq), "--out", str(tmp_path / "r"),
                        "--quiet")
    assert rc == 0
    told = [r.getMessage() for r in caplog.records if "not of the model input's aspect ratio" in r.getMessage()]
    assert len(told) == 1 and "10x34 cells" in told[0]
    rec = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert rec["frames"] == 61 and abs(rec["search_space_ratio"] - 0.51) < 0.02
    assert rec["visual_factors"] > 30 and rec["smoother_resets"] == 0
    from ldyno.data import open_sequence
    from ldyno.pipeline import RunConfig, _MaskMaker
    wide = open_sequence("kitti", seq)
    for mask in ("learned", "random"):                 # the fair control's blocks are the learned mask's
        assert _MaskMaker(RunConfig(mask=mask), wide, (188, 620)).grid == (10, 34)


def test_states_every_third_frame_give_every_frame_a_pose(synth_short, tmp_path, capsys):
    """``vio.state_every: 3`` on the 4 s synthetic sequence: 27 smoother states of 81 frames, a trajectory row for
    every frame, each state with or without a visual factor counted (the frames between states are neither), and
    the estimate on the trajectory (measured: 21 states with a visual factor, ATE 0.010 m)."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text("vio:\n  state_every: 3\n")
    rc, _, _ = _run(capsys, "run", "--dataset", "synthetic", "--path", str(synth_short), "--mask", "none",
                    "--init", "groundtruth", "--config", str(cfg), "--out", str(tmp_path / "r"), "--quiet")
    assert rc == 0
    rec = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert rec["frames"] == len(read_tum(tmp_path / "r" / "trajectory.tum").t_ns) == 81
    assert rec["backend_states"] == 27 and rec["smoother_resets"] == 0
    assert rec["visual_factors"] + sum(rec["frames_without_visual_factor"].values()) == 26
    assert rec["visual_factors"] > 13 and rec["ate_rmse_m"] < 0.05, (rec["visual_factors"], rec["ate_rmse_m"])
