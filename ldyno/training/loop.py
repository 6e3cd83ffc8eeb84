"""The training loop behind ``ldyno-vio train``: IMU-supervised, seeded, resumable, DDP-aware."""

from __future__ import annotations

import csv
import io
import logging
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence as Seq

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from ldyno.config import dump_yaml, merge, to_dict
from ldyno.data.sequence import Sequence
from ldyno.errors import InputError
from ldyno.model.checkpoint import checkpoint_bytes, load_checkpoint, model_from_checkpoint, weights_sha256
from ldyno.model.config import MAX_ASPECT_MISMATCH, config_differences
from ldyno.model.net import LdynoNet
from ldyno.outdir import atomic_write_bytes, atomic_write_text
from ldyno.training import ddp
from ldyno.training.averaging import WeightAverage
from ldyno.training.config import TrainConfig
from ldyno.training.dataset import (SequenceData, label_precision_recall, load_sequence_data, make_batch,
                                    mirror_batch, photometric_augment, split_windows, uses_labels)
from ldyno.training.geometry import pose_errors
from ldyno.training.losses import consistency_loss, pose_loss

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"
LOG_CSV = "train_log.csv"
CONFIG_YAML = "config.yaml"
LOSS_PNG = "loss.png"
BEST_CHECKPOINT = "best.pt"
ESTIMATE_CACHE = "proxy_start_states"   # RUN/<this>/: the VIO estimates behind the proxies (cfg.proxy_init vio)
LOG_COLUMNS = ("epoch", "lr", "train_loss", "val_loss", "val_pose_loss", "val_consistency_loss",
               "t_err_proxy_m", "r_err_proxy_deg", "t_err_gt_m", "r_err_gt_deg",
               "val_dynamic_keypoint_ratio", "val_static_recall", "val_dynamic_recall",
               "val_informedness", "val_full_dynamic_ratio",
               "best", "seconds")
SELECTION_KEYS = {"informedness": ("val_informedness", -1.0), "dynamic_ratio": ("val_dynamic_keypoint_ratio", 1.0)}
                                        # cfg.val_select → (log column, sign: the best epoch minimises sign·value)
RESUMABLE_KEYS = ("epochs",)   # the only config keys a --resume may change


@dataclass
class TrainResult:
    out: Path                 # the run folder
    rows: list[dict]          # one dict per epoch (LOG_COLUMNS)
    weights_sha256: str       # digest of the final weights (equal on every DDP rank)
    world_size: int           # processes that trained


def _keys_missing(full: dict, saved: dict, prefix: str = "") -> list[tuple[str, object]]:
    """``(dotted name, value in full)`` of the keys of ``full`` (a config as a nested dict) that ``saved`` lacks."""
    out = []
    for k, v in full.items():
        if k not in saved:
            out.append((prefix + k, v))
        elif isinstance(v, dict) and isinstance(saved[k], dict):
            out += _keys_missing(v, saved[k], f"{prefix}{k}.")
    return out


def _prepare_out(out: Path, cfg: TrainConfig, resume: bool, force: bool, info: ddp.DistInfo) -> dict | None:
    """Check the run folder; return the checkpoint to resume from (or None)."""
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", out)
    if resume:
        ckpt = load_checkpoint(out / CHECKPOINT)
        saved = ckpt.get("train_config") or {}
        added = _keys_missing(to_dict(cfg), saved)
        if added:   # the epochs before the resume ran without them: say so (their values may not be the old ways)
            log.warning("%s was saved before train keys %s existed: the epochs from here on use their current "
                        "values (%s)", out / CHECKPOINT, ", ".join(k for k, _ in added),
                        ", ".join(f"{k}={v}" for k, v in added))
        try:        # keys added to TrainConfig since the run was started take their defaults
            saved = to_dict(merge(TrainConfig(), saved, source=str(out / CHECKPOINT)))
        except InputError:
            pass    # a key that no longer exists: the comparison below names it
        mine = {k: v for k, v in to_dict(cfg).items() if k not in RESUMABLE_KEYS}
        diff = config_differences({k: v for k, v in saved.items() if k not in RESUMABLE_KEYS}, mine)
        if diff:
            raise InputError("--resume needs the same config as the run (saved vs now: " + "; ".join(diff) + ")",
                             out / CONFIG_YAML)
        if int(ckpt.get("epoch", 0)) >= cfg.epochs:
            raise InputError(f"run already has {ckpt['epoch']} epochs; pass --epochs > {ckpt['epoch']} to continue",
                             out)
        return ckpt
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise InputError("run folder is not empty (use --resume to continue it or --force to replace it)", out)
        ddp.barrier(info)   # every rank has checked before rank 0 clears the folder
        if info.is_main:
            shutil.rmtree(out)
    ddp.barrier(info)
    return None


