"""``bench``: detectors × masks × sequences over the pipeline, laid out like the paper's Tables 2–3.

Each configuration runs ``repeats`` times (the random mask with a different seed each time); every
numeric figure of the records is the median over the repeats (``repeats`` is kept in the record).
Outputs: ``bench.json`` (list of metrics records, one per sequence × detector × mask), ``bench.csv`` (same
rows), ``bench.md`` (one table per sequence: detector rows; per figure, one column per mask — "full" is mask
``none``).

Over several sequences (``--seeds``: synthetic seeds rendered into a cache folder, or several ``--path``)
it also reports, per detector × mask cell, the MEDIAN and the MIN–MAX SPREAD over the sequences
(``bench_summary.json`` / ``bench_summary.csv``, and the first tables of ``bench.md``), and per sequence the
ratios the learned mask is judged by (:data:`RATIOS`; ``bench_ratios.csv``). The per-sequence rows stay in
``bench.json`` / ``bench.csv``: nothing is hidden behind a median.

The random mask of a (sequence, repeat) pair uses seed ``base.seed + i·repeats + r`` (sequence ``i``, repeat
``r``): every sequence gets its own draw, so the median is not one placement's luck (``mask_seeds`` in the record).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import logging
from pathlib import Path
from typing import Any, Sequence as Seq

import numpy as np

from frontend.errors import FrontendError
from ldyno.data import Sequence
from ldyno.errors import InputError

log = logging.getLogger(__name__)

MASK_LABELS = {"none": "full", "learned": "ours", "random": "random", "oracle": "oracle"}
TABLES = (   # (title, ((record key, column title), …)) of the markdown tables, after the paper's Tables 2 and 3
    ("keypoints per frame pair (paper Table 2)",
     (("inliers_mean", "inliers μ"), ("outliers_mean", "outliers μ"), ("true_outlier_ratio", "true outlier ratio"),
      ("dynamic_keypoint_ratio", "dynamic kp ratio"))),
    ("pose, reprojection and time (paper Table 3)",
     (("ate_rmse_m", "ATE RMSE (m)"), ("rot_err_median_deg", "rot err (deg)"), ("reproj_error_px", "reproj (px)"),
      ("frontend_ms_per_frame", "frontend ms"), ("total_s", "time (s)"))),
)


SPREAD = "min–max"    # the spread reported next to each median over sequences
# (figure, numerator mask, denominator mask): per-sequence ratios issue 11's acceptance reads
RATIOS = (("dynamic_keypoint_ratio", "learned", "random"), ("true_outlier_ratio", "learned", "oracle"),
          ("true_outlier_ratio", "learned", "none"), ("rot_err_median_deg", "learned", "none"),
          ("ate_rmse_m", "learned", "none"), ("inliers_mean", "random", "none"), ("inliers_mean", "learned", "none"))
SEQUENCE_DURATION_S = 20.0   # length of the synthetic sequences `bench --seeds` renders


def seed_distractors(seed: int) -> int:
    """Moving objects in the sequence of synthetic ``seed``: 2, 3 or 4 (``2 + seed % 3``; issue 11's test split
    asks for 2–4), so consecutive seeds vary the clutter."""
    return 2 + int(seed) % 3


def seed_sequences(seeds: Seq[int], cache: str | Path | None = None, duration_s: float | None = None,
                   progress: bool = True) -> list[Path]:
    """The synthetic sequence of each seed (``duration_s``, default :data:`SEQUENCE_DURATION_S`;
    :func:`seed_distractors` moving objects; every other setting the default's), rendered into ``cache``
    (default ``<user cache>/synthetic/bench``) on first use and reused after (keyed on the config and the
    generator version, so a changed renderer never serves an old one)."""
    import hashlib

    from ldyno.config import dump_yaml
    from ldyno.data.synthetic.config import default_synth_config
    from ldyno.data.synthetic.generate import GENERATOR_VERSION, generate
    from ldyno.pipeline import cache_dir
    if not seeds:
        raise InputError("--seeds needs at least one seed")
    cache = Path(cache) if cache is not None else cache_dir() / "synthetic" / "bench"
    duration_s = SEQUENCE_DURATION_S if duration_s is None else duration_s
    out = []
    for seed in seeds:
        scfg = dataclasses.replace(default_synth_config(), seed=int(seed), duration_s=float(duration_s),
                                   distractors=seed_distractors(seed))
        key = hashlib.sha256(f"{GENERATOR_VERSION}\n{dump_yaml(scfg)}".encode()).hexdigest()[:12]
        path = Path(cache) / f"s{int(seed)}_d{scfg.distractors}_{scfg.duration_s:g}s-{key}"
        if not (path / "mav0" / "cam0" / "data.csv").is_file():
            log.info("rendering synthetic seed %d into %s (once)", seed, path)
            generate(scfg, path, force=True, progress=progress)
        out.append(path)
    return out


def parse_seeds(text: str) -> list[int]:
    """``"300,301"``, ``"300-304"`` (inclusive) or a mix → non-negative seeds in order (InputError on anything
    else or on a repeated seed); ``"test"`` / ``"validation"``: the default seeds of :mod:`ldyno.splits`."""
    from ldyno.splits import DEFAULT_TEST_SEEDS, DEFAULT_VALIDATION_SEEDS
    named = {"test": DEFAULT_TEST_SEEDS, "validation": DEFAULT_VALIDATION_SEEDS}
    if str(text).strip() in named:
        return list(named[str(text).strip()])
    seeds: list[int] = []
    for part in (p.strip() for p in str(text).split(",") if p.strip()):
        lo, _, hi = part.partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()) or (hi and int(hi) < int(lo)) or (_ and not hi):
            raise InputError(f"--seeds: '{part}' is not a seed or an inclusive range LO-HI")
        seeds.extend(range(int(lo), int(hi or lo) + 1))
    if not seeds:
        raise InputError("--seeds needs at least one seed")
    if len(set(seeds)) != len(seeds):
        raise InputError(f"--seeds repeats a seed: {text}")
    return seeds


def available(detector: str, cfg) -> str | None:
    """None if ``detector`` can run with ``cfg`` (a RunConfig), else the reason it is skipped."""
    from frontend.detectors import create_detector
    try:
        create_detector(detector, cfg.detectors)
    except FrontendError as exc:
        return str(exc)
    return None


def masks_for(seq: Sequence, masks: Seq[str]) -> list[str]:
    """The masks that apply to ``seq`` (oracle only with dynamic masks)."""
    out = []
    for m in masks:
        if m == "oracle" and not (seq.images is not None and seq.images.has_dynamic_mask):
            log.warning("%s has no dynamic_mask/: skipping the oracle mask", seq.name)
            continue
        out.append(m)
    return out


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def median_record(records: list[dict]) -> dict:
    """One record from repeats: numeric keys → median over the repeats that have a value (an int when every
    value is an int and the median is whole), None if none has one; other keys from the first record."""
    out = dict(records[0])
    for key in out:
        present = [r[key] for r in records if r.get(key) is not None]
        if present and all(_is_number(v) for v in present):
            med = float(np.median(present))
            out[key] = int(med) if all(isinstance(v, int) for v in present) and med.is_integer() else med
    out["repeats"] = len(records)
    return out


def bench(sequences: Seq[Sequence], base, detectors: Seq[str], masks: Seq[str], repeats: int = 1,
          progress: bool = True) -> tuple[list[dict], list[str]]:
    """Run every (sequence, detector, mask) ``repeats`` times; return (records, skipped-notes)."""
    from ldyno.evaluation.records import empty_record
    from ldyno.pipeline import run_sequence, trajectory_scores
    if repeats < 1:
        raise InputError(f"--repeats must be >= 1, got {repeats}")
    records: list[dict] = []
    skipped: list[str] = []
    for det in detectors:
        why = available(det, base)
        if why is not None:
            skipped.append(f"{det}: {why}")
    dets = [d for d in detectors if not any(s.startswith(f"{d}:") for s in skipped)]
    for i, seq in enumerate(sequences):
        for det in dets:
            for mask in masks_for(seq, masks):
                reps, seeds = [], []
                for r in range(repeats):
                    seeds.append(base.seed + i * repeats + r)
                    cfg = dataclasses.replace(base, detector=det, mask=mask, seed=seeds[-1],
                                              dataset=seq.dataset, path=str(seq.path))
                    res = run_sequence(seq, cfg, progress=progress)
                    rec = empty_record(**res.record)
                    rec.update(trajectory_scores(res))
                    reps.append(rec)
                    if mask != "random":
                        break   # deterministic masks: one run; timings are repeated only for random
                records.append(median_record(reps))
                records[-1]["mask_seeds"] = " ".join(map(str, seeds)) if mask == "random" else None
                log.info("%s %s/%s: ATE %s", seq.name, det, mask, records[-1].get("ate_rmse_m"))
    return records, skipped


def _spread(values: list) -> dict:
    """median / min / max of the numbers among ``values`` (None each when there is none) and their count."""
    v = [float(x) for x in values if _is_number(x) and np.isfinite(x)]
    if not v:
        return {"median": None, "min": None, "max": None, "n": 0}
    return {"median": float(np.median(v)), "min": float(np.min(v)), "max": float(np.max(v)), "n": len(v)}


def summarize(records: list[dict], masks: Seq[str]) -> list[dict]:
    """One flat row per detector × mask: ``sequences`` (how many ran it) and, per numeric figure ``k`` of the
    records, ``k_median``, ``k_min``, ``k_max`` over the sequences (None where no sequence has the figure)."""
    keys = [k for k in dict.fromkeys(k for r in records for k in r)
            if k not in ("repeats", "mask_seeds") and any(_is_number(r.get(k)) for r in records)]
    out = []
    for det in dict.fromkeys(r["detector"] for r in records):
        for mask in masks:
            rows = [r for r in records if r["detector"] == det and r["mask"] == mask]
            if not rows:
                continue
            row = {"detector": det, "mask": mask, "sequences": len(rows), "spread": SPREAD}
            for k in keys:
                st = _spread([r.get(k) for r in rows])
                row.update({f"{k}_median": st["median"], f"{k}_min": st["min"], f"{k}_max": st["max"]})
            out.append(row)
    return out


def ratio_rows(records: list[dict]) -> list[dict]:
    """Per sequence × detector × :data:`RATIOS` entry: both figures and their ratio (None when either is missing
    or the denominator is 0)."""
    out = []
    by = {(r["sequence"], r["detector"], r["mask"]): r for r in records}
    for seq in dict.fromkeys(r["sequence"] for r in records):
        for det in dict.fromkeys(r["detector"] for r in records if r["sequence"] == seq):
            for key, num, den in RATIOS:
                a, b = by.get((seq, det, num)), by.get((seq, det, den))
                if a is None or b is None:
                    continue
                va, vb = a.get(key), b.get(key)
                ok = _is_number(va) and _is_number(vb) and vb != 0
                out.append({"sequence": seq, "detector": det, "figure": key, "numerator": num, "denominator": den,
                            "numerator_value": va, "denominator_value": vb, "ratio": va / vb if ok else None})
    return out


def ratio_summary(rows: list[dict]) -> list[dict]:
    """Per detector × ratio: median and min–max over the sequences, and on how many the ratio is below 1."""
    out = []
    for det, key, num, den in dict.fromkeys((r["detector"], r["figure"], r["numerator"], r["denominator"])
                                            for r in rows):
        vals = [r["ratio"] for r in rows if (r["detector"], r["figure"], r["numerator"], r["denominator"]) ==
                (det, key, num, den)]
        st = _spread(vals)
        out.append({"detector": det, "figure": key, "numerator": num, "denominator": den, "sequences": st["n"],
                    "median": st["median"], "min": st["min"], "max": st["max"],
                    "below_1": sum(1 for v in vals if v is not None and v < 1)})
    return out


def summary_table(summary: list[dict], ratios: list[dict], masks: Seq[str], n_sequences: int) -> str:
    """Markdown: the :data:`TABLES` over sequences, each cell ``median [min–max]``, then the ratio table."""
    parts = []
    present = [m for m in masks if any(r["mask"] == m for r in summary)]
    for title, figures in TABLES:
        head = ["detector"] + [f"{name} {MASK_LABELS.get(m, m)}" for _, name in figures for m in present]
        lines = [f"### median [{SPREAD}] over {n_sequences} sequences: {title}", "",
                 "| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
        for det in dict.fromkeys(r["detector"] for r in summary):
            by_mask = {r["mask"]: r for r in summary if r["detector"] == det}
            cells = [det]
            for key, _ in figures:
                for m in present:
                    r = by_mask.get(m, {})
                    med = r.get(f"{key}_median")
                    cells.append("–" if med is None else
                                 f"{_fmt(med)} [{_fmt(r.get(f'{key}_min'))}–{_fmt(r.get(f'{key}_max'))}]")
            lines.append("| " + " | ".join(cells) + " |")
        parts.append("\n".join(lines))
    if ratios:
        lines = [f"### per-sequence ratios, median [{SPREAD}] over the sequences", "",
                 "| detector | ratio | median | spread | sequences | below 1 |", "|---|---|---|---|---|---|"]
        for r in ratios:
            name = f"{r['figure']} {MASK_LABELS.get(r['numerator'], r['numerator'])} / " \
                   f"{MASK_LABELS.get(r['denominator'], r['denominator'])}"
            spread = "–" if r["median"] is None else f"{_fmt(r['min'])}–{_fmt(r['max'])}"
            lines.append(f"| {r['detector']} | {name} | {_fmt(r['median'])} | {spread} | {r['sequences']} | "
                         f"{r['below_1']} |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def paper_table(records: list[dict], masks: Seq[str]) -> str:
    """Markdown: per sequence, the two tables of :data:`TABLES`; detector rows; per figure one column per
    mask (full = ``none``, ours = ``learned``, random, oracle)."""
    parts = []
    for seq in dict.fromkeys(r["sequence"] for r in records):
        rows = [r for r in records if r["sequence"] == seq]
        present = [m for m in masks if any(r["mask"] == m for r in rows)]
        for title, figures in TABLES:
            head = ["detector"] + [f"{name} {MASK_LABELS.get(m, m)}" for _, name in figures for m in present]
            lines = [f"### {seq}: {title}", "", "| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
            for det in dict.fromkeys(r["detector"] for r in rows):
                by_mask = {r["mask"]: r for r in rows if r["detector"] == det}
                cells = [det] + [_fmt(by_mask.get(m, {}).get(key)) for key, _ in figures for m in present]
                lines.append("| " + " | ".join(cells) + " |")
            parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        if abs(v) >= 100:
            return f"{v:.1f}"
        if abs(v) >= 1:
            return f"{v:.2f}"
        return f"{v:.4f}"
    return str(v)


def csv_text(records: list[dict]) -> str:
    keys = list(dict.fromkeys(k for r in records for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in records:
        w.writerow({k: "" if r.get(k) is None else r.get(k) for k in keys})
    return buf.getvalue()


def write_bench(out: str | Path, records: list[dict], skipped: list[str], masks: Seq[str], base,
                force: bool = False) -> Path:
    """Write bench.json, bench.csv, bench_summary.json/.csv, bench_ratios.csv, bench.md and config.yaml atomically
    into ``out`` (bench.md leads with the tables over sequences when there are several)."""
    from ldyno.config import dump_yaml
    from ldyno.evaluation.records import write_json
    from ldyno.outdir import atomic_dir
    summary = summarize(records, masks)
    ratios = ratio_rows(records)
    ratio_sum = ratio_summary(ratios)
    n_seq = len(dict.fromkeys(r["sequence"] for r in records))
    with atomic_dir(out, force) as tmp:
        write_json(tmp / "bench.json", records)
        (tmp / "bench.csv").write_text(csv_text(records))
        write_json(tmp / "bench_summary.json", {"spread": SPREAD, "sequences": list(dict.fromkeys(
            r["sequence"] for r in records)), "cells": summary, "ratios": ratio_sum})
        (tmp / "bench_summary.csv").write_text(csv_text(summary))
        (tmp / "bench_ratios.csv").write_text(csv_text(ratios))
        md = (summary_table(summary, ratio_sum, masks, n_seq) + "\n" if n_seq > 1 else "") + paper_table(records, masks)
        if skipped:
            md += "\nSkipped: " + "; ".join(skipped) + "\n"
        (tmp / "bench.md").write_text(md)
        (tmp / "config.yaml").write_text(dump_yaml(base))
    return Path(out)
