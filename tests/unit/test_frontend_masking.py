"""frontend.masking: kept-area fractions, ties, grid/image mismatch, errors."""

import numpy as np
import pytest

from frontend.errors import FrontendError
from frontend.masking import (block_mask, cell_edges, cells_to_mask, full_mask, kept_ratio, oracle_mask,
                              random_block_mask, select_cells)

HW = (480, 752)


@pytest.mark.parametrize("grid", [(15, 24), (15, 23), (7, 11), (60, 94)])
@pytest.mark.parametrize("keep", [0.1, 0.3, 0.51, 0.8])
def test_random_and_learned_style_masks_keep_the_ratio(grid, keep):
    rng = np.random.default_rng(0)
    for seed in range(3):
        assert abs(kept_ratio(random_block_mask(grid, keep, HW, seed)) - keep) <= 0.02
        scores = np.exp(rng.normal(size=grid))
        scores /= scores.sum()                                   # attention-like: positive, sums to 1
        assert abs(kept_ratio(block_mask(scores, keep, HW)) - keep) <= 0.02


def test_block_mask_keeps_highest_cells_and_is_blocky():
    scores = np.arange(12, dtype=float).reshape(3, 4)             # highest = bottom-right
    m = block_mask(scores, 0.25, (30, 40))
    assert m[20:, 30:].all() and m[20:, 20:30].all() and m[20:, 10:20].all()
    assert not m[:20].any() and not m[20:, :10].any()
    ys, xs = cell_edges((3, 4), (31, 41))                          # non-dividing grid
    assert ys[0] == 0 and ys[-1] == 31 and xs[-1] == 41 and np.all(np.diff(ys) >= 10)


def test_ties_are_deterministic_by_index():
    cells = select_cells(np.ones((4, 4)), 0.25, (40, 40))
    assert cells[0].all() and cells.sum() == 4                     # first row (row-major order) wins ties


def test_random_mask_is_seeded():
    a = random_block_mask((15, 24), 0.51, HW, 3)
    assert np.array_equal(a, random_block_mask((15, 24), 0.51, HW, 3))
    assert not np.array_equal(a, random_block_mask((15, 24), 0.51, HW, 4))


def test_oracle_mask_removes_dilated_dynamic_region():
    dyn = np.zeros(HW, bool)
    dyn[100:200, 300:400] = True
    m = oracle_mask(dyn, dilate_px=8)
    assert not m[92:208, 300:400].any() and not m[100:200, 292:408].any()
    assert m[80, 350] and m[150, 280]
    assert kept_ratio(m) == pytest.approx(1 - (116 * 116 - 4 * (8 * 8 - np.pi * 64 / 4)) / (480 * 752), abs=2e-3)
    assert full_mask(HW).all()


def test_errors():
    with pytest.raises(FrontendError, match="all zero"):
        block_mask(np.zeros((15, 24)), 0.5, HW)
    with pytest.raises(FrontendError, match="NaN"):
        block_mask(np.full((15, 24), np.nan), 0.5, HW)
    with pytest.raises(FrontendError, match="keep_ratio"):
        block_mask(np.ones((15, 24)), 0.0, HW)
    with pytest.raises(FrontendError, match="keeps no pixel"):
        oracle_mask(np.ones(HW, bool))
    with pytest.raises(FrontendError, match="does not fit"):
        random_block_mask((500, 24), 0.5, HW, 0)


def test_the_random_controls_track_mask_is_the_same_held_draw_at_the_tracks_area():
    from ldyno.pipeline import RunConfig, _MaskMaker
    hw = (480, 752)
    m = _MaskMaker(RunConfig(mask="random", keep_ratio=0.51, track_keep_ratio=0.75, seed=3), None, hw)
    keep, _, _, _ = m(0, np.zeros(hw, np.uint8))
    tracks = m.track_mask(keep, None)
    assert abs(keep.mean() - 0.51) < 0.03 and abs(tracks.mean() - 0.75) < 0.03
    assert np.all(tracks[keep])                                      # nested: the keep cells are track cells
    same = _MaskMaker(RunConfig(mask="random", keep_ratio=0.51, track_keep_ratio=None, seed=3), None, hw)
    assert same.track_mask(keep, None) is keep                       # unset: the keep mask itself


