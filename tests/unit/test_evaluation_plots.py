"""Figures: files exist, have the expected size, and show what they claim (colours, outlines, frames)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from ldyno.errors import InputError
from ldyno.evaluation.metrics import ate_from_arrays
from ldyno.evaluation.plots import (block_keep_to_pixels, choose_plane, overlay_attention, plot_ate_result,
                                    plot_attention_grid, plot_overlay, plot_training_curves, read_numeric_csv,
                                    write_attention_video)


def _png(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None, f"{path} is not a PNG"
    return img


def _distinct_colours(img: np.ndarray) -> int:
    return len(np.unique((img.reshape(-1, 3) // 16).astype(np.int32) @ [256, 16, 1]))


def _result(offset=(0.0, 0.0, 0.0), noise=0.0, n=40):
    a = np.linspace(0, np.pi, n)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.stack([np.cos(a), np.sin(a), 0.02 * np.arange(n)], axis=1)
    est = T.copy()
    est[:, :3, 3] += np.asarray(offset) + noise * np.sin(np.arange(n))[:, None]
    t = 10**18 + np.arange(n, dtype=np.int64) * 10**8
    return ate_from_arrays(t, T, t, est, align="none")


def test_plot_ate_writes_a_two_panel_png(tmp_path: Path):
    res = _result(offset=(0.1, 0, 0), noise=0.05)
    out = plot_ate_result(tmp_path / "ate.png", res, title="test")
    img = _png(out)
    assert img.shape[1] == pytest.approx(11.0 * 110, abs=2) and img.shape[0] == pytest.approx(4.6 * 110, abs=2)
    assert out.stat().st_size > 20_000 and _distinct_colours(img) > 40       # jet-coloured path, not blank
    with pytest.raises(ValueError, match="errors"):
        from ldyno.evaluation.plots import plot_ate
        plot_ate(tmp_path / "x.png", res.ref, res.est_aligned, res.errors_m[:-1])
    assert not (tmp_path / "x.png").exists()


def test_plot_overlay_of_two_runs(tmp_path: Path):
    out = plot_overlay([("a", _result(offset=(0.2, 0, 0))), ("b", _result(noise=0.1))], tmp_path / "o.png")
    img = _png(out)
    assert img.shape[:2] == (506, 1210) and out.stat().st_size > 20_000


def test_choose_plane_auto_takes_the_widest_axes():
    xyz = np.stack([np.linspace(0, 10, 5), np.zeros(5), np.linspace(0, 3, 5)], axis=1)
    assert choose_plane("auto", xyz) == (0, 2, "xz")
    assert choose_plane("xy", xyz) == (0, 1, "xy")
    with pytest.raises(InputError):
        choose_plane("zz", xyz)


def test_training_curves_read_whatever_numeric_columns(tmp_path: Path):
    log = tmp_path / "train_log.csv"
    log.write_text("epoch,train_loss,val_loss,lr,note\n1,1.0,1.2,0.001,a\n2,0.5,0.7,0.001,b\n3,0.25,,0.0005,c\n")
    cols = read_numeric_csv(log)
    assert sorted(cols) == ["epoch", "lr", "train_loss", "val_loss"]
    assert np.isnan(cols["val_loss"][2]) and cols["train_loss"].tolist() == [1.0, 0.5, 0.25]
    img = _png(plot_training_curves(log, tmp_path / "curves.png"))
    assert img.shape[1] == pytest.approx(11.0 * 110, abs=2)                  # two panels: losses + lr
    only = tmp_path / "only.csv"
    only.write_text("epoch,loss\n1,2\n2,1\n")
    assert _png(plot_training_curves(only, tmp_path / "c1.png")).shape[1] == pytest.approx(5.5 * 110, abs=2)
    (tmp_path / "bad.csv").write_text("epoch,note\n")
    with pytest.raises(InputError, match="header row and at least one data row"):
        plot_training_curves(tmp_path / "bad.csv", tmp_path / "c2.png")
    (tmp_path / "text.csv").write_text("name\nx\n")
    with pytest.raises(InputError, match="no numeric columns"):
        plot_training_curves(tmp_path / "text.csv", tmp_path / "c3.png")


def test_training_curves_give_each_unit_its_own_panel(tmp_path: Path):
    # train_log.csv's kinds of column: losses, errors in m and deg, the validation mask metric, lr and seconds (the
    # 'best' flag is drawn as lines, not plotted): five panels, in two rows of three
    log = tmp_path / "train_log.csv"
    log.write_text("epoch,lr,train_loss,val_loss,t_err_proxy_m,r_err_proxy_deg,val_informedness,best,seconds\n"
                   "1,0.001,1.0,1.2,0.04,1.1,0.40,1,500\n2,0.001,0.8,1.1,0.03,1.0,0.45,1,480\n"
                   "3,0.0005,0.7,1.15,0.03,1.0,0.43,0,470\n")
    img = _png(plot_training_curves(log, tmp_path / "five.png"))
    assert img.shape[:2] == (pytest.approx(8.0 * 110, abs=2), pytest.approx(16.5 * 110, abs=2))
    # without the errors and the mask metric: losses + other (lr, seconds), side by side as before
    two = tmp_path / "two.csv"
    two.write_text("epoch,train_loss,lr,best,seconds\n1,1.0,0.001,1,500\n2,0.5,0.001,1,480\n")
    assert _png(plot_training_curves(two, tmp_path / "two.png")).shape[:2] == (
        pytest.approx(4.0 * 110, abs=2), pytest.approx(11.0 * 110, abs=2))


def test_overlay_colours_cells_and_outlines_kept_blocks():
    frame = np.full((48, 64), 128, np.uint8)
    scores = np.zeros((3, 4))
    scores[0, 0] = 1.0                                                       # top-left cell hottest
    keep_cells = np.zeros((3, 4), bool)
    keep_cells[1:, 2:] = True
    keep = block_keep_to_pixels(keep_cells, (48, 64))
    assert keep.sum() == 2 * 16 * 2 * 16 and keep[16:, 32:].all()
    rgb = overlay_attention(frame, scores, keep)
    plain = overlay_attention(frame, scores, None)
    assert rgb.shape == plain.shape == (48, 64, 3) and rgb.dtype == np.uint8
    r, g, b = plain[5, 5].astype(int)
    assert r > b + 40                                                        # jet max is red
    r0, g0, b0 = plain[5, 40].astype(int)
    assert b0 > r0 + 20                                                      # jet min is blue
    assert (rgb[16, 40] == 255).all() and (rgb[30, 32] == 255).all()         # outline on the kept area's border
    assert not (rgb[30, 48] == 255).all()                                    # inside is not outlined
    np.testing.assert_array_equal(rgb[30, 48], plain[30, 48])                # kept: unchanged
    assert (rgb[5, 40].astype(int) < plain[5, 40].astype(int) * 0.6).all()   # dropped: dimmed
    with pytest.raises(ValueError):
        overlay_attention(frame.astype(np.float32), scores)


def test_attention_grid_and_video(tmp_path: Path):
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (48, 64), dtype=np.uint8) for _ in range(5)]
    grids = [rng.random((3, 4)) for _ in range(5)]
    keeps = [block_keep_to_pixels(g > 0.5, (48, 64)) for g in grids]
    out = plot_attention_grid(frames, grids, keeps, tmp_path / "grid.png", titles=[str(k) for k in range(5)],
                              ncols=3)
    img = _png(out)
    assert img.shape[1] > img.shape[0] and _distinct_colours(img) > 40
    video = write_attention_video(frames, grids, keeps, tmp_path / "att.mp4", fps=5)
    cap = cv2.VideoCapture(str(video))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 5
    assert (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))) == (64, 48)
    cap.release()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["att.mp4", "grid.png"]     # no temporaries left
    with pytest.raises(ValueError, match="score grids"):
        plot_attention_grid(frames, grids[:2], None, tmp_path / "g2.png")
    with pytest.raises(InputError, match="mp4 or .avi"):
        write_attention_video(frames, grids, None, tmp_path / "att.gif")