def _run_batches(model, data, windows, cfg: TrainConfig, device, *, train: bool, opt=None,
                 gen: torch.Generator | None = None, bar=None, after_step=None) -> dict[str, float | list]:
    """One pass over ``windows``; returns summed losses and per-pair predictions (validation).
    ``after_step``: called after each optimiser step (the weight average's update)."""
    sums = {"loss": 0.0, "pose": 0.0, "cons": 0.0, "n": 0}
    preds, proxies, gts = [], [], []
    use_cons = uses_labels(cfg)
    use_pose = cfg.objective in ("pose", "pose+consistency")
    for i in range(0, len(windows), cfg.batch_size):
        batch = make_batch(data, windows[i:i + cfg.batch_size], cfg.window, cfg.model.pair_gap)
        if train and cfg.augment.hflip > 0:     # no draw when off: the generator's stream stays as before
            batch = mirror_batch(batch, torch.rand(batch["frames"].shape[0], generator=gen) < cfg.augment.hflip)
        frames = batch["frames"]
        if train:
            frames = photometric_augment(frames, cfg.augment, gen)
        with torch.set_grad_enabled(train):
            out = model(frames.to(device))
            proxy = batch["proxy"].to(device)
            lp = pose_loss(out.pose, proxy, cfg.model, cfg.beta)
            lc = (consistency_loss(out.logits, batch["cell_target"].to(device), batch["cell_weight"].to(device))
                  if use_cons else torch.zeros((), device=device))
            loss = (lp if use_pose else 0.0) + cfg.consistency_weight * lc
            if not torch.isfinite(loss):
                raise FloatingPointError(f"loss became {loss.item()} (pose {lp.item()}, consistency {lc.item()})")
        if train:
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if after_step is not None:
                after_step()
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{loss.item():.3f}")
        k = frames.shape[0]
        sums["loss"] += loss.item() * k
        sums["pose"] += lp.item() * k
        sums["cons"] += lc.item() * k
        sums["n"] += k
        if not train:
            preds.append(out.pose.detach().cpu().numpy().reshape(-1, 6))
            proxies.append(batch["proxy"].numpy().reshape(-1, 6))
            gts.append(None if batch["gt"] is None else batch["gt"].numpy().reshape(-1, 6))
    sums["preds"], sums["proxies"], sums["gts"] = preds, proxies, gts
    return sums


def _write_log(out: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=LOG_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]))
                    for k in LOG_COLUMNS})
    atomic_write_text(out / LOG_CSV, buf.getvalue())


def _plot(out: Path) -> None:
    from ldyno.evaluation.plots import plot_training_curves
    plot_training_curves(out / LOG_CSV, out / LOSS_PNG, title=f"training {out.name}")


