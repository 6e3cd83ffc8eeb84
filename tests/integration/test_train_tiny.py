"""`ldyno-vio train` end to end on a small written EuRoC folder: files, seeding, resume, refusals."""

from __future__ import annotations

import csv
import logging

import pytest
import yaml

from ldyno.cli import main
from ldyno.config import merge, to_dict
from ldyno.data import open_sequence
from ldyno.errors import InputError
from ldyno.model.checkpoint import load_checkpoint, model_from_checkpoint, weights_sha256
from ldyno.training import TrainConfig, train
from ldyno.training.loop import LOG_COLUMNS

TINY_MODEL = {"input_width": 32, "input_height": 24, "encoder_channels": [8, 8], "stride": 8, "feature_channels": 16,
              "attention_heads": 2, "attention_ff": 32, "descriptor_dim": 16, "lstm_hidden": 16}


def _cfg(**kw) -> TrainConfig:
    return merge(TrainConfig(), {"model": TINY_MODEL, "window": 3, "batch_size": 2, "epochs": 2, **kw})


@pytest.fixture
def seq(tiny_euroc):
    return open_sequence("euroc", tiny_euroc(n_frames=14, extras=True))


def test_train_writes_run_and_is_seeded(seq, tmp_path):
    r1 = train(_cfg(), [seq], tmp_path / "a", progress=False, device="cpu")
    r2 = train(_cfg(), [seq], tmp_path / "b", progress=False, device="cpu")
    r3 = train(_cfg(seed=5), [seq], tmp_path / "c", progress=False, device="cpu")
    assert r1.weights_sha256 == r2.weights_sha256 != r3.weights_sha256
    run = tmp_path / "a"
    assert {p.name for p in run.iterdir()} == {"checkpoint.pt", "best.pt", "train_log.csv", "config.yaml", "loss.png",
                                               "proxy_start_states"}
    rows = list(csv.DictReader((run / "train_log.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2] and list(rows[0]) == list(LOG_COLUMNS)
    for r in rows:
        for k in ("train_loss", "val_loss", "t_err_proxy_m", "t_err_gt_m", "r_err_gt_deg"):
            assert float(r[k]) == float(r[k]) and float(r[k]) >= 0       # finite numbers, no NaN
    assert yaml.safe_load((run / "config.yaml").read_text()) == to_dict(_cfg())
    ckpt = load_checkpoint(run / "checkpoint.pt")
    assert ckpt["epoch"] == 2
    assert weights_sha256(model_from_checkpoint(ckpt, run)) == r1.weights_sha256
    assert (run / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_resume_continues_exactly(seq, tmp_path, caplog):
    straight = train(_cfg(epochs=3), [seq], tmp_path / "s", progress=False, device="cpu")
    train(_cfg(epochs=1), [seq], tmp_path / "r", progress=False, device="cpu")
    with caplog.at_level(logging.WARNING, logger="ldyno.training.loop"):
        resumed = train(_cfg(epochs=3), [seq], tmp_path / "r", resume=True, progress=False, device="cpu")
    assert not [r for r in caplog.records if "was saved before" in r.getMessage()]   # the run has every key
    assert resumed.weights_sha256 == straight.weights_sha256
    assert [r["epoch"] for r in resumed.rows] == [1, 2, 3]
    assert [r["val_loss"] for r in resumed.rows] == pytest.approx([r["val_loss"] for r in straight.rows])
    with pytest.raises(InputError, match=rf"same config.*lr \({TrainConfig().lr} vs 0.01\)"):
        train(_cfg(epochs=4, lr=0.01), [seq], tmp_path / "r", resume=True, progress=False, device="cpu")
    with pytest.raises(InputError, match="already has 3 epochs"):
        train(_cfg(epochs=3), [seq], tmp_path / "r", resume=True, progress=False, device="cpu")


def test_resume_of_a_run_saved_before_a_config_key_existed(seq, tmp_path, caplog):
    """A key added to TrainConfig later (here weight_average and train.augment.hflip) takes its default for the
    saved run: resume works, and a warning names the keys and the values the later epochs use."""
    import torch
    straight = train(_cfg(epochs=2), [seq], tmp_path / "s", progress=False, device="cpu")
    train(_cfg(epochs=1), [seq], tmp_path / "r", progress=False, device="cpu")
    path = tmp_path / "r" / "checkpoint.pt"
    ckpt = load_checkpoint(path)
    del ckpt["train_config"]["weight_average"], ckpt["train_config"]["augment"]["hflip"]
    torch.save(ckpt, path)
    with caplog.at_level(logging.WARNING, logger="ldyno.training.loop"):
        resumed = train(_cfg(epochs=2), [seq], tmp_path / "r", resume=True, progress=False, device="cpu")
    assert resumed.weights_sha256 == straight.weights_sha256
    warned = [r.getMessage() for r in caplog.records if "was saved before train keys" in r.getMessage()]
    assert len(warned) == 1 and "weight_average, augment.hflip existed" in warned[0]
    assert "(weight_average=0.0, augment.hflip=0.5)" in warned[0]


def test_resume_with_mirroring_continues_exactly(seq, tmp_path):
    kw = {"augment": {"hflip": 0.5}}
    straight = train(_cfg(epochs=3, **kw), [seq], tmp_path / "s", progress=False, device="cpu")
    train(_cfg(epochs=1, **kw), [seq], tmp_path / "r", progress=False, device="cpu")
    resumed = train(_cfg(epochs=3, **kw), [seq], tmp_path / "r", resume=True, progress=False, device="cpu")
    assert resumed.weights_sha256 == straight.weights_sha256
    plain = train(_cfg(epochs=3, augment={"hflip": 0.0}), [seq], tmp_path / "p", progress=False, device="cpu")
    assert plain.weights_sha256 != straight.weights_sha256       # the mirrored windows did change the training


def test_weight_average_is_saved_and_resumes_exactly(seq, tmp_path):
    kw = {"weight_average": 0.9}
    straight = train(_cfg(epochs=3, **kw), [seq], tmp_path / "s", progress=False, device="cpu")
    train(_cfg(epochs=1, **kw), [seq], tmp_path / "r", progress=False, device="cpu")
    resumed = train(_cfg(epochs=3, **kw), [seq], tmp_path / "r", resume=True, progress=False, device="cpu")
    assert resumed.weights_sha256 == straight.weights_sha256
    assert [r["val_loss"] for r in resumed.rows] == pytest.approx([r["val_loss"] for r in straight.rows])
    ckpt = load_checkpoint(tmp_path / "s" / "checkpoint.pt")
    # the saved weights (what run loads) are the average; the optimiser's raw weights lie beside them
    assert weights_sha256(model_from_checkpoint(ckpt, tmp_path)) == straight.weights_sha256
    raw = {**ckpt, "state_dict": ckpt["train_state_dict"]}
    assert weights_sha256(model_from_checkpoint(raw, tmp_path)) != straight.weights_sha256
    plain = train(_cfg(epochs=3), [seq], tmp_path / "p", progress=False, device="cpu")
    # the optimiser's path is the same with and without the average: plain's weights are s's raw ones
    assert weights_sha256(model_from_checkpoint(raw, tmp_path)) == plain.weights_sha256
    assert "train_state_dict" not in load_checkpoint(tmp_path / "p" / "checkpoint.pt")


def test_refusals(seq, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "keep.txt").write_text("mine")
    with pytest.raises(InputError, match="not empty"):
        train(_cfg(), [seq], run, progress=False, device="cpu")
    assert (run / "keep.txt").read_text() == "mine"
    with pytest.raises(InputError, match="checkpoint does not exist"):
        train(_cfg(), [seq], tmp_path / "nothing", resume=True, progress=False, device="cpu")
    with pytest.raises(InputError, match="too few"):
        train(_cfg(window=12), [seq], tmp_path / "w", progress=False, device="cpu")


def test_cli_train_and_bad_input(seq, tmp_path, capsys):
    cfg_yaml = tmp_path / "c.yaml"
    cfg_yaml.write_text(yaml.safe_dump({"model": TINY_MODEL, "window": 3, "batch_size": 2}))
    out = tmp_path / "run"
    argv = ["train", "--dataset", "euroc", "--path", str(seq.path), "--epochs", "1", "--objective", "pose",
            "--config", str(cfg_yaml), "--device", "cpu", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    assert "trained 1 epochs" in capsys.readouterr().out
    assert yaml.safe_load((out / "config.yaml").read_text())["objective"] == "pose"
    assert main(argv) == 2                                         # non-empty RUN, no --resume/--force
    assert "use --resume" in capsys.readouterr().err
    assert main(argv[:-2] + ["--epochs", "2", "--resume", "--out", str(out)]) == 0
    assert main(argv[:-2] + ["--force", "--out", str(out)]) == 0
    assert load_checkpoint(out / "checkpoint.pt")["epoch"] == 1
    cfg_yaml.write_text(yaml.safe_dump({"model": {"widht": 3}}))
    assert main(argv[:-2] + ["--force", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "unknown key 'widht'" in err[0]


def test_frames_of_another_aspect_ratio_train_at_their_shape(seq, tiny_euroc, tmp_path):
    """As run's scorer does, training resizes frames of another aspect ratio to an input of their shape (the
    labels on that grid), and refuses to mix shapes in one batch."""
    from ldyno.training.dataset import load_sequence_data
    wide = open_sequence("euroc", tiny_euroc("wide", n_frames=14, extras=True, width=64, height=24))
    cfg = _cfg()
    assert cfg.model.input_size_for((24, 64)) == (48, 16) and cfg.model.grid_for((24, 64)) == (2, 6)
    data = load_sequence_data(wide, cfg)
    assert data.frames.shape == (14, 16, 48) and data.cell_target.shape[1:] == (2, 6)
    assert load_sequence_data(seq, cfg).frames.shape == (14, 24, 32)        # the model input's own shape
    r = train(cfg, [wide], tmp_path / "w", progress=False, device="cpu")
    assert len(r.rows) == 2
    with pytest.raises(InputError, match=r"different aspect ratios.*seq: 32x24.*wide: 48x16"):
        train(cfg, [seq, wide], tmp_path / "m", progress=False, device="cpu")
