"""``ldyno-vio compare`` (paper Table 1) on the real EuRoC slice with a small untrained checkpoint."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from ldyno.cli import main
from ldyno.data import open_sequence
from ldyno.model import LdynoNet, ModelConfig
from ldyno.model.checkpoint import checkpoint_bytes
from ldyno.model.config import to_dict
from ldyno.training.targets import groundtruth_rel6

SMALL = ModelConfig(input_width=64, input_height=40, encoder_channels=(8, 8), stride=8, feature_channels=16,
                    attention_heads=2, attention_ff=32, descriptor_dim=16, lstm_hidden=16)


def test_compare_on_euroc(euroc_micro, tmp_path, capsys):
    torch.manual_seed(0)
    ckpt = tmp_path / "small.pt"
    ckpt.write_bytes(checkpoint_bytes({"model_config": to_dict(SMALL), "state_dict": LdynoNet(SMALL).state_dict(),
                                       "train_config": {"window": 6}}))
    out = tmp_path / "cmp"
    rc = main(["compare", "--dataset", "euroc", "--path", str(euroc_micro), "--checkpoint", str(ckpt),
               "--out", str(out), "--quiet"])
    assert rc == 0
    res = json.loads((out / "compare.json").read_text())
    assert res["pairs"] == 94 and res["window"] == 6
    c = res["comparisons"]
    # the IMU proxies of consecutive frames agree with the (re-optimised) ground truth to sub-millimetre / 0.02°
    assert c["proxy_vs_groundtruth"]["t_err_mean_m"] < 1e-3
    assert c["proxy_vs_groundtruth"]["r_err_mean_deg"] < 0.02
    # so PoseNet's error is the same against either reference (within that agreement)
    assert abs(c["posenet_vs_proxy"]["t_err_mean_m"] - c["posenet_vs_groundtruth"]["t_err_mean_m"]) < 1e-3
    # windows share their end frames: ceil(94 / 5) windows cover every pair once
    assert len(c["posenet_vs_proxy"]["per_window"]) == math.ceil(94 / 5)
    means = [w["t_err_m"] for w in c["posenet_vs_proxy"]["per_window"]]
    assert np.isclose(c["posenet_vs_proxy"]["window_t_err_mean_m"], np.mean(means))
    # zero motion: its error is the motion itself, ‖t‖ and the rotation angle of each ground-truth pair
    gt6 = groundtruth_rel6(open_sequence("euroc", euroc_micro))
    z = c["zero_vs_groundtruth"]
    assert z["t_err_mean_m"] == pytest.approx(np.linalg.norm(gt6[:, :3], axis=1).mean(), rel=1e-9)
    assert z["r_err_median_deg"] == pytest.approx(np.degrees(np.median(np.linalg.norm(gt6[:, 3:], axis=1))), rel=1e-6)
    assert c["zero_vs_proxy"]["t_err_mean_m"] == pytest.approx(res["mean_translation_m"], rel=1e-9)
    assert len(z["per_window"]) == math.ceil(94 / 5)
    md = (out / "compare.md").read_text()
    assert f"{c['posenet_vs_proxy']['t_err_mean_m']:.4f}" in md and "proxy vs groundtruth" in md
    assert "zero vs groundtruth" in md