def train(cfg: TrainConfig, sequences: Seq[Sequence], out: str | Path, *, resume: bool = False,
          force: bool = False, device: str = "auto", progress: bool = True,
          val_sequences: Seq[Sequence] = (), estimate_cache: str | Path | None = None) -> TrainResult:
    """Train LdynoNet on ``sequences`` supervised by their IMU proxies; write RUN/checkpoint.pt (every epoch,
    atomically), RUN/train_log.csv, RUN/config.yaml and RUN/loss.png. Under ``torchrun`` (WORLD_SIZE > 1)
    each process trains on its shard with DDP and rank 0 writes the files.

    ``val_sequences`` (synthetic, with dynamic masks): the mask metric of :mod:`ldyno.training.validation`
    after every epoch; the best epoch by ``cfg.val_select`` (default: the highest informedness) is also
    written to RUN/best.pt (without them: the lowest val_loss). ``estimate_cache``: folder for the VIO start states of the proxies (default RUN/proxy_start_states).
    The sequences' records (name, synth.yaml) go into the checkpoint; test data (ldyno/splits.py) is refused."""
    cfg = cfg.validate()
    out = Path(out)
    info = ddp.dist_info_from_env()
    dev = ddp.resolve_device(device, info)
    ddp.init_distributed(info, dev)
    try:
        return _train(cfg, sequences, out, resume, force, dev, info, progress, list(val_sequences), estimate_cache)
    finally:
        ddp.shutdown(info)


