"""``ldyno-vio train``: argument definitions and the one function the CLI calls."""

from __future__ import annotations

import argparse

from ldyno.errors import InputError


def add_train_arguments(p: argparse.ArgumentParser) -> None:
    from ldyno.data import DATASETS
    from ldyno.data.rosbag import add_bag_arguments
    p.add_argument("--dataset", choices=DATASETS, required=True, help="data set format")
    p.add_argument("--path", action="append", required=True, help="sequence folder (repeatable)")
    p.add_argument("--epochs", type=int, default=None, help="total epochs (default from config: 8)")
    p.add_argument("--val-path", action="append", default=[],
                   help="validation sequence folder (repeatable; synthetic with dynamic masks): the mask metric "
                   "that picks the epoch written to RUN/best.pt")
    p.add_argument("--objective", choices=["pose", "pose+consistency", "consistency"], default=None,
                   help="loss: the paper's pose MSE, pose MSE + per-cell consistency BCE, or the BCE alone "
                   "(default from config: consistency)")
    p.add_argument("--proxy-init", choices=["vio", "estimate", "groundtruth"], default=None,
                   help="proxy start states: vio (default; the project's VIO on the full image), estimate "
                   "(IMU-only from a still start), groundtruth (an evaluation aid)")
    p.add_argument("--lr", type=float, default=None, help="AdamW learning rate (default from config: 1e-4)")
    p.add_argument("--estimate-cache", default=None,
                   help="folder caching the VIO start states per sequence (default RUN/proxy_start_states)")
    p.add_argument("--batch-size", type=int, default=None, help="windows per step (per process)")
    p.add_argument("--window", type=int, default=None, help="frames per training window")
    p.add_argument("--resume", action="store_true", help="continue RUN/checkpoint.pt (same config required)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default from config: 0)")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto", help="where to train")
    p.add_argument("--config", default=None, help="YAML file: train keys at top level, model keys under 'model:'")
    add_bag_arguments(p)


def train_from_args(args: argparse.Namespace):
    """Merge defaults ← --config ← flags, open the sequences and train (see :func:`ldyno.training.train`)."""
    from ldyno.config import load_yaml
    from ldyno.data import open_sequence
    from ldyno.data.rosbag import bag_config_from_args
    from ldyno.training.loop import config_from_sources, train
    if args.resume and args.force:
        raise InputError("--resume and --force exclude each other")
    overrides = {k: v for k, v in (("epochs", args.epochs), ("objective", args.objective), ("seed", args.seed),
                                   ("batch_size", args.batch_size), ("window", args.window),
                                   ("proxy_init", args.proxy_init), ("lr", args.lr)) if v is not None}
    cfg = config_from_sources(load_yaml(args.config) if args.config else None, overrides,
                              source=args.config or "config")
    sequences = [open_sequence(args.dataset, p, bag_config_from_args(args)) for p in args.path]
    vals = [open_sequence("synthetic", p) for p in args.val_path]
    return train(cfg, sequences, args.out, resume=args.resume, force=args.force, device=args.device,
                 progress=not args.quiet, val_sequences=vals, estimate_cache=args.estimate_cache)
