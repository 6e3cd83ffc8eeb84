"""Training pieces: epipolar consistency labels, losses, time split, augmentation, SO(3) helpers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from backend.vio import VioConfig
from ldyno.data.sequence import CameraModel
from ldyno.training.averaging import WeightAverage
from ldyno.training.config import AugmentConfig, ConsistencyConfig, TrainConfig
from ldyno.training.consistency import cell_labels, cell_targets, epipolar_error_px
from ldyno.training.dataset import SequenceData, make_batch, photometric_augment, split_windows
from ldyno.training.geometry import pose_errors, so3_exp, so3_log
from ldyno.training.losses import consistency_loss, pose_loss

CAM = CameraModel(width=752, height=480, K=np.array([[458.0, 0, 367.0], [0, 457.0, 248.0], [0, 0, 1]]),
                  distortion_model="radtan", distortion=np.array([-0.28, 0.07, 2e-4, 2e-5]),
                  T_body_cam=np.eye(4), rate_hz=20.0)


def test_so3_round_trip_and_pose_errors():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(50, 3)) * 0.7
    np.testing.assert_allclose(so3_log(so3_exp(r)), r, atol=1e-9)
    R = so3_exp(r)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.tile(np.eye(3), (50, 1, 1)), atol=1e-12)
    a = np.array([0.1, 0, 0, 0, 0, 0.0])
    b = np.array([0.1, 0.03, -0.04, 0, 0, np.radians(2.0)])
    te, re = pose_errors(a, b)
    assert te == pytest.approx(0.05) and re == pytest.approx(2.0)


def _scene(T_c0_c1: np.ndarray, n: int = 200, seed: int = 0):
    """Points in front of camera 1 projected into both cameras (distorted pixels)."""
    rng = np.random.default_rng(seed)
    p1 = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1.2, 1.2, n), rng.uniform(2, 6, n)])
    p0 = p1 @ T_c0_c1[:3, :3].T + T_c0_c1[:3, 3]
    kp0 = CAM.distort_normalized(p0[:, :2] / p0[:, 2:])
    kp1 = CAM.distort_normalized(p1[:, :2] / p1[:, 2:])
    return kp0, kp1


@pytest.mark.parametrize("t", [[0.05, -0.01, 0.02], [0.0005, 0.0, 0.0]])
def test_epipolar_error_static_points_consistent_moved_points_not(t):
    rel6 = np.array([*t, 0.01, -0.02, 0.005])
    T = np.eye(4)
    T[:3, :3] = so3_exp(rel6[3:])
    T[:3, 3] = rel6[:3]
    kp0, kp1 = _scene(T)
    e = epipolar_error_px(CAM.undistort_points(kp0), CAM.undistort_points(kp1), rel6, CAM.fx, 0.002)
    assert e.max() < 0.5 if np.linalg.norm(t) < 0.002 else e.max() < 1e-6
    # an independently moving object: shift frame-0 observations of half the points by 10 px
    moved = kp0.copy()
    moved[::2] += np.array([10.0, 0.0]) if t[0] < 0.01 else np.array([0.0, 10.0])
    e2 = epipolar_error_px(CAM.undistort_points(moved), CAM.undistort_points(kp1), rel6, CAM.fx, 0.002)
    assert np.median(e2[::2]) > 3.0
    np.testing.assert_allclose(e2[1::2], e[1::2], atol=1e-9)


def test_cell_labels_mark_the_moving_cells():
    rel6 = np.array([0.05, 0.0, 0.0, 0.0, 0.01, 0.0])
    T = np.eye(4)
    T[:3, :3] = so3_exp(rel6[3:])
    T[:3, 3] = rel6[:3]
    kp0, kp1 = _scene(T, n=400, seed=1)
    inside = kp1[:, 0] < 376                       # left half of frame 1 is "moving"
    kp0 = kp0.copy()
    kp0[inside] += np.array([0.0, 8.0])            # vertical motion: violates the horizontal-baseline epipolar lines
    target, weight = cell_labels(kp0, kp1, CAM, rel6, (15, 24), ConsistencyConfig())
    assert target.shape == weight.shape == (15, 24)
    cc = ConsistencyConfig()
    left, right = weight[:, :11] >= 1, weight[:, 13:] >= 1
    assert left.sum() > 20 and right.sum() > 20
    assert target[:, :11][left].mean() < 0.1 and target[:, 13:][right].mean() > 0.95
    labelled = weight >= 1
    assert np.all(weight[~labelled] == np.float32(cc.unlabelled_weight))
    assert np.all(target[~labelled] == cc.unlabelled_target)
    np.testing.assert_allclose(weight[labelled], 1 + (cc.inconsistent_weight - 1) * (1 - target[labelled]), rtol=1e-6)
    assert weight[:, :11][left].mean() > 0.9 * cc.inconsistent_weight


def test_cell_targets_count_rule_and_summed_gaps():
    cc = ConsistencyConfig(inconsistent_cell_count=2, unlabelled_target=0.25, inconsistent_weight=4.0)
    n_cons = np.array([[10.0, 10.0, 0.0, 3.0]])
    n_inc = np.array([[1.0, 2.0, 0.0, 0.0]])
    target, weight = cell_targets(n_cons, n_inc, cc)
    np.testing.assert_allclose(target, [[10 / 11, 0.0, 0.25, 1.0]], rtol=1e-6)   # 2 inconsistent: the cell is out
    np.testing.assert_allclose(weight, [[1 + 3 / 11, 4.0, cc.unlabelled_weight, 1.0]], rtol=1e-6)
    off, _ = cell_targets(n_cons, n_inc, dataclasses.replace(cc, inconsistent_cell_count=0))
    np.testing.assert_allclose(off, [[10 / 11, 10 / 12, 0.25, 1.0]], rtol=1e-6)
    # counts from two gaps add up before the rule: one inconsistent match in each makes two
    t2, _ = cell_targets(np.array([[5.0]]) + np.array([[5.0]]), np.array([[1.0]]) + np.array([[1.0]]), cc)
    assert t2[0, 0] == 0.0
    with pytest.raises(Exception, match="label_gaps"):
        TrainConfig(consistency=ConsistencyConfig(label_gaps=(8, 8))).validate()
    with pytest.raises(Exception, match="label_gaps"):
        TrainConfig(consistency=ConsistencyConfig(label_gaps=(0, 4))).validate()


def test_losses():
    mc = TrainConfig().model
    proxy = torch.zeros(2, 3, 6)
    pred = proxy.clone()
    assert pose_loss(pred, proxy, mc, 1.0).item() == 0.0
    pred[..., 0] = mc.t_scale_m                   # one unit of error on tx everywhere
    pred[..., 5] = 2 * mc.r_scale_rad             # two units on rz
    assert pose_loss(pred, proxy, mc, 0.5).item() == pytest.approx(1 / 3 + 0.5 * 4 / 3)
    logits = torch.tensor([[[[10.0, -10.0], [0.0, 3.0]]]])
    target = torch.tensor([[[[1.0, 0.0], [1.0, 0.0]]]])
    weight = torch.tensor([[[[1.0, 1.0], [0.0, 0.0]]]])
    assert consistency_loss(logits, target, weight).item() == pytest.approx(np.log1p(np.exp(-10)), rel=1e-2)
    assert consistency_loss(logits, target, torch.zeros_like(weight)).item() == 0.0


def _fake(n_frames: int, name: str = "s") -> SequenceData:
    f = np.arange(n_frames, dtype=np.uint8)[:, None, None] * np.ones((1, 24, 32), np.uint8)
    return SequenceData(name, f, np.arange(n_frames - 1, dtype=np.float32)[:, None].repeat(6, 1), None, None, None)


def test_split_by_time_no_shared_frames():
    cfg = dataclasses.replace(TrainConfig(), window=4, val_fraction=0.25)
    data = [_fake(40), _fake(21, "b")]
    train, val = split_windows(data, cfg)
    for si, d in enumerate(data):
        tr_frames = {s + k for (j, s) in train if j == si for k in range(4)}
        va_frames = {s + k for (j, s) in val if j == si for k in range(4)}
        assert tr_frames and va_frames and max(tr_frames) < min(va_frames)
        va_pairs = [s + k for (j, s) in val if j == si for k in range(3)]
        assert len(va_pairs) == len(set(va_pairs))      # each validation pair counted once
    assert (0, 0) in train and (0, 40 - 10) in val
    batch = make_batch(data, [(0, 3), (1, 5)], 4)
    assert batch["frames"].shape == (2, 4, 24, 32) and batch["gt"] is None
    assert batch["frames"][1, 0, 0, 0].item() == pytest.approx(5 / 255)
    assert batch["proxy"][0, :, 0].tolist() == [3.0, 4.0, 5.0]


def test_windows_with_a_pair_gap_compose_the_proxies():
    from ldyno.training.geometry import T_from_rel6, compose_over_gap, rel6_from_T
    cfg = dataclasses.replace(TrainConfig(), window=3, val_fraction=0.25,
                              model=dataclasses.replace(TrainConfig().model, pair_gap=2))
    rng = np.random.default_rng(2)
    d = _fake(30)
    d.proxy6 = (rng.normal(size=(29, 6)) * [0.05, 0.05, 0.05, 0.02, 0.02, 0.02]).astype(np.float32)
    d.cell_target = np.arange(29, dtype=np.float32)[:, None, None] * np.ones((1, 2, 3), np.float32)
    d.cell_weight = np.ones_like(d.cell_target)
    train, val = split_windows([d], cfg)
    assert max(s for _, s in train) + 4 < min(s for _, s in val)    # windows span 5 frames, no frame shared
    batch = make_batch([d], [(0, 6)], 3, gap=2)                     # frames 6, 8, 10
    assert [round(v * 255) for v in batch["frames"][0, :, 0, 0].tolist()] == [6, 8, 10]
    assert batch["cell_target"][0, :, 0, 0].tolist() == [7.0, 9.0]   # the targets of frames 8 and 10
    T = T_from_rel6(d.proxy6.astype(np.float64))
    want = rel6_from_T(np.stack([T[6] @ T[7], T[8] @ T[9]]))
    np.testing.assert_allclose(batch["proxy"][0].numpy(), want, atol=1e-6)
    np.testing.assert_allclose(compose_over_gap(d.proxy6, 2)[[6, 8]], want, atol=1e-6)
    np.testing.assert_array_equal(compose_over_gap(d.proxy6, 1), d.proxy6)


def test_photometric_augment_is_seeded_and_pixelwise():
    x = torch.rand(2, 3, 24, 32)
    a = photometric_augment(x, AugmentConfig(), torch.Generator().manual_seed(1))
    b = photometric_augment(x, AugmentConfig(), torch.Generator().manual_seed(1))
    torch.testing.assert_close(a, b)
    assert a.min() >= 0 and a.max() <= 1 and not torch.equal(a, x)
    # without noise each frame is a monotonic per-pixel map of its input: geometry untouched
    c = photometric_augment(x, dataclasses.replace(AugmentConfig(), noise_std=0.0), torch.Generator().manual_seed(2))
    for i in range(2):
        for j in range(3):
            order = torch.argsort(x[i, j].flatten())
            vals = c[i, j].flatten()[order]
            assert torch.all(vals[1:] >= vals[:-1] - 1e-6)


def test_the_vio_start_state_cache_keys_on_the_estimators_config(tmp_path, monkeypatch):
    from types import SimpleNamespace

    import ldyno.proxies as proxies
    from ldyno.pipeline import RunConfig
    from ldyno.training.loop import cached_vio_estimate
    n = 4
    states = SimpleNamespace(t_ns=np.arange(n, dtype=np.int64), T_world_body=np.tile(np.eye(4), (n, 1, 1)),
                             velocity=np.zeros((n, 3)), gyro_bias=np.zeros((n, 3)), accel_bias=np.zeros((n, 3)))
    calls = []
    monkeypatch.setattr(proxies, "vio_estimate", lambda seq: calls.append(seq.name) or states)
    imu = SimpleNamespace(t_ns=np.arange(10, dtype=np.int64), gyro_rad_s=np.zeros((10, 3)), accel_m_s2=np.zeros((10, 3)))
    seq = SimpleNamespace(name="s", path=str(tmp_path), imu=imu,
                          require_images=lambda: SimpleNamespace(t_ns=np.arange(n, dtype=np.int64)))
    cached_vio_estimate(seq, tmp_path / "cache")
    cached_vio_estimate(seq, tmp_path / "cache")
    assert calls == ["s"]                              # the second call read the cache
    monkeypatch.setattr(proxies, "vio_estimate_config", lambda: RunConfig(mask="none", backend="vio", max_frames=3))
    est = cached_vio_estimate(seq, tmp_path / "cache")
    assert calls == ["s", "s"]                         # another estimator config is another entry
    np.testing.assert_array_equal(est.t_ns, states.t_ns)


def test_mirror_batch_mirrors_images_labels_and_motion_consistently():
    """A mirrored window is the window of the mirrored world: the pair motion of S·T·S (S = diag(−1, 1, 1)), checked
    by projecting points (principal point at the image centre) through both and flipping the first projection."""
    from ldyno.training.dataset import mirror_batch
    from ldyno.training.geometry import T_from_rel6, rel6_from_T
    rng = np.random.default_rng(3)
    rel = np.concatenate([rng.normal(0, 0.05, (2, 3, 3)), rng.normal(0, 0.02, (2, 3, 3))], -1)   # (B=2, P=3, 6)
    frames = torch.from_numpy(rng.random((2, 4, 6, 10)).astype(np.float32))
    target = torch.from_numpy(rng.random((2, 3, 2, 5)).astype(np.float32))
    batch = {"frames": frames, "proxy": torch.from_numpy(rel), "gt": None, "cell_target": target,
             "cell_weight": target * 2}
    out = mirror_batch(batch, torch.tensor([True, False]))
    assert out["gt"] is None
    assert torch.equal(out["frames"][0], frames[0].flip(-1)) and torch.equal(out["frames"][1], frames[1])
    assert torch.equal(out["cell_target"][0], target[0].flip(-1)) and torch.equal(out["cell_weight"][1], target[1] * 2)
    assert torch.equal(out["proxy"][1], batch["proxy"][1])
    S = np.diag([-1.0, 1.0, 1.0, 1.0])
    for p in range(3):
        T = T_from_rel6(rel[0, p])
        np.testing.assert_allclose(out["proxy"][0, p].numpy(), rel6_from_T(S @ T @ S), atol=1e-12)
        X = np.c_[rng.uniform(-1, 1, (20, 2)), rng.uniform(2, 4, 20), np.ones(20)]   # points in camera 1
        x1 = X[:, :2] / X[:, 2:3]
        Y = (T @ X.T).T                                                                # the same points in camera 0
        x0 = Y[:, :2] / Y[:, 2:3]
        Tm = T_from_rel6(out["proxy"][0, p].numpy())
        Ym = (Tm @ (S @ X.T)).T                     # the mirrored world seen through the mirrored motion
        np.testing.assert_allclose(Ym[:, :2] / Ym[:, 2:3], x0 * [-1, 1], atol=1e-12)
        assert np.allclose((S @ X.T).T[:, 0] / X[:, 2], -x1[:, 0])
    assert mirror_batch(batch, torch.tensor([False, False])) is batch



def test_weight_average_closed_form():
    """avg_n = d_n·avg_{n−1} + (1 − d_n)·w_n with d_n = min(decay, (1 + n)/(10 + n)); integer buffers copied."""
    net = torch.nn.Sequential(torch.nn.Linear(2, 1), torch.nn.BatchNorm1d(1))
    with torch.no_grad():
        net[0].weight.fill_(1.0)
    avg = WeightAverage(net, decay=0.5)
    expect, ws = 1.0, [3.0, -1.0, 5.0, 2.0]
    for n, w in enumerate(ws):
        d = min(0.5, (1 + n) / (10 + n))             # 0.1, 0.1818..., 0.25, 0.3077...
        with torch.no_grad():
            net[0].weight.fill_(w)
            net[1].num_batches_tracked.fill_(7 + n)
        avg.update(net)
        expect = d * expect + (1 - d) * w
        assert avg.state["0.weight"][0, 0].item() == pytest.approx(expect, abs=1e-6)
    assert expect == pytest.approx(0.1 * 0.1818181818 * 0.25 * 0.3076923 * 1.0 + 0.9 * 0.1818181818 * 0.25
                                   * 0.3076923 * 3 - 0.8181818 * 0.25 * 0.3076923 + 0.75 * 0.3076923 * 5
                                   + 0.6923077 * 2, abs=1e-5)
    assert avg.state["1.num_batches_tracked"].item() == 10 and avg.updates == 4
    other = torch.nn.Sequential(torch.nn.Linear(2, 1), torch.nn.BatchNorm1d(1))
    assert avg.copy_to(other)[0].weight[0, 0].item() == pytest.approx(expect, abs=1e-6)
    assert net[0].weight[0, 0].item() == 2.0                # the trained weights are left alone
    with pytest.raises(ValueError, match="decay"):
        WeightAverage(net, decay=1.0)


def test_defaults_are_the_shipped_recipe():
    """`ldyno-vio train` without --config trains the shipped checkpoint's way: the recipe file and the checkpoint's
    stored train config both merge onto TrainConfig() without changing a key."""
    from pathlib import Path

    import yaml

    from ldyno.config import merge, to_dict
    from ldyno.model.checkpoint import load_checkpoint
    from ldyno.pipeline import SHIPPED_CHECKPOINT
    from ldyno.proxies import PROXY_VIO_OVERRIDES
    recipe = yaml.safe_load((Path(SHIPPED_CHECKPOINT).parent / "train_synth.yaml").read_text())
    assert to_dict(merge(TrainConfig(), recipe)) == to_dict(TrainConfig())
    stored = load_checkpoint(SHIPPED_CHECKPOINT)["train_config"]
    assert stored == to_dict(TrainConfig())
    # its proxies came from run's VIO with every current default but the window marginals' computation, the
    # landmarks' span, the bias per frame and the observations a new landmark enters with (bitwise)
    assert PROXY_VIO_OVERRIDES == {"vio": VioConfig(window_marginals="each", landmark_every=3, landmark_max_obs=10,
                                                    bias_every=1, landmark_new_obs=10)}
    assert TrainConfig().lr == 1e-4 and TrainConfig().consistency.inconsistent_weight == 8.0   # not vacuous
    assert TrainConfig().objective == "consistency" and TrainConfig().model.input_width == 384   # not vacuous