def test_the_runs_learned_mask_ranks_cells_with_its_neighbourhood_rule():
    """run's learned mask scores = the shipped scorer's 5-frame minimum m, then (1 − w)·m + w·min₃ₓ₃(m) normalised,
    for the configured w (0 = the minimum alone); its kept cells are the top cells of those scores."""
    from ldyno.model.inference import AttentionScorer, neighbourhood_min
    from ldyno.pipeline import SHIPPED_CHECKPOINT, RunConfig, _MaskMaker
    rng = np.random.default_rng(4)
    hw = (480, 752)
    frames = [rng.integers(0, 256, hw, dtype=np.uint8) for _ in range(3)]
    plain = AttentionScorer.from_checkpoint(SHIPPED_CHECKPOINT, threads=1, min_frames=5)
    m = [plain.score_frame(f) for f in frames]
    for w in (0.0, 0.5):
        mm = _MaskMaker(RunConfig(mask="learned", attention_neighbour_min=w, threads=1), None, hw)
        for k, f in enumerate(frames):
            mask, scores, cells, _ = mm(k, f)
            expect = (1 - w) * m[k] + w * neighbourhood_min(m[k])
            np.testing.assert_allclose(scores, expect / expect.sum(), rtol=1e-12)
            np.testing.assert_array_equal(cells, select_cells(scores, 0.51, hw))
    assert RunConfig().attention_neighbour_min == 0.5


def test_track_settings_out_of_range_are_input_errors():
    from ldyno.errors import InputError
    from ldyno.pipeline import RunConfig
    with pytest.raises(InputError, match="track_outside_sigma_scale must be >= 1"):
        RunConfig(track_outside_sigma_scale=0.5).validate()
    with pytest.raises(InputError, match="track_keep_ratio must be in"):
        RunConfig(track_keep_ratio=0.0).validate()
    assert RunConfig(track_keep_ratio=1.0, track_outside_sigma_scale=3.0).validate().track_outside_sigma_scale == 3.0


def test_new_tracks_start_on_the_top_cells_inside_the_keep_mask_by_default():
    """RunConfig's default track_keep_ratio (0.2) under keep 0.51: the learned mask's tracks start on its top-scored
    cells (nested in the kept ones), the random control's on its held draw at that area; the full image has no track
    mask, so the full-image VIO (and the training proxies made from it) does not change."""
    from ldyno.pipeline import RunConfig, _MaskMaker
    rng = np.random.default_rng(5)
    hw = (480, 752)
    frames = [rng.integers(0, 256, hw, dtype=np.uint8) for _ in range(2)]
    learned = _MaskMaker(RunConfig(mask="learned", threads=1), None, hw)
    for k, f in enumerate(frames):
        keep, scores, cells, _ = learned(k, f)
        tracks = learned.track_mask(keep, scores)
        assert abs(keep.mean() - 0.51) < 0.03 and abs(tracks.mean() - 0.2) < 0.03
        assert not np.any(tracks & ~keep)
        np.testing.assert_array_equal(tracks, cells_to_mask(select_cells(scores, 0.2, hw), hw))
    rand = _MaskMaker(RunConfig(mask="random", seed=2), None, hw)
    keep, _, _, _ = rand(0, frames[0])
    tracks = rand.track_mask(keep, None)
    assert abs(tracks.mean() - 0.2) < 0.03 and not np.any(tracks & ~keep)
    assert _MaskMaker(RunConfig(mask="none"), None, hw).track_mask(None, None) is None


