"""``ldyno-vio`` command line: parse arguments, call one function per subcommand, print/save its result.

Exit codes: 0 done; 2 bad usage or bad input (one ``error:`` line); 1 unexpected failure (traceback
written to a log file whose path is printed).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
import traceback
from pathlib import Path

from ldyno.errors import InputError, LdynoError

log = logging.getLogger("ldyno")

EPILOG_SYNTH = """examples:
  ldyno-vio synth --out /tmp/room --duration-s 30
  ldyno-vio synth --out /tmp/room_k --format kitti --seed 3 --distractors 3
  ldyno-vio synth --replay ../shared/data/euroc_V1_01_easy_micro --out /tmp/v101_replay   # real V1_01 flight + IMU
  ldyno-vio synth --replay ../shared/data/euroc_V1_01_easy_micro --seed 301 --cam-offset-ms 2.5 --out /tmp/v101_off
  ldyno-vio synth --out /tmp/room_fe --camera equidistant   # fisheye (TUM-VI-style sensor.yaml; reads as euroc)
"""
EPILOG_INFO = """examples:
  ldyno-vio info --dataset euroc --path ../shared/data/euroc_V1_01_easy_micro
  ldyno-vio info --dataset kitti --path 2011_09_26/2011_09_26_drive_0001_sync --json
  ldyno-vio info --dataset synthetic --path /tmp/room --check-images   # also decode every image
  ldyno-vio info --dataset rosbag --path V1_01_easy.bag --calib camchain-imucam.yaml --imu-calib imu.yaml
"""
EPILOG_PROXIES = """examples:
  ldyno-vio proxies --dataset euroc --path SEQ --window-s 0.5 --out proxies.csv   # start states from the VIO
  ldyno-vio proxies --dataset euroc --path SEQ --window-s 0.5 --init groundtruth --out proxies_gt.csv
"""
EPILOG_TRAIN = """examples:
  ldyno-vio train --dataset synthetic --path /tmp/room --epochs 5 --out runs/room
  ldyno-vio train --dataset euroc --path SEQ --path SEQ2 --objective pose+consistency --resume --out runs/euroc
"""
EPILOG_RUN = """examples:
  ldyno-vio run --out out/demo                       # embedded default: synthetic room, shipped checkpoint
  ldyno-vio run --dataset euroc --path MH_01_easy --detector orb --mask learned --out out/mh01
  ldyno-vio run --dataset euroc --path SEQ --mask none --backend vo --scale groundtruth --out out/vo
  ldyno-vio run --dataset euroc --path SEQ --max-frames 200 --viz --out out/v  # then: rerun out/v/run.rrd
  ldyno-vio run --dataset rosbag --path V1_01_easy.bag --calib camchain-imucam.yaml --imu-calib imu.yaml \
      --groundtruth V1_01_easy/mav0/state_groundtruth_estimate0/data.csv --out out/bag
"""
EPILOG_COMPARE = """examples:
  ldyno-vio compare --out out/compare                      # embedded synthetic room, shipped checkpoint
  ldyno-vio compare --dataset euroc --path SEQ --checkpoint runs/euroc/checkpoint.pt --out out/cmp_euroc
"""
EPILOG_BENCH = """examples:
  ldyno-vio bench --detectors orb,sift --masks none,learned,random --out out/bench   # embedded synthetic room
  ldyno-vio bench --dataset euroc --path MH_01_easy --path V1_01_easy --repeats 3 --out out/bench_euroc
  ldyno-vio bench --seeds --detectors orb --masks none,learned,random,oracle --backend vo --out out/bench_test
  ldyno-vio bench --seeds 300-302 --seq-duration-s 10 --cache /tmp/seqs --out out/bench_3
"""
EPILOG_ATE = """examples:
  ldyno-vio ate --gt KITTI_00_gt.txt --est KITTI_00_ORB.txt --format kitti --align se3
  ldyno-vio ate --gt out/a/groundtruth.tum --est out/a/trajectory.tum --json
  ldyno-vio ate --gt out/a/groundtruth.tum --constant-pose        # the never-moving baseline, scored the same way
