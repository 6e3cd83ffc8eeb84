"""The random control (``--mask random``) is fair: one seeded block draw held for the whole run, so under the
proportional budget it keeps about its area's share of the full image's inliers (a mask redrawn every frame kept
0.24 at keep 0.51), and under the default fixed budget most of them."""

from __future__ import annotations

import dataclasses
import sys

import cv2
import numpy as np
import pytest

from ldyno.data import open_sequence
from frontend.detectors import DetectorConfig
from ldyno.pipeline import RunConfig, run_sequence

KEEP = 0.51


@pytest.fixture(scope="module")
def vo_runs(synth_short):
    """ORB two-view runs (``--backend vo``) on the short synthetic sequence: full image and random seeds 0–2,
    under the proportional keypoint budget (the same keypoint density as the full image)."""
    seq = open_sequence("synthetic", synth_short)
    base = RunConfig(dataset="synthetic", path=str(synth_short), backend="vo", mask="none", keep_ratio=KEEP,
                     detectors=DetectorConfig(budget="proportional"))
    full = run_sequence(seq, base, progress=False)
    rand = {s: run_sequence(seq, dataclasses.replace(base, mask="random", seed=s), progress=False) for s in (0, 1, 2)}
    return full, rand


def test_random_mask_keeps_its_area_share_of_inliers(vo_runs):
    full, rand = vo_runs
    shares = [r.record["inliers_mean"] / full.record["inliers_mean"] for r in rand.values()]
    # measured 0.497 / 0.494 / 0.505 (issue 11's bound: >= 0.4; a per-frame redraw kept 0.24 on the default sequence)
    for s, r in zip(rand, shares):
        assert 0.4 <= r <= 0.62, (s, r)
    assert float(np.median(shares)) == pytest.approx(KEEP, abs=0.05)
    for r in rand.values():
        assert r.record["search_space_ratio"] == pytest.approx(KEEP, abs=0.01)


@pytest.fixture(scope="module")
def fixed_runs(synth_short):
    """The same runs under the default fixed budget: full image, random seeds 0 and 1, and the shipped learned mask."""
    seq = open_sequence("synthetic", synth_short)
    base = RunConfig(dataset="synthetic", path=str(synth_short), backend="vo", mask="none", keep_ratio=KEEP)
    assert base.detectors.budget == "fixed"
    full = run_sequence(seq, base, progress=False).record
    rand = {s: run_sequence(seq, dataclasses.replace(base, mask="random", seed=s), progress=False).record for s in (0, 1)}
    learned = run_sequence(seq, dataclasses.replace(base, mask="learned"), progress=False).record
    return full, rand, learned


def test_random_mask_under_the_default_fixed_budget_keeps_most_inliers(fixed_runs):
    """With the default budget (all max_keypoints inside the mask) a held random draw keeps far more than its
    area share: measured 0.829 / 0.812 / 0.852 of the full image's inliers for seeds 0–2 (481.1 per pair)."""
    full, rand, _ = fixed_runs
    shares = [r["inliers_mean"] / full["inliers_mean"] for r in rand.values()]
    for s, r in enumerate(shares):
        assert 0.75 <= r <= 0.92, (s, r)


def test_shipped_mask_avoids_moving_objects_better_than_the_held_random_draw(fixed_runs):
    """The shipped checkpoint against the fair control (random seed 0), scored by the renderer's dynamic masks and
    the depth + ground-truth outlier labels (seed 11 lies outside every split, so nothing was chosen on it), default
    budget. Measured: share of keypoints on moving objects 0.196 learned vs 0.520 random (ratio 0.377; the session-20
    checkpoint 0.541; the same network untrained 0.825); true outlier ratio 0.108 vs 0.207 (0.52×; untrained 0.86×)."""
    _, rand, learned = fixed_runs
    rand = rand[0]
    assert learned["search_space_ratio"] == pytest.approx(rand["search_space_ratio"], abs=0.01)
    assert learned["dynamic_keypoint_ratio"] <= 0.65 * rand["dynamic_keypoint_ratio"], (learned, rand)
    assert learned["true_outlier_ratio"] <= 0.7 * rand["true_outlier_ratio"], (learned, rand)


def test_random_mask_is_one_draw_per_seed(vo_runs, synth_short):
    _, rand = vo_runs
    cells = {s: r.keep_cells for s, r in rand.items()}
    for s, c in cells.items():
        assert c.shape[0] == rand[s].record["frames"]
        assert np.all(c == c[:1]), s                 # the same cells on every frame of the run
        assert c[0].mean() == pytest.approx(KEEP, abs=0.02)
    assert not np.array_equal(cells[0][0], cells[1][0]) and not np.array_equal(cells[1][0], cells[2][0])
    # seeded by RunConfig.seed only: another stretch of the sequence with the same seed gets the same draw
    cfg = RunConfig(dataset="synthetic", path=str(synth_short), backend="vo", mask="random", keep_ratio=KEEP, seed=1,
                    first_frame=40, max_frames=6)
    before = sys.getswitchinterval(), cv2.getNumThreads()
    other = run_sequence(open_sequence("synthetic", synth_short), cfg, progress=False)
    assert (sys.getswitchinterval(), cv2.getNumThreads()) == before   # the run's settings do not outlive it
    assert np.array_equal(other.keep_cells[0], cells[1][0])
