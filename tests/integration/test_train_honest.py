"""Training from the robot's own sensors (issue 11): no ground truth reaches the weights, test data is refused,
the validation mask metric is what it says."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from frontend.detectors import DetectorConfig, create_detector
from frontend.labels import dynamic_keypoint_ratio
from ldyno.config import merge
from ldyno.data import open_sequence
from ldyno.errors import InputError
from ldyno.model.net import LdynoNet
from ldyno.training import TrainConfig, train
from ldyno.training.validation import load_validation_sequence, mask_metric

TINY_MODEL = {"input_width": 48, "input_height": 32, "encoder_channels": [8, 8], "stride": 8, "feature_channels": 16,
              "attention_heads": 2, "attention_ff": 32, "descriptor_dim": 16, "lstm_hidden": 16}


def _cfg(**kw) -> TrainConfig:
    return merge(TrainConfig(), {"model": TINY_MODEL, "window": 3, "batch_size": 4, "epochs": 1, **kw})


def test_weights_do_not_depend_on_groundtruth(euroc_micro, tmp_path):
    with_gt = tmp_path / "a" / "v101"
    without = tmp_path / "b" / "v101"
    for d in (with_gt, without):             # the first 40 frames (2 s) of the real slice keep the test short
        shutil.copytree(euroc_micro, d)
        cam = d / "mav0" / "cam0"
        rows = (cam / "data.csv").read_text().splitlines()
        for ln in rows[41:]:
            (cam / "data" / ln.split(",")[1].strip()).unlink()
        (cam / "data.csv").write_text("\n".join(rows[:41]) + "\n")
    shutil.rmtree(without / "mav0" / "state_groundtruth_estimate0")
    a, b = open_sequence("euroc", with_gt), open_sequence("euroc", without)
    assert a.groundtruth is not None and b.groundtruth is None
    ra = train(_cfg(), [a], tmp_path / "ra", progress=False, device="cpu")
    rb = train(_cfg(), [b], tmp_path / "rb", progress=False, device="cpu")
    assert ra.weights_sha256 == rb.weights_sha256                    # bitwise: ground truth never reaches them
    assert ra.rows[0]["val_loss"] == rb.rows[0]["val_loss"]
    assert ra.rows[0]["t_err_gt_m"] is not None and rb.rows[0]["t_err_gt_m"] is None   # logged columns only
    # the check can fail: the ground-truth start (an opt-in evaluation aid) gives other weights
    rg = train(_cfg(proxy_init="groundtruth"), [a], tmp_path / "rg", progress=False, device="cpu")
    assert rg.weights_sha256 != ra.weights_sha256


def test_test_split_is_refused(tiny_euroc, tmp_path, caplog):
    d = tiny_euroc(n_frames=14)
    (d / "synth.yaml").write_text("seed: 300\nduration_s: 1.0\n")
    with pytest.raises(InputError, match="seed 300 is test data"):
        train(_cfg(), [open_sequence("euroc", d)], tmp_path / "r", progress=False, device="cpu")
    for replay_seed in (0, 300):      # the default replay seed and a test seed: test data
        (d / "synth.yaml").write_text(f"replay: {{seed: {replay_seed}}}\n")
        with pytest.raises(InputError, match="replay of a real flight with a seed outside"):
            train(_cfg(), [open_sequence("euroc", d)], tmp_path / "r", progress=False, device="cpu")
    from ldyno.training.provenance import split_of
    assert split_of({"synth": {"replay": {"seed": 150}}}) == "train"
    assert split_of({"synth": {"replay": {"seed": 250}}}) == "validation"
    (d / "synth.yaml").write_text("seed: 120\nduration_s: 1.0\n")
    r = train(_cfg(), [open_sequence("euroc", d)], tmp_path / "r", progress=False, device="cpu")
    from ldyno.model.checkpoint import load_checkpoint
    ck = load_checkpoint(r.out / "checkpoint.pt")
    assert [t["synth"]["seed"] for t in ck["trained_on"]] == [120] and ck["trained_on"][0]["frames"] == 14


def test_validation_metric_matches_the_full_image_at_keep_one(synth_short):
    seq = open_sequence("synthetic", synth_short)
    cfg = _cfg(val_keep_ratio=1.0)
    v = load_validation_sequence(seq, cfg)
    orb = create_detector("orb", DetectorConfig(max_keypoints=1000))
    truth = [dynamic_keypoint_ratio(orb.detect(seq.images.load(i), None, None).keypoints_px,
                                    seq.images.load_dynamic_mask(i)) for i in range(len(seq.images))]
    truth = float(np.mean([t for t in truth if t is not None]))
    assert truth > 0.01                                       # the sequence has moving objects in view
    assert v.full_ratio == pytest.approx(truth, abs=1e-12)
    m = mask_metric(LdynoNet(cfg.model), [v], cfg, "cpu")    # keeping everything keeps the full image's share
    assert m["val_dynamic_keypoint_ratio"] == pytest.approx(truth, abs=1e-12)
    assert m["val_static_recall"] == pytest.approx(1.0, abs=1e-12)          # every static keypoint kept
    assert m["val_dynamic_recall"] == pytest.approx(1.0, abs=1e-12)
    assert m["val_informedness"] == pytest.approx(0.0, abs=1e-12)          # the full image is uninformed
    half = mask_metric(LdynoNet(cfg.model), [v], _cfg(val_keep_ratio=0.5), "cpu")
    assert 0.3 * m["val_kept_keypoints"] < half["val_kept_keypoints"] < 0.8 * m["val_kept_keypoints"]
    assert 0.3 < half["val_static_recall"] < 0.8                 # about the kept area's share of the keypoints


def test_static_recall_counts_the_static_keypoints_a_mask_keeps():
    """Hand-made frame: 4 static keypoints in cells 0, 0, 1, 2 and 2 dynamic in cell 3; a model whose scores keep
    cells 0 and 3 (half the grid of 2×2) keeps 2 of 4 static and both dynamic: informedness 0.5 − 1 = −0.5;
    the opposite scores keep 2 of 4 static and no dynamic: 0.5 − 0 = 0.5."""
    import torch
    from ldyno.training.validation import ValidationSequence

    class Fixed(torch.nn.Module):
        flip = False

        def attend(self, a, b):
            s = torch.tensor([[0.1, 0.4], [0.4, 0.1]] if self.flip else [[0.4, 0.1], [0.1, 0.4]],
                             dtype=torch.float64).expand(len(a), 2, 2)
            return s, None, None

    cfg = _cfg(val_keep_ratio=0.5, val_smoothing=0.0)
    v = ValidationSequence(name="hand", frames=np.zeros((1, 4, 4), np.uint8), image_hw=(4, 4),
                           kp_cell=[np.array([0, 0, 1, 2, 3, 3])],
                           kp_dynamic=[np.array([False, False, False, False, True, True])], full_ratio=1 / 3)
    m = mask_metric(Fixed(), [v], cfg, "cpu")
    assert m["val_dynamic_keypoint_ratio"] == pytest.approx(0.5)
    assert m["val_static_recall"] == pytest.approx(0.5) and m["val_dynamic_recall"] == pytest.approx(1.0)
    assert m["val_informedness"] == pytest.approx(-0.5)
    Fixed.flip = True
    m = mask_metric(Fixed(), [v], cfg, "cpu")
    assert m["val_dynamic_keypoint_ratio"] == pytest.approx(0.0)
    assert m["val_static_recall"] == pytest.approx(0.5) and m["val_dynamic_recall"] == pytest.approx(0.0)
    assert m["val_informedness"] == pytest.approx(0.5)


def test_cosine_learning_rate_runs_from_lr_to_its_floor():
    from ldyno.training.loop import epoch_lr
    cfg = _cfg(lr=1e-3, lr_schedule="cosine", lr_min_ratio=0.1, epochs=5)
    lrs = [epoch_lr(cfg, e) for e in range(5)]
    assert lrs[0] == pytest.approx(1e-3) and lrs[-1] == pytest.approx(1e-4)
    assert lrs[2] == pytest.approx(1e-4 + 0.9e-3 * 0.5)            # half way: cos(π/2) = 0
    assert all(a > b for a, b in zip(lrs, lrs[1:]))
    assert epoch_lr(_cfg(lr=1e-3, lr_schedule="constant", epochs=5), 3) == 1e-3