def _train(cfg, sequences, out, resume, force, dev, info, progress, val_sequences, estimate_cache) -> TrainResult:
    if not sequences:
        raise InputError("no sequences to train on")
    from ldyno.training.provenance import check_split, sequence_record
    train_records = [sequence_record(s) for s in sequences]
    val_records = [sequence_record(s) for s in val_sequences]
    check_split(train_records, "train")
    check_split(val_records, "validation")
    ckpt = _prepare_out(out, cfg, resume, force, info)
    torch.manual_seed(cfg.seed)
    if ckpt is not None:
        model = model_from_checkpoint(ckpt, out / CHECKPOINT, expected=cfg.model)
    else:
        model = LdynoNet(cfg.model)
    model.to(dev)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    rows: list[dict] = []
    start = 0
    avg = None
    if ckpt is not None:
        opt.load_state_dict(ckpt["optimizer"])
        rows = list(ckpt.get("log", []))
        start = int(ckpt["epoch"])
        if cfg.weight_average > 0:       # the checkpoint's state_dict is the average; the raw weights lie beside it
            avg = WeightAverage(model, cfg.weight_average, int(ckpt["average_updates"]), ckpt["state_dict"])
            model.load_state_dict(ckpt["train_state_dict"])
    elif cfg.weight_average > 0:
        avg = WeightAverage(model, cfg.weight_average)
    eval_model = model
    if avg is not None:                  # the averaged weights' own network, only ever in eval mode
        eval_model = LdynoNet(cfg.model).to(dev).eval()
    cache = Path(estimate_cache) if estimate_cache is not None else out / ESTIMATE_CACHE
    data: list[SequenceData] = [
        load_sequence_data(s, cfg, progress=progress and info.is_main,
                           estimate=cached_vio_estimate(s, cache) if cfg.proxy_init == "vio" else None)
        for s in sequences]
    shapes = {d.frames.shape[1:] for d in data}
    if len(shapes) > 1:              # windows of several sequences share a batch
        raise InputError("training sequences of different aspect ratios give different network inputs (" +
                         ", ".join(f"{d.name}: {d.frames.shape[2]}x{d.frames.shape[1]}" for d in data) +
                         f"); train on sequences of one shape (frames within {MAX_ASPECT_MISMATCH * 100:g} % of one aspect "
                         "ratio)")
    counts = [d.label_counts for d in data if d.label_counts is not None]
    label_quality = label_precision_recall({k: sum(c[k] for c in counts) for k in counts[0]}) if counts else None
    if label_quality is not None and info.is_main:
        log.info("consistency labels vs the renderer's dynamic masks: precision %s, recall %s",
                 _fmt(label_quality["label_precision"]), _fmt(label_quality["label_recall"]))
    from ldyno.training.validation import load_validation_sequence, mask_metric
    vals = [load_validation_sequence(s, cfg) for s in val_sequences]
    train_w, val_w = split_windows(data, cfg)
    per_rank = len(train_w) // info.world_size
    if per_rank == 0:
        raise InputError(f"{len(train_w)} training windows cannot be shared by {info.world_size} processes")
    if cfg.objective == "consistency":   # no gradient reaches them: frozen, so that DDP does not wait for one
        for prm in model.pose_only_parameters():   # (AdamW skipped them already: same weights in one process)
            prm.requires_grad_(False)
    net = DistributedDataParallel(model, device_ids=[dev.index] if dev.type == "cuda" else None) \
        if info.world_size > 1 else model
    if info.is_main:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / CONFIG_YAML, dump_yaml(cfg))
        log.info("training on %d windows (%d per process), validating on %d; %d epochs from %d",
                 len(train_w), per_rank, len(val_w), cfg.epochs, start)
    steps = (per_rank + cfg.batch_size - 1) // cfg.batch_size
    bar = tqdm(total=steps * (cfg.epochs - start), desc="train", disable=not (progress and info.is_main),
               unit="step")
    for epoch in range(start, cfg.epochs):
        t0 = time.perf_counter()
        lr = epoch_lr(cfg, epoch)
        for group in opt.param_groups:
            group["lr"] = lr
        perm = np.random.default_rng([cfg.seed, epoch]).permutation(len(train_w))
        mine = [train_w[j] for j in perm[info.rank::info.world_size][:per_rank]]
        gen = torch.Generator().manual_seed(int(np.random.default_rng([cfg.seed, epoch, info.rank, 7])
                                                .integers(0, 2 ** 62)))
        net.train()
        tr = _run_batches(net, data, mine, cfg, dev, train=True, opt=opt, gen=gen, bar=bar,
                          after_step=(lambda: avg.update(model)) if avg is not None else None)
        ddp.sync_buffers(model, info)
        if avg is not None:
            avg.copy_to(eval_model)
            ddp.sync_buffers(eval_model, info)
        tot = ddp.all_reduce_sum(torch.tensor([tr["loss"], tr["n"]], dtype=torch.float64), info)
        net.eval()
        va = _run_batches(eval_model, data, val_w, cfg, dev, train=False)
        row = {"epoch": epoch + 1, "lr": lr, "train_loss": float(tot[0] / tot[1]),
               "val_loss": va["loss"] / va["n"], "val_pose_loss": va["pose"] / va["n"],
               "val_consistency_loss": (va["cons"] / va["n"]) if cfg.objective != "pose" else None}
        pred, prox = np.concatenate(va["preds"]), np.concatenate(va["proxies"])
        te, re = pose_errors(pred, prox)
        row["t_err_proxy_m"], row["r_err_proxy_deg"] = float(te.mean()), float(re.mean())
        if all(g is not None for g in va["gts"]):
            te, re = pose_errors(pred, np.concatenate(va["gts"]))
            row["t_err_gt_m"], row["r_err_gt_deg"] = float(te.mean()), float(re.mean())
        else:
            row["t_err_gt_m"] = row["r_err_gt_deg"] = None
        if vals:
            row.update(mask_metric(eval_model, vals, cfg, dev))
            row.pop("val_kept_keypoints")
        key, sign = SELECTION_KEYS[cfg.val_select] if vals else ("val_loss", 1.0)
        best_before = min((sign * r[key] for r in rows if r.get(key) is not None), default=None)
        row["best"] = int(best_before is None or sign * row[key] < best_before)
        row["seconds"] = time.perf_counter() - t0
        rows.append(row)
        if info.is_main:
            payload = {"model_config": to_dict(cfg.model), "train_config": to_dict(cfg),
                       "state_dict": {k: v.detach().cpu() for k, v in eval_model.state_dict().items()},
                       "optimizer": opt.state_dict(), "epoch": epoch + 1, "log": rows,
                       "selection": key, "trained_on": train_records, "validated_on": val_records,
                       "label_quality": label_quality}
            if avg is not None:
                payload["train_state_dict"] = {k: v.detach().cpu() for k, v in model.state_dict().items()}
                payload["average_updates"] = avg.updates
            blob = checkpoint_bytes(payload)
            atomic_write_bytes(out / CHECKPOINT, blob)
            if row["best"]:
                atomic_write_bytes(out / BEST_CHECKPOINT, blob)
            _write_log(out, rows)
            _plot(out)
            bar.write(f"epoch {epoch + 1}/{cfg.epochs}: train {row['train_loss']:.4f}  val {row['val_loss']:.4f}"
                      f"  t_err {row['t_err_proxy_m'] * 100:.2f} cm  r_err {row['r_err_proxy_deg']:.3f} deg"
                      + (f"  val dynamic ratio {row['val_dynamic_keypoint_ratio']:.3f} (full image "
                         f"{row['val_full_dynamic_ratio']:.3f})  static / dynamic recall {row['val_static_recall']:.3f} / "
                         f"{row['val_dynamic_recall']:.3f}  informedness {row['val_informedness']:.3f}"
                         if vals else "") + ("  best" if row["best"] else ""))
    bar.close()
    ddp.barrier(info)
    digest = weights_sha256(eval_model)
    log.info("rank %d/%d: final weights sha256 %s", info.rank, info.world_size, digest)
    return TrainResult(out=out, rows=rows, weights_sha256=digest, world_size=info.world_size)