def test_a_spread_selection_gives_every_region_its_share_of_the_area():
    """Scores high only in the top-left quarter: the plain top 20 % lies there alone; spread over 3 × 3 regions
    each region takes 20 % of its cells (8 of its 40 on a 15 × 24 grid), the highest-scoring ones there; cells
    outside ``allowed`` are never taken, and a region without allowed cells leaves its share to the best cells left
    anywhere; one region is the plain selection."""
    from frontend.masking import select_cells_spread
    hw = (480, 752)
    rng = np.random.default_rng(7)
    s = 0.01 * rng.random((15, 24))
    s[:7, :12] += 1.0
    plain = select_cells(s, 0.2, hw)
    assert plain.sum() == 72 and not plain[7:, :].any() and not plain[:, 12:].any()
    spread = select_cells_spread(s, 0.2, hw, 3)
    blocks = [spread[5 * i:5 * i + 5, 8 * j:8 * j + 8] for i in range(3) for j in range(3)]
    assert [int(b.sum()) for b in blocks] == [8] * 9
    b = s[10:15, 16:24]                                   # the bottom-right region: its own top 8 cells
    np.testing.assert_array_equal(blocks[8], b >= np.sort(b.ravel())[-8])
    np.testing.assert_array_equal(select_cells_spread(s, 0.2, hw, 1), plain)
    allowed = np.ones_like(plain)
    allowed[10:, 16:] = False                             # the bottom-right region may take nothing
    sp = select_cells_spread(s, 0.2, hw, 3, allowed=allowed)
    assert sp.sum() == 72 and not sp[10:, 16:].any()
    assert sp[:7, :12].sum() == spread[:7, :12].sum() + 8  # its 8 cells went to the best cells left (top left)
    with pytest.raises(FrontendError, match="regions must be in"):
        select_cells_spread(s, 0.2, hw, 16)


def test_spread_track_cells_stay_inside_the_keep_cells_for_learned_and_random_alike():
    from ldyno.errors import InputError
    from ldyno.pipeline import RunConfig, _MaskMaker
    rng = np.random.default_rng(5)
    hw = (480, 752)
    frame = rng.integers(0, 256, hw, dtype=np.uint8)
    for mask in ("learned", "random"):
        mm = _MaskMaker(RunConfig(mask=mask, track_spread_regions=3, threads=1, seed=2), None, hw)
        keep, scores, cells, _ = mm(0, frame)
        tracks = mm.track_mask(keep, scores, cells)
        assert abs(tracks.mean() - 0.2) < 0.03 and not np.any(tracks & ~keep)
        thirds = [tracks[160 * i:160 * (i + 1), 250 * j:250 * (j + 1)].mean() for i in range(3) for j in range(3)]
        assert min(thirds) > 0.05, thirds                 # every region holds part of the track area
    with pytest.raises(InputError, match="track_spread_regions must be an integer >= 1"):
        RunConfig(track_spread_regions=0).validate()


def test_a_track_area_wider_than_the_keep_mask_is_said_in_the_log(caplog):
    import logging

    from ldyno.pipeline import RunConfig, _MaskMaker
    hw = (480, 752)
    with caplog.at_level(logging.WARNING, logger="ldyno.pipeline"):
        _MaskMaker(RunConfig(mask="random", keep_ratio=0.1), None, hw)          # default track area 0.2 > 0.1
    assert "may start outside the keep mask" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="ldyno.pipeline"):
        _MaskMaker(RunConfig(mask="random"), None, hw)                          # 0.2 inside 0.51: nothing said
    assert caplog.text == ""


