"""Baselines that say what a number means: ``ate --constant-pose`` on the real EuRoC ground truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ldyno.cli import main


def test_constant_pose_ate_of_the_real_flight(euroc_micro, capsys):
    # independent truth: the positions read with numpy straight from the EuRoC CSV
    xyz = np.loadtxt(euroc_micro / "mav0" / "state_groundtruth_estimate0" / "data.csv", delimiter=",",
                     comments="#")[:, 1:4]
    expect = {"none": np.sqrt(np.mean(np.sum((xyz - xyz[0]) ** 2, axis=1))),        # held first pose
              "se3": np.sqrt(np.mean(np.sum((xyz - xyz.mean(axis=0)) ** 2, axis=1)))}  # best placement: centroid
    for align, rmse in expect.items():
        assert main(["ate", "--gt", str(euroc_micro), "--constant-pose", "--align", align, "--json"]) == 0
        stats = json.loads(capsys.readouterr().out)
        assert stats["n"] == len(xyz) == 2895 and stats["alignment"] == align
        assert stats["rmse"] == pytest.approx(rmse, rel=1e-9)
    assert expect["se3"] > 0.5          # V1_01 flies metres around the room: a real estimate must beat this by far


def test_constant_pose_and_est_are_exclusive(euroc_micro, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["ate", "--gt", str(euroc_micro), "--constant-pose", "--est", str(euroc_micro)])
    assert exc.value.code == 2
    assert "not allowed with" in capsys.readouterr().err