def epoch_lr(cfg: TrainConfig, epoch: int) -> float:
    """The learning rate of 0-based ``epoch`` under ``cfg.lr_schedule``."""
    if cfg.lr_schedule == "constant" or cfg.epochs == 1:
        return cfg.lr
    frac = epoch / (cfg.epochs - 1)
    return cfg.lr * (cfg.lr_min_ratio + (1.0 - cfg.lr_min_ratio) * 0.5 * (1.0 + math.cos(math.pi * frac)))


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def cached_vio_estimate(seq: Sequence, cache: Path):
    """:func:`ldyno.proxies.vio_estimate` of ``seq``, read from / written to ``cache`` (keyed by the sequence's
    folder, frame times and IMU samples and the estimator's config, so a changed sequence or default is
    recomputed)."""
    import hashlib

    from backend.imu import NavStateArrays
    from ldyno.proxies import vio_estimate, vio_estimate_config
    h = hashlib.sha256(str(Path(seq.path).resolve()).encode())
    h.update(dump_yaml(vio_estimate_config()).encode())
    for a in (seq.require_images().t_ns, seq.imu.t_ns, seq.imu.gyro_rad_s, seq.imu.accel_m_s2):
        h.update(np.ascontiguousarray(a).tobytes())
    f = cache / f"{seq.name}-{h.hexdigest()[:16]}.npz"
    names = ("t_ns", "T_world_body", "velocity", "gyro_bias", "accel_bias")
    if f.is_file():
        with np.load(f) as z:
            return NavStateArrays(**{k: z[k] for k in names})
    est = vio_estimate(seq)
    buf = io.BytesIO()
    np.savez(buf, **{k: getattr(est, k) for k in names})
    cache.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(f, buf.getvalue())
    return est


def config_from_sources(yaml_dict: dict | None, overrides: dict, source: str = "config") -> TrainConfig:
    """Defaults ← YAML file (``train:`` keys at top level, ``model:`` nested) ← CLI overrides."""
    cfg = TrainConfig()
    if yaml_dict:
        cfg = merge(cfg, yaml_dict, source=source)
    if overrides:
        cfg = merge(cfg, overrides, source="command line")
    return cfg.validate()