"""
EPILOG_RPE = """examples:
  ldyno-vio rpe --gt out/a/groundtruth.tum --est out/a/trajectory.tum --delta 100      # drift over 5 s at 20 Hz
  ldyno-vio rpe --gt out/a/groundtruth.tum --est out/a/trajectory.tum --delta 1 --delta-unit m --json
  ldyno-vio rpe --gt KITTI_00_gt.txt --est KITTI_00_ORB.txt --format kitti --delta 100 --delta-unit m --align sim3
"""
EPILOG_PLOT = """examples:
  ldyno-vio plot out/demo                            # figures into out/demo/plots/
  ldyno-vio plot out/demo out/demo/full --out out/figs --force
  ldyno-vio plot runs/room --video --max-frames 12
"""


def _add_trajectory_file_options(p: argparse.ArgumentParser) -> None:
    """The options `ate` and `rpe` share for reading and pairing two trajectory files, and printing the result."""
    p.add_argument("--format", choices=["euroc", "tum", "kitti"], default=None,
                   help="format of both files (default: detect each: folder/.csv = euroc, 8 fields = tum, 12 = kitti)")
    p.add_argument("--max-diff-s", type=float, default=0.01, help="max timestamp difference when pairing poses (s)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")


def _add_common(p: argparse.ArgumentParser, *, out: bool = True, seed: bool = True) -> None:
    if out:
        p.add_argument("--out", required=True, help="output path (a folder unless said otherwise)")
        p.add_argument("--force", action="store_true", help="replace a non-empty output folder")
    if seed:
        p.add_argument("--seed", type=int, default=0, help="random seed (same seed → same output bytes)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def _add_dataset(p: argparse.ArgumentParser, *, required: bool = True, multi: bool = False) -> None:
    from ldyno.data import DATASETS
    from ldyno.data.rosbag import add_bag_arguments
    p.add_argument("--dataset", choices=DATASETS, required=required and not multi,
                   default=None if required else None, help="data set format")
    if multi:
        p.add_argument("--path", action="append", required=required, help="sequence folder (repeatable)")
    else:
        p.add_argument("--path", required=required, help="sequence folder")
    add_bag_arguments(p)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ldyno-vio",
        description="Learn which image regions give motion-consistent keypoints from the robot's own IMU "
                    "(L-DYNO), and run a GTSAM visual-inertial estimator on just those regions.",
        epilog="Run without a dataset (`ldyno-vio run`) for the built-in synthetic demo. "
               "Every subcommand has --help with examples.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")
    fmt = argparse.RawDescriptionHelpFormatter

    p = sub.add_parser("synth", help="render a synthetic sequence", epilog=EPILOG_SYNTH, formatter_class=fmt)
    from ldyno.data.synthetic.config import add_synth_arguments
    add_synth_arguments(p)
    _add_common(p)

    p = sub.add_parser("info", help="summarise a sequence", epilog=EPILOG_INFO, formatter_class=fmt)
    _add_dataset(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--check-images", action="store_true",
                   help="decode every image (and depth/dynamic_mask extras): bad or wrongly sized files are errors")
    _add_common(p, out=False, seed=False)

    p = sub.add_parser("proxies", help="IMU relative-pose proxies per window", epilog=EPILOG_PROXIES,
                       formatter_class=fmt)
    _add_dataset(p)
    p.add_argument("--window-s", type=float, default=None,
                   help="back-to-back windows of this length (s); default: consecutive camera pairs")
    p.add_argument("--init", choices=["vio", "estimate", "groundtruth"], default="vio",
                   help="start state of each window: vio = the project's VIO on the full image (own sensors); "
                   "estimate = IMU-only from a still start (drifts); groundtruth = the truth (evaluation aid)")
    p.add_argument("--out", required=True, help="CSV file to write")
    p.add_argument("--force", action="store_true", help="replace an existing file")
    _add_common(p, out=False, seed=False)

    p = sub.add_parser("ate", help="evo APE (absolute trajectory error) of an estimate file against ground truth",
                       epilog=EPILOG_ATE, formatter_class=fmt)
    p.add_argument("--gt", required=True, help="ground-truth file (or EuRoC sequence folder)")
    est = p.add_mutually_exclusive_group(required=True)
    est.add_argument("--est", help="estimated trajectory file")
    est.add_argument("--constant-pose", action="store_true",
                     help="score the baseline that holds the first ground-truth pose (no estimate file)")
    p.add_argument("--align", choices=["se3", "sim3", "none"], default="se3",
                   help="Umeyama alignment of the estimate: se3 (metric), sim3 (+scale, for VO), none")
    _add_trajectory_file_options(p)
    _add_common(p, out=False, seed=False)

    p = sub.add_parser("rpe", help="evo RPE (relative pose error, drift over a distance or a number of frames) of an "
                       "estimate file against ground truth", epilog=EPILOG_RPE, formatter_class=fmt)
    p.add_argument("--gt", required=True, help="ground-truth file (or EuRoC sequence folder)")
    p.add_argument("--est", required=True, help="estimated trajectory file")
    p.add_argument("--delta", type=float, default=1, help="spacing of the pose pairs (default 1)")
    p.add_argument("--delta-unit", choices=["frames", "m"], default="frames",
                   help="unit of --delta: frames (poses) or metres of ground-truth path")
    p.add_argument("--align", choices=["none", "se3", "sim3"], default="none",
                   help="sim3 first fixes a scale-free estimate's scale; none and se3 give the same RPE")
    p.add_argument("--all-pairs", action="store_true",
                   help="every pose as a start (evo's --all_pairs) instead of consecutive, non-overlapping pairs")
    _add_trajectory_file_options(p)
    _add_common(p, out=False, seed=False)

    p = sub.add_parser("plot", help="ATE plots, trajectory overlay, training curves, attention overlays",
                       epilog=EPILOG_PLOT, formatter_class=fmt)
    p.add_argument("results", nargs="+", metavar="RESULT_DIR", help="folders written by `ldyno-vio run`")
    p.add_argument("--out", default=None, help="output folder (default: RESULT_DIR/plots for one folder)")
    p.add_argument("--force", action="store_true", help="replace a non-empty output folder")
    p.add_argument("--video", action="store_true", help="also write attention.mp4 of every scored frame")
    p.add_argument("--max-frames", type=int, default=8, help="frames in the attention grid")
    p.add_argument("--plane", choices=["auto", "xy", "xz", "yz"], default="auto",
                   help="trajectory view plane (auto: the two axes of largest ground-truth extent)")
    _add_common(p, out=False, seed=False)

    p = sub.add_parser("train", help="train FeatureNet/AttentionNet/PoseNet from IMU proxies", epilog=EPILOG_TRAIN,
                       formatter_class=fmt)
    from ldyno.training.command import add_train_arguments
    add_train_arguments(p)
    _add_common(p, seed=False)

    p = sub.add_parser("run", help="estimate a trajectory (the main job) and score it with evo", epilog=EPILOG_RUN,
                       formatter_class=fmt)
    from ldyno.run_args import add_run_arguments
    add_run_arguments(p)
    p.add_argument("--out", default="ldyno-run", help="result folder (default ./ldyno-run)")
    p.add_argument("--force", action="store_true", help="replace a non-empty output folder")
    p.add_argument("--seed", type=int, default=None,
                   help="random seed (the random mask, the VIO direction RANSAC); same seed → same output")
    p.add_argument("--viz", action="store_true", help="also write OUT/run.rrd for the rerun viewer (`rerun "
                   "OUT/run.rrd`; needs pip install 'ldyno-vio[viz]')")
    _add_common(p, out=False, seed=False)

    p = sub.add_parser("compare", help="PoseNet relative poses vs IMU proxies vs ground truth (paper Table 1)",
                       epilog=EPILOG_COMPARE, formatter_class=fmt)
    p.add_argument("--dataset", choices=["euroc", "kitti", "synthetic"], default=None,
                   help="data set format (omit for the embedded default synthetic sequence)")
    p.add_argument("--path", default=None, help="sequence folder")
    p.add_argument("--checkpoint", default=None, help="model checkpoint (default: the shipped one)")
    p.add_argument("--window", type=int, default=None, help="frames per PoseNet window (default: the training one)")
    p.add_argument("--init", choices=["vio", "estimate", "groundtruth"], default="vio",
                   help="start states of the IMU proxies: vio (the project's VIO on the full image), estimate "
                   "(IMU-only from a still start), groundtruth (an evaluation aid)")
    _add_common(p, seed=False)

    p = sub.add_parser("bench", help="detectors × masks × sequences, tables like the paper's", epilog=EPILOG_BENCH,
                       formatter_class=fmt)
    add_run_arguments(p, single=False)
    p.add_argument("--path", action="append", default=None, help="sequence folder (repeatable; default: the "
                   "embedded synthetic sequence)")
    p.add_argument("--detectors", default="orb,sift,fast,kaze,akaze,brisk,superpoint,xfeat",
                   help="comma-separated detectors (unavailable ones are skipped with a note)")
    p.add_argument("--masks", default="none,learned,random,oracle", help="comma-separated masks")
    p.add_argument("--backend", choices=["vio", "vo", "imu"], default=None, help="estimator (default vio)")
    p.add_argument("--repeats", type=int, default=1, help="runs per configuration (median reported)")
    p.add_argument("--seeds", nargs="?", const="test", default=None, metavar="SEEDS",
                   help="run over synthetic sequences of these seeds instead of --path (\"300,301\", \"300-304\"; "
                        "alone or \"test\": the default test seeds of ldyno/splits.py, \"validation\": the "
                        "validation ones), rendered once into --cache; reports medians and min–max over them")
    p.add_argument("--seq-duration-s", type=float, default=None,
                   help="length of the --seeds sequences in s (default 20; 2–4 moving objects by seed)")
    p.add_argument("--cache", default=None, help="folder for the --seeds sequences (default: the user cache)")
    _add_common(p)

    return parser


# ------------------------------------------------------------------------------------ handlers

def _cmd_synth(args: argparse.Namespace) -> int:
    if args.replay is not None:
        from ldyno.data.synthetic.replay import replay_config_from_args, generate_replay
        out = generate_replay(replay_config_from_args(args), Path(args.out), force=args.force, progress=not args.quiet)
        print(f"wrote {out}")
        return 0
    from ldyno.data.synthetic.config import synth_config_from_args
    from ldyno.data.synthetic.generate import generate
    if args.cam_offset_ms:
        raise InputError("--cam-offset-ms applies only with --replay")
    if args.room_m is not None:
        raise InputError("--room-m applies only with --replay (the synthetic loop flies in the default room)")
    cfg = synth_config_from_args(args)
    out = generate(cfg, Path(args.out), force=args.force, progress=not args.quiet)
    print(f"wrote {out}")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from ldyno.data import open_sequence
    from ldyno.data.info import check_images, format_info, sequence_info
    from ldyno.data.rosbag import bag_config_from_args
    seq = open_sequence(args.dataset, args.path, bag_config_from_args(args))
    info = sequence_info(seq)
    if args.check_images:
        info["image_check"] = check_images(seq, progress=not args.quiet)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


def _cmd_proxies(args: argparse.Namespace) -> int:
    from ldyno.data import open_sequence
    from ldyno.data.rosbag import bag_config_from_args
    from ldyno.proxies import write_proxies
    seq = open_sequence(args.dataset, args.path, bag_config_from_args(args))
    n, err = write_proxies(seq, Path(args.out), window_s=args.window_s, init=args.init, force=args.force)
    print(f"wrote {n} proxies (init {args.init}) to {args.out}")
    if err is not None:
        print(f"error against ground truth over {err['windows']} windows: translation mean "
              f"{err['t_err_mean_m'] * 100:.3f} cm (median {err['t_err_median_m'] * 100:.3f} cm), rotation mean "
              f"{err['r_err_mean_deg']:.4f} deg (median {err['r_err_median_deg']:.4f} deg)")
    return 0


def _cmd_ate(args: argparse.Namespace) -> int:
    from ldyno.evaluation.metrics import ate_files, constant_pose_file, format_ape
    if args.constant_pose:
        stats = constant_pose_file(args.gt, fmt=args.format, align=args.align)
    else:
        stats = ate_files(args.gt, args.est, fmt=args.format, align=args.align, max_diff_s=args.max_diff_s)
    print(json.dumps(stats, indent=2) if args.json else format_ape(stats))
    return 0


def _cmd_rpe(args: argparse.Namespace) -> int:
    from ldyno.evaluation.metrics import format_rpe, rpe_files
    stats = rpe_files(args.gt, args.est, fmt=args.format, delta=args.delta, delta_unit=args.delta_unit,
                      align=args.align, max_diff_s=args.max_diff_s, all_pairs=args.all_pairs)
    print(json.dumps(stats, indent=2) if args.json else format_rpe(stats))
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from ldyno.evaluation.results import plot_results
    summary = plot_results(args.results, args.out, force=args.force, video=args.video,
                           max_frames=args.max_frames, plane=args.plane, progress=not args.quiet)
    for run in summary["runs"]:
        ape = run["ape"]
        figure = f"ATE rmse {ape['rmse']:.4f} m ({ape['alignment']})" if ape else "no ground truth"
        print(f"{run['label']}: {figure}; {len(run['files'])} figure(s)")
    print(f"wrote {summary['out']}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from ldyno.training.command import train_from_args
    result = train_from_args(args)
    if result.rows:
        last = result.rows[-1]
        print(f"trained {last['epoch']} epochs: val_loss {last['val_loss']:.4f}; wrote {result.out}/checkpoint.pt")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from ldyno import pipeline
    from ldyno.run_args import run_config_from_args
    cfg = run_config_from_args(args)
    if cfg.dataset is None:
        rec, rec_full = pipeline.run_default(cfg, args.out, force=args.force, progress=not args.quiet, viz=args.viz)
        print(pipeline.summary_table([rec, rec_full], [f"{cfg.mask} ({cfg.keep_ratio:g})", "full image"]))
        print(f"wrote {args.out} (full-image run in {Path(args.out) / 'full'})")
    else:
        rec = pipeline.run(cfg, args.out, force=args.force, progress=not args.quiet, viz=args.viz)
        print(pipeline.summary_table([rec], [f"{rec['detector'] or ''}/{rec['mask'] or ''}/{rec['backend']}"]))
        print(f"wrote {args.out}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from ldyno import pipeline
    from ldyno.data import open_sequence
    from ldyno.experiments.bench import bench, write_bench
    from ldyno.outdir import check_out_dir
    from ldyno.run_args import run_config_from_args
    check_out_dir(args.out, args.force)
    paths = args.path or []
    args.path = None
    # the bench's tables are the per-pair figures: every pair unless the config or --pair-figures-every says otherwise
    base = run_config_from_args(args, defaults=pipeline.RunConfig(pair_figures_every=1))
    if args.seeds is None and (args.seq_duration_s is not None or args.cache is not None):
        raise InputError("--seq-duration-s and --cache apply only with --seeds")
    if args.seeds is not None:
        from ldyno.experiments.bench import parse_seeds, seed_sequences
        if paths or base.dataset not in (None, "synthetic"):
            raise InputError("--seeds renders its own synthetic sequences: give it without --path/--dataset")
        seqs = [open_sequence("synthetic", p) for p in seed_sequences(parse_seeds(args.seeds), args.cache,
                                                                      args.seq_duration_s, progress=not args.quiet)]
    elif paths:
        if base.dataset is None:
            raise InputError("--path needs --dataset")
        seqs = [open_sequence(base.dataset, p, base.rosbag) for p in paths]
    else:
        seqs = [open_sequence("synthetic", pipeline.default_sequence(not args.quiet))]
    masks = [m.strip() for m in args.masks.split(",") if m.strip()]
    for m in masks:
        if m not in pipeline.MASKS:
            raise InputError(f"unknown mask '{m}' in --masks (one of {', '.join(pipeline.MASKS)})")
    dets = [d.strip() for d in args.detectors.split(",") if d.strip()]
    records, skipped = bench(seqs, base, dets, masks, repeats=args.repeats, progress=not args.quiet)
    out = write_bench(args.out, records, skipped, masks, base, force=args.force)
    print((out / "bench.md").read_text())
    print(f"wrote {out}/bench.json, bench.csv, bench_summary.json, bench_summary.csv, bench_ratios.csv, bench.md")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from ldyno import pipeline
    from ldyno.data import open_sequence
    from ldyno.experiments.compare import compare, markdown, write_compare
    from ldyno.outdir import check_out_dir
    check_out_dir(args.out, args.force)
    if args.dataset is None:
        seq = open_sequence("synthetic", pipeline.default_sequence(not args.quiet))
    elif args.path is None:
        raise InputError("--dataset needs --path")
    else:
        seq = open_sequence(args.dataset, args.path)
    ckpt = args.checkpoint or str(pipeline.SHIPPED_CHECKPOINT)
    result = compare(seq, ckpt, window=args.window, init=args.init)
    write_compare(args.out, result, force=args.force)
    print(markdown(result))
    print(f"wrote {args.out}/compare.json, compare.md")
    return 0


HANDLERS = {
    "compare": _cmd_compare,
    "bench": _cmd_bench,
    "run": _cmd_run,
    "train": _cmd_train,
    "ate": _cmd_ate,
    "rpe": _cmd_rpe,
    "plot": _cmd_plot,
    "synth": _cmd_synth,
    "info": _cmd_info,
    "proxies": _cmd_proxies,
}


def _setup_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)


def _error_types() -> tuple[type[BaseException], ...]:
    """Bad-input exception types of ldyno and of the two libraries (which cannot import ldyno)."""
    types: list[type[BaseException]] = [LdynoError]
    try:
        from frontend.errors import FrontendError
        types.append(FrontendError)
    except ImportError:
        pass
    try:
        from backend.errors import BackendError
        types.append(BackendError)
    except ImportError:
        pass
    return tuple(types)


def _close_progress_bars() -> bool:
    """Close every tqdm bar still open (an error left its loop early); True if there was one. On a terminal a
    closed ``leave=False`` bar erases its line. tqdm keeps its open bars in ``tqdm._instances``."""
    from tqdm import tqdm
    bars = list(getattr(tqdm, "_instances", ()))
    for bar in bars:
        bar.close()
    return bool(bars)


def _error(message: str) -> None:
    """The one ``error:`` line, on a line of its own: open bars closed first, and where stderr is not a
    terminal (a log file, a pipe), where the erased bar still sits before it, after a newline."""
    if _close_progress_bars() and not sys.stderr.isatty():
        sys.stderr.write("\n")
    print(f"error: {message}", file=sys.stderr)


def _logging_above_bars():
    """While a command runs, log lines that go to the console go through ``tqdm.write`` (written above an
    open bar, not glued to it); a no-op when nothing logs to the console (e.g. an embedding app's handlers)."""
    import contextlib
    from tqdm.contrib.logging import logging_redirect_tqdm
    console = any(isinstance(h, logging.StreamHandler) and h.stream in (sys.stdout, sys.stderr)
                  for h in logging.getLogger().handlers)
    return logging_redirect_tqdm() if console else contextlib.nullcontext()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _setup_logging(getattr(args, "verbose", False))
    try:
        with _logging_above_bars():
            return HANDLERS[args.command](args)
    except _error_types() as exc:
        _error(str(exc))
        return 2
    except KeyboardInterrupt:
        _error("interrupted")
        return 130
    except BrokenPipeError:   # stdout closed early (e.g. piped into head): not a failure of ours
        sys.stderr.close()
        return 0
    except Exception:  # noqa: BLE001 — the one place that turns a crash into a log file
        fd, log_path = tempfile.mkstemp(prefix="ldyno-crash-", suffix=".log")
        with os.fdopen(fd, "w") as fh:
            fh.write(traceback.format_exc())
        _error(f"unexpected failure ({sys.exc_info()[1]!r}); traceback in {log_path}")
        return 1


if __name__ == "__main__":
    sys.exit(main())