def test_tracks_start_anywhere_during_the_warm_up_then_on_the_track_area():
    """track_warmup_s: frames less than that after the first one seed their tracks on the whole image (any mask
    kind; with track_warmup_area keep_mask in the keep mask), later frames on the track area (here the random
    control's held draw at 0.2); the keep mask itself is unchanged throughout, and with no mask nothing changes."""
    from types import SimpleNamespace

    from ldyno.pipeline import RunConfig, _MaskMaker
    hw = (480, 752)
    t_ns = np.arange(10, dtype=np.int64) * 50_000_000 + 7       # 20 Hz
    seq = SimpleNamespace(images=SimpleNamespace(t_ns=t_ns))
    frames = SimpleNamespace(load=lambda k: np.zeros(hw, np.uint8))

    def seeded(cfg):
        mm = _MaskMaker(cfg, seq, hw)
        out = []
        for res in mm.ahead(frames, np.arange(2, 10), lambda k, img, m: None,
                            track=lambda img, feat, seed, keep: (None if seed is None else seed.mean(),
                                                                 None if keep is None else keep.mean()),
                            warm_up_s=cfg.track_warmup_s if cfg.mask != "none" else 0.0):
            out.append(res[-1])
        return out

    out = seeded(RunConfig(mask="random", track_warmup_s=0.2))      # frames 2..9: 0, 50, … 350 ms after frame 2
    assert [s for s, _ in out[:4]] == [1.0] * 4                      # 0-150 ms: the whole image
    assert all(abs(s - 0.2) < 0.02 for s, _ in out[4:])              # from 200 ms: the held draw at 0.2
    assert all(abs(k - 0.51) < 0.02 for _, k in out)                 # the keep mask never changes
    assert all(abs(s - 0.2) < 0.02 for s, _ in seeded(RunConfig(mask="random")))          # default: no warm-up
    keep = seeded(RunConfig(mask="random", track_warmup_s=0.2, track_warmup_area="keep_mask"))
    assert all(abs(s - 0.51) < 0.02 for s, _ in keep[:4]) and all(abs(s - 0.2) < 0.02 for s, _ in keep[4:])
    with pytest.raises(Exception, match="track_warmup_area"):
        RunConfig(track_warmup_area="floor").validate()
    assert seeded(RunConfig(mask="none", track_warmup_s=0.2)) == [(None, None)] * 8       # no mask: as before
    with pytest.raises(Exception, match="track_warmup_s"):
        RunConfig(track_warmup_s=-1.0).validate()


def test_the_warm_up_from_the_still_end_covers_the_imus_still_start():
    """track_warmup_from still_end: the warm-up is the still start the IMU shows (closed form: 200 Hz, still for
    3 s with rotor-like vibration, then a yaw swing; found within -0.25/+0.15 s, as init auto finds it) plus
    track_warmup_s; from the first frame it is track_warmup_s alone; a moving start has none to add; no mask, no
    warm-up; an unknown origin is an error."""
    from backend.imu import ImuSamples
    from ldyno.pipeline import RunConfig, track_warmup_span_s

    def _still_then_turning(still_s: float) -> ImuSamples:
        rng = np.random.default_rng(0)
        t = np.arange(0, int(12e9) + 1, 5_000_000, dtype=np.int64)
        gyro = rng.normal(0, 0.024, (len(t), 3))
        accel = np.tile([0.0, 0.0, 9.81], (len(t), 1)) + rng.normal(0, 0.5, (len(t), 3))
        moving = t * 1e-9 >= still_s                 # a 1 Hz yaw swing of ±0.3 rad/s and sideways wobble
        swing = np.sin(2 * np.pi * (t[moving] * 1e-9 - still_s) + 0.5)
        gyro[moving, 2] += 0.3 * swing
        accel[moving, 1] += 1.0 * swing
        return ImuSamples(t, gyro, accel)
    still = _still_then_turning(3.0)
    span = track_warmup_span_s(RunConfig(track_warmup_s=8.0, track_warmup_from="still_end"), still, 0)
    assert 3.0 - 0.25 + 8.0 <= span <= 3.0 + 0.15 + 8.0, span
    assert track_warmup_span_s(RunConfig(track_warmup_s=8.0), still, 0) == 8.0
    assert track_warmup_span_s(RunConfig(track_warmup_s=8.0, track_warmup_from="still_end"),
                               _still_then_turning(0.0), 0) == 8.0
    assert track_warmup_span_s(RunConfig(), still, 0) == 0.0                              # the default: off
    assert track_warmup_span_s(RunConfig(mask="none", track_warmup_s=8.0, track_warmup_from="still_end"),
                               still, 0) == 0.0
    with pytest.raises(Exception, match="track_warmup_from"):
        RunConfig(track_warmup_from="take_off").validate()
