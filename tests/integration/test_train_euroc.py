"""Training on the real EuRoC V1_01 slice: IMU proxies + ORB consistency labels on real images."""

from __future__ import annotations

import math

from ldyno.config import merge
from ldyno.data import open_sequence
from ldyno.training import TrainConfig, train
from ldyno.training.dataset import load_sequence_data

SMALL_MODEL = {"input_width": 96, "input_height": 64, "encoder_channels": [8, 16], "stride": 8, "feature_channels": 32,
               "descriptor_dim": 32, "lstm_hidden": 32}


def test_euroc_labels_and_short_training(euroc_micro, tmp_path):
    seq = open_sequence("euroc", euroc_micro)
    # the paper's pose term trained too (the default objective is the consistency term alone), and each cell's
    # target its consistent share of matches (no count rule), which is what shows the room is static
    cfg = merge(TrainConfig(), {"model": SMALL_MODEL, "epochs": 2, "batch_size": 8, "objective": "pose+consistency",
                                "consistency": {"inconsistent_cell_count": 0}})
    data = load_sequence_data(seq, cfg)
    assert data.frames.shape == (95, 64, 96) and data.proxy6.shape == (94, 6)
    # the IMU proxies agree with ground truth to well under a millimetre / a tenth of a degree per pair
    assert abs(data.proxy6[:, :3] - data.gt6[:, :3]).max() < 1e-3
    assert abs(data.proxy6[:, 3:] - data.gt6[:, 3:]).max() < math.radians(0.1)
    # V1_01's start is a static room: nearly all ORB matches are consistent with the IMU's motion
    labelled, t = data.cell_weight >= 1, data.cell_target
    assert labelled.sum(axis=(1, 2)).mean() > 20
    assert t[labelled].mean() > 0.9
    result = train(cfg, [seq], tmp_path / "run", progress=False, device="cpu")
    for row in result.rows:
        for k in ("train_loss", "val_loss", "val_consistency_loss", "t_err_gt_m", "r_err_gt_deg"):
            assert math.isfinite(row[k]), (k, row)
    assert result.rows[-1]["t_err_gt_m"] < 0.02 and result.rows[-1]["r_err_gt_deg"] < 1.0
