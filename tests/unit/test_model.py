"""LdynoNet: shapes, real spatial attention, checkpoints and the inference scorer's error paths."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from ldyno.errors import InputError
from ldyno.model import LdynoNet, ModelConfig
from ldyno.model.checkpoint import checkpoint_bytes, weights_sha256
from ldyno.model.config import to_dict
from ldyno.model.inference import AttentionScorer, ScoreFilter, benchmark
from ldyno.model.net import count_parameters

TINY = ModelConfig(input_width=32, input_height=24, encoder_channels=(8, 8), stride=8, feature_channels=16,
                   attention_heads=2, attention_ff=32, descriptor_dim=16, lstm_hidden=16)


def _save(path, model: LdynoNet) -> None:
    path.write_bytes(checkpoint_bytes({"model_config": to_dict(model.cfg), "state_dict": model.state_dict()}))


def test_default_model_size_and_shapes():
    cfg = ModelConfig()
    model = LdynoNet(cfg)
    assert count_parameters(model) < 5_000_000
    assert cfg.grid_shape == (15, 24)
    out = model(torch.rand(2, 3, cfg.input_height, cfg.input_width))
    assert out.pose.shape == (2, 2, 6)
    assert out.scores.shape == out.logits.shape == (2, 2, 15, 24)
    sums = out.scores.sum(dim=(-1, -2))
    torch.testing.assert_close(sums, torch.ones_like(sums))


def test_config_validation_names_the_problem():
    with pytest.raises(InputError, match="stride"):
        dataclasses.replace(ModelConfig(), stride=8).validate()       # three stages need 2 ** 4 = 16
    with pytest.raises(InputError, match="multiple of stride"):
        dataclasses.replace(ModelConfig(), input_width=376).validate()  # 376 = 23.5 × 16


def _centred_log_change(scorer, a0, a1, b0, b1):
    d = np.log(scorer.scores(b0, b1)) - np.log(scorer.scores(a0, a1))
    return np.abs(d - np.median(d))


@pytest.mark.parametrize("seed", [0, 1])
def test_attention_is_spatial_and_local(seed):
    """Perturbing one 32×32 region (= 4×4 cells) changes those cells' scores far more than the others'."""
    torch.manual_seed(seed)
    scorer = AttentionScorer(LdynoNet(ModelConfig()))
    rng = np.random.default_rng(seed)
    img0 = rng.integers(0, 256, (120, 192), dtype=np.uint8)
    img1 = np.roll(img0, 2, axis=1)
    s = scorer.scores(img0, img1)
    assert s.shape == scorer.grid_shape == (15, 24)
    assert s.dtype == np.float64 and abs(s.sum() - 1.0) < 1e-9 and np.all(s > 0)
    assert s.max() / s.min() > 1.05, "scores are constant: no attention"
    p0, p1 = img0.copy(), img1.copy()
    p1[40:72, 64:96] = 255 - p1[40:72, 64:96]          # cells rows 5..8, cols 8..11
    d = _centred_log_change(scorer, img0, img1, p0, p1)
    inside = np.zeros_like(d, bool)
    inside[5:9, 8:12] = True
    far = np.ones_like(d, bool)
    far[3:11, 6:14] = False                             # exclude the receptive-field halo
    assert d[inside].mean() > 5 * d[far].mean(), (d[inside].mean(), d[far].mean())


def test_scorer_resizes_full_size_frames_and_keeps_other_aspect_ratios():
    torch.manual_seed(0)
    cfg = ModelConfig()
    scorer = AttentionScorer(LdynoNet(cfg))
    rng = np.random.default_rng(3)
    big0 = rng.integers(0, 256, (480, 752), dtype=np.uint8)
    big1 = np.roll(big0, 3, axis=0)
    import cv2
    small = [cv2.resize(b, (cfg.input_width, cfg.input_height), interpolation=cv2.INTER_AREA) for b in (big0, big1)]
    np.testing.assert_allclose(scorer.scores(big0, big1), scorer.scores(*small), rtol=1e-6)
    assert scorer.grid_for((480, 752)) == cfg.grid_shape == (15, 24)
    # another aspect ratio: an input of about the same area with the frame's shape, each side a multiple of 16
    assert cfg.input_size_for((376, 1241)) == (544, 160) and scorer.grid_for((376, 1241)) == (10, 34)
    assert cfg.input_size_for((512, 512)) == (304, 304)
    kitti = rng.integers(0, 256, (2, 376, 1241), dtype=np.uint8)
    s = scorer.scores(kitti[0], kitti[1])
    assert s.shape == (10, 34) and abs(s.sum() - 1.0) < 1e-9 and np.all(s > 0)
    wide = [torch.from_numpy(cv2.resize(k, (544, 160), interpolation=cv2.INTER_AREA)).float().div(255)[None, None]
            for k in kitti]
    with torch.inference_mode():
        direct = scorer.model.attend(*wide)[0][0].double().numpy()
    np.testing.assert_allclose(s, direct / direct.sum(), rtol=1e-6)      # = the network on the resized pair
    with pytest.raises(InputError, match="previous frame"):
        scorer.scores(np.zeros((480, 752)), big1)
    with pytest.raises(InputError, match="previous frame is 376x240"):
        scorer.scores(np.zeros((240, 376), np.uint8), big1)
    with pytest.raises(InputError, match="smaller than one 16-pixel cell"):
        scorer.scores(np.zeros((8, 752), np.uint8), np.zeros((8, 752), np.uint8))


def test_position_encoding_of_the_trained_grid_is_the_buffer():
    torch.manual_seed(0)
    net = LdynoNet(ModelConfig()).attention
    assert net._position(15, 24) is net.pos
    other = net._position(10, 34)
    assert other.shape == (340, net.pos.shape[1]) and net._position(10, 34) is other     # cached


def test_ema_smoothing():
    torch.manual_seed(0)
    model = LdynoNet(TINY)
    raw = AttentionScorer(model)
    ema = AttentionScorer(model, smoothing=0.5)
    rng = np.random.default_rng(0)
    f = [rng.integers(0, 256, (24, 32), dtype=np.uint8) for _ in range(3)]
    a, b = raw.scores(f[0], f[1]), raw.scores(f[1], f[2])
    np.testing.assert_allclose(ema.scores(f[0], f[1]), a)
    expect = 0.5 * b + 0.5 * a
    np.testing.assert_allclose(ema.scores(f[1], f[2]), expect / expect.sum())
    ema.reset()
    np.testing.assert_allclose(ema.scores(f[1], f[2]), b)
    with pytest.raises(InputError, match="smoothing"):
        AttentionScorer(model, smoothing=1.0)


def test_temporal_min_keeps_a_cell_out_for_min_frames():
    """A cell that scores low once stays low for exactly min_frames frames (hand-computed grids)."""
    flat = np.full((2, 3), 1.0)
    dip = flat.copy()
    dip[0, 1] = 0.1                       # the cell (0, 1) looks inconsistent in this frame only
    filt = ScoreFilter(min_frames=3)
    outs = [filt(g) for g in (flat, dip, flat, flat, flat)]
    held = np.full((2, 3), 1 / 6)          # min of the normalised grids flat/6 and dip/5.1
    held[0, 1] = 0.1 / 5.1
    for k, out in enumerate(outs):
        assert out.sum() == pytest.approx(1.0, abs=1e-12)
        expect = held if k in (1, 2, 3) else flat   # frames 1..3 still hold the dip in their last 3 frames
        np.testing.assert_allclose(out, expect / expect.sum(), rtol=1e-12)
        assert (out[0, 1] < out[0, 0]) == (k in (1, 2, 3))
    filt.reset()
    np.testing.assert_allclose(filt(flat), flat / flat.sum())


def test_temporal_filter_smooths_first_then_takes_the_minimum():
    rng = np.random.default_rng(1)
    raw = [rng.uniform(0.1, 1.0, (3, 4)) for _ in range(4)]
    filt = ScoreFilter(smoothing=0.5, min_frames=2)
    e, ema, got = None, [], []
    for r in raw:                          # the EMA of normalised grids, by hand
        x = r if e is None else 0.5 * r + 0.5 * e
        e = x / x.sum()
        ema.append(e)
        got.append(filt(r))
    for k in range(4):
        m = ema[k] if k == 0 else np.minimum(ema[k], ema[k - 1])
        np.testing.assert_allclose(got[k], m / m.sum(), rtol=1e-12)
    # min_frames 1 is the EMA alone, smoothing 0 and min_frames 1 the normalised raw grid
    one = ScoreFilter(smoothing=0.5)
    np.testing.assert_allclose([one(r) for r in raw], ema, rtol=1e-12)
    none = ScoreFilter()
    np.testing.assert_allclose(none(raw[2]), raw[2] / raw[2].sum(), rtol=1e-12)
    for bad in (0, -1, 2.5, True):
        with pytest.raises(InputError, match="min_frames"):
            ScoreFilter(min_frames=bad)


@pytest.mark.parametrize("smoothing, min_frames, neighbour_min, bad_key",
                         [(1.0, 5, 0.0, 0), (-0.1, 5, 0.0, 0), (True, 5, 0.0, 0), (0.5, 0, 0.0, 1), (0.5, 2.5, 0.0, 1),
                          (0.5, True, 0.0, 1), (0.5, 5, -0.1, 2), (0.5, 5, 1.5, 2), (0.5, 5, True, 2)])
def test_the_score_rule_is_checked_alike_by_run_train_and_the_filter(smoothing, min_frames, neighbour_min, bad_key):
    """One range check for the three places that configure the score filter; each error names its own key."""
    from ldyno.pipeline import RunConfig
    from ldyno.training.config import TrainConfig
    cases = [(lambda: ScoreFilter(smoothing, min_frames, neighbour_min),
              ("attention smoothing", "attention min_frames", "attention neighbour_min")),
             (lambda: RunConfig(attention_smoothing=smoothing, attention_min_frames=min_frames,
                                attention_neighbour_min=neighbour_min).validate(),
              ("attention_smoothing", "attention_min_frames", "attention_neighbour_min")),
             (lambda: TrainConfig(val_smoothing=smoothing, val_min_frames=min_frames,
                                  val_neighbour_min=neighbour_min).validate(),
              ("train.val_smoothing", "train.val_min_frames", "train.val_neighbour_min"))]
    for make, keys in cases:
        with pytest.raises(InputError, match=keys[bad_key]):
            make()
    ScoreFilter(0.5, 5, 1.0)
    RunConfig(attention_smoothing=0.5, attention_min_frames=5, attention_neighbour_min=1.0).validate()
    TrainConfig(val_smoothing=0.5, val_min_frames=5, val_neighbour_min=1.0).validate()


def test_the_neighbourhood_minimum_lowers_the_cells_beside_a_low_one():
    """A 4×5 grid with one low cell: with weight w every cell of its 3×3 neighbourhood (border cells: the neighbours
    they have) becomes (1 − w)·itself + w·low, the others stay; then the grid is normalised (hand-computed)."""
    grid = np.full((4, 5), 0.05)
    grid[0, 4] = 0.2                      # a corner cell, high
    grid[2, 1] = 0.01                     # the low cell (a moving object's)
    flat = grid / grid.sum()
    np.testing.assert_allclose(ScoreFilter()(grid), flat, rtol=1e-12)
    for w in (0.25, 1.0):
        expect = flat.copy()
        for r in (1, 2, 3):
            for c in (0, 1, 2):
                expect[r, c] = (1 - w) * flat[r, c] + w * flat[2, 1]
        expect[0, 4] = (1 - w) * flat[0, 4] + w * flat[0, 3]    # the high corner takes its neighbours' 0.05
        got = ScoreFilter(neighbour_min=w)(grid)
        np.testing.assert_allclose(got, expect / expect.sum(), rtol=1e-12)
        # with a temporal minimum too, the neighbourhood acts on the minimum over the frames
        filt = ScoreFilter(min_frames=2, neighbour_min=w)
        filt(grid)
        np.testing.assert_allclose(filt(np.full((4, 5), 0.05)),
                                   ScoreFilter(neighbour_min=w)(np.minimum(flat, 0.05)), rtol=1e-12)


def test_scorer_applies_the_temporal_minimum():
    torch.manual_seed(0)
    model = LdynoNet(TINY)
    rng = np.random.default_rng(2)
    f = [rng.integers(0, 256, (24, 32), dtype=np.uint8) for _ in range(4)]
    raw = AttentionScorer(model)
    plain = [raw.score_frame(x) for x in f]
    held = AttentionScorer(model, min_frames=2)
    got = [held.score_frame(x) for x in f]
    np.testing.assert_allclose(got[0], plain[0], rtol=1e-12)
    for k in range(1, 4):
        m = np.minimum(plain[k], plain[k - 1])
        np.testing.assert_allclose(got[k], m / m.sum(), rtol=1e-12)


def test_pair_gap_pairs_each_frame_with_the_one_gap_frames_before(tmp_path):
    torch.manual_seed(0)
    model = LdynoNet(dataclasses.replace(TINY, pair_gap=3))
    rng = np.random.default_rng(1)
    f = [rng.integers(0, 256, (24, 32), dtype=np.uint8) for _ in range(8)]
    feed, pair = AttentionScorer(model), AttentionScorer(model)
    for k in range(8):      # frame k with frame max(k − 3, 0): what the training windows and validation see
        np.testing.assert_array_equal(feed.score_frame(f[k]), pair.scores(f[max(k - 3, 0)], f[k]))
    feed.reset()
    np.testing.assert_array_equal(feed.score_frame(f[5]), pair.scores(f[5], f[5]))
    # PoseNet: one pose per pair (k, k+3), each interleaved subsequence f[r::3] in windows
    from ldyno.model.inference import predict_relative_poses
    _save(tmp_path / "g3.pt", model)
    poses = predict_relative_poses(tmp_path / "g3.pt", np.stack(f), window=3)
    assert poses.shape == (5, 6)
    with torch.inference_mode():
        x = torch.from_numpy(np.stack(f[1::3])).float().div_(255.0)[None]    # frames 1, 4, 7: pairs (1,4), (4,7)
        want = model.eval()(x).pose[0].double().numpy()
    np.testing.assert_allclose(poses[[1, 4]], want, rtol=1e-5, atol=1e-6)
    with pytest.raises(InputError, match="pair_gap"):
        dataclasses.replace(TINY, pair_gap=0).validate()


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    model = LdynoNet(TINY)
    _save(tmp_path / "c.pt", model)
    scorer = AttentionScorer.from_checkpoint(tmp_path / "c.pt", expected=TINY)
    assert scorer.grid_shape == (3, 4)
    assert weights_sha256(scorer.model) == weights_sha256(model)


def test_checkpoint_errors(tmp_path):
    with pytest.raises(InputError, match="checkpoint does not exist") as e:
        AttentionScorer.from_checkpoint(tmp_path / "missing.pt")
    assert "missing.pt" in str(e.value)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a readable checkpoint"):
        AttentionScorer.from_checkpoint(tmp_path / "junk.pt")
    torch.save({"hello": 1}, tmp_path / "foreign.pt")
    with pytest.raises(InputError, match="not an ldyno-vio checkpoint"):
        AttentionScorer.from_checkpoint(tmp_path / "foreign.pt")
    model = LdynoNet(TINY)
    _save(tmp_path / "c.pt", model)
    other = dataclasses.replace(TINY, feature_channels=32, lstm_hidden=8)
    with pytest.raises(InputError, match=r"another model config.*feature_channels \(16 vs 32\).*lstm_hidden"):
        AttentionScorer.from_checkpoint(tmp_path / "c.pt", expected=other)
    # weights of one config filed under another config's name
    (tmp_path / "mixed.pt").write_bytes(checkpoint_bytes({"model_config": to_dict(other),
                                                          "state_dict": model.state_dict()}))
    with pytest.raises(InputError, match="weights do not fit its model config"):
        AttentionScorer.from_checkpoint(tmp_path / "mixed.pt")
    (tmp_path / "badkey.pt").write_bytes(checkpoint_bytes({"model_config": {**to_dict(TINY), "depth": 3},
                                                           "state_dict": model.state_dict()}))
    with pytest.raises(InputError, match="unknown key 'depth'"):
        AttentionScorer.from_checkpoint(tmp_path / "badkey.pt")


def test_benchmark_function_runs():
    r = benchmark(threads=1, n=2, warmup=1)
    assert r["threads"] == 1 and r["n"] == 2 and 0 < r["ms_min"] <= r["ms"] <= r["ms_max"]


def test_posenet_output_units():
    """PoseNet outputs are scaled by t_scale_m / r_scale_rad: a zero head gives zero, a bias of 1 gives the unit."""
    model = LdynoNet(TINY)
    with torch.no_grad():
        model.pose.head.weight.zero_()
        model.pose.head.bias.fill_(1.0)
    out = model(torch.rand(1, 3, 24, 32))
    expect = torch.tensor([TINY.t_scale_m] * 3 + [TINY.r_scale_rad] * 3).expand(1, 2, 6)
    torch.testing.assert_close(out.pose, expect)


SHIPPED = Path(__file__).resolve().parents[2] / "ldyno" / "checkpoints" / "ldyno_synth.pt"


def test_shipped_checkpoint_is_small_and_its_attention_is_real():
    assert SHIPPED.is_file(), f"shipped checkpoint missing at {SHIPPED}"
    assert SHIPPED.stat().st_size <= 10 * 1024 * 1024
    # the shipped file is what its documented command trains: the model config of train_synth.yaml
    from ldyno.config import load_yaml
    from ldyno.training.loop import config_from_sources
    documented = config_from_sources(load_yaml(SHIPPED.parent / "train_synth.yaml"), {}).model
    scorer = AttentionScorer.from_checkpoint(SHIPPED, expected=documented)
    assert scorer.grid_shape == (15, 24)
    rng = np.random.default_rng(5)
    img0 = cv2.GaussianBlur(rng.integers(0, 256, (480, 752), dtype=np.uint8), (0, 0), 2.0)
    img1 = np.roll(img0, 4, axis=1)
    s = scorer.scores(img0, img1)
    assert abs(s.sum() - 1) < 1e-9 and s.max() / s.min() > 1.5
    p0, p1 = img0.copy(), img1.copy()
    p1[160:288, 251:376] = np.roll(p1[160:288, 251:376], 12, axis=0)   # an object moving on its own
    d = _centred_log_change(scorer, img0, img1, p0, p1)
    inside = np.zeros_like(d, bool)
    inside[5:9, 8:12] = True
    far = np.ones_like(d, bool)
    far[3:11, 6:14] = False
    assert d[inside].mean() > 3 * d[far].mean(), (d[inside].mean(), d[far].mean())


def test_a_sequence_encodes_each_frame_once_with_the_same_scores():
    """score_frame keeps each frame's encoder output for the next pair (one encoder pass per frame). The shipped model
    on EuRoC-sized frames: the pairwise scores bit for bit, and the network's batched forward pass on the same pairs
    (both images through the encoder as one batch) to float rounding."""
    from ldyno.model.inference import resize_frame
    scorer, pair = AttentionScorer.from_checkpoint(SHIPPED, threads=1), AttentionScorer.from_checkpoint(SHIPPED)
    rng = np.random.default_rng(8)
    base = cv2.GaussianBlur(rng.integers(0, 256, (480, 800), dtype=np.uint8), (0, 0), 2.0)
    f = [np.ascontiguousarray(base[:, 6 * k: 6 * k + 752]) for k in range(4)]
    calls = []
    hook = scorer.model.features.encoder.register_forward_hook(lambda m, i, o: calls.append(o.shape[0]))
    try:
        got = [scorer.score_frame(x) for x in f]
    finally:
        hook.remove()
    assert calls == [1, 1, 1, 1]
    c = scorer.config
    for k in range(4):
        prev = f[max(k - 1, 0)]
        np.testing.assert_array_equal(got[k], pair.scores(prev, f[k]))
        x = torch.from_numpy(np.stack([resize_frame(i, c.input_width, c.input_height) for i in (prev, f[k])]))
        with torch.inference_mode():
            s, _, _ = scorer.model.attend(*(x.float().div(255.0)[:, None]).split(1))
        np.testing.assert_allclose(got[k], s[0].double().numpy(), rtol=1e-5, atol=1e-9)


def test_pose_only_parameters_are_the_ones_logits_do_not_reach():
    """train freezes them for the consistency objective (DDP needs every trainable parameter to get a gradient)."""
    torch.manual_seed(0)
    model = LdynoNet(TINY)
    out = model(torch.rand(2, 3, TINY.input_height, TINY.input_width))
    out.logits.square().sum().backward()
    no_grad = {id(p) for p in model.parameters() if p.grad is None}
    assert no_grad == {id(p) for p in model.pose_only_parameters()} and no_grad
    model.zero_grad(set_to_none=True)
    out = model(torch.rand(2, 3, TINY.input_height, TINY.input_width))
    out.pose.square().sum().backward()
    assert all(p.grad is not None for p in model.pose_only_parameters())


def test_the_traced_network_gives_the_eager_scores_bit_for_bit():
    """``trace=True`` (what ``run`` uses: TorchScript, the GIL released during each pass) scores a sequence
    exactly as the eager modules do, at the trained input size and at another aspect ratio (another grid, whose
    position encoding the trace takes from the eager cache as a constant), one trace per input size."""
    torch.manual_seed(0)
    model = LdynoNet(ModelConfig())
    rng = np.random.default_rng(7)
    frames = [rng.integers(0, 256, (480, 752), dtype=np.uint8) for _ in range(4)]
    kitti = [rng.integers(0, 256, (376, 1241), dtype=np.uint8) for _ in range(2)]
    eager = AttentionScorer(model, min_frames=2, neighbour_min=0.5)
    traced = AttentionScorer(model, min_frames=2, neighbour_min=0.5, trace=True)
    for f in frames:
        np.testing.assert_array_equal(traced.score_frame(f), eager.score_frame(f))
    s = traced.scores(*kitti)
    assert s.shape == (10, 34)
    np.testing.assert_array_equal(s, eager.scores(*kitti))
    assert sorted(traced._nets) == [(160, 544), (240, 384)] and not eager._nets
    # the traced modules are TorchScript, not the eager ones under another name
    enc, sc = traced._nets[(240, 384)]
    assert isinstance(enc, torch.jit.ScriptModule) and isinstance(sc, torch.jit.ScriptModule)
