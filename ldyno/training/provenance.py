"""What a checkpoint was trained on: one record per sequence (name, data set, synth.yaml), and the split check
(:mod:`ldyno.splits`): training on a test seed (or on a replay whose seed is not a training or validation seed) is
an error, on a validation seed a loud warning."""

from __future__ import annotations

import logging
from pathlib import Path

import yaml

from ldyno import splits
from ldyno.data.sequence import Sequence
from ldyno.errors import InputError

log = logging.getLogger(__name__)

SYNTH_YAML = "synth.yaml"


def sequence_record(seq: Sequence) -> dict:
    """{name, dataset, path, frames, synth (the parsed synth.yaml or None)} of one sequence."""
    f = Path(seq.path) / SYNTH_YAML
    synth = None
    if Path(seq.path).is_dir() and f.is_file():
        try:
            synth = yaml.safe_load(f.read_text())
        except yaml.YAMLError as exc:
            raise InputError(f"not valid YAML: {str(exc).splitlines()[0]}", f) from None
        if not isinstance(synth, dict):
            raise InputError("expected a mapping", f)
    return {"name": seq.name, "dataset": seq.dataset, "path": str(seq.path),
            "frames": None if seq.images is None else len(seq.images), "synth": synth}


def split_of(record: dict) -> str | None:
    """'train' / 'validation' / 'test' for a synthetic sequence, None for other data. A replay of a real flight
    with a training or validation seed is in that split; with any other seed (or none) it is 'test'."""
    synth = record.get("synth")
    if synth is None:
        return None
    replay = "replay" in synth
    if replay:
        seed = synth["replay"].get("seed") if isinstance(synth["replay"], dict) else None
    else:
        seed = synth.get("seed")
    if not isinstance(seed, int):
        return "test" if replay else None
    for name, seeds in (("train", splits.TRAIN_SEEDS), ("validation", splits.VALIDATION_SEEDS),
                        ("test", splits.TEST_SEEDS)):
        if seed in seeds:
            return name
    return "test" if replay else None


def check_split(records: list[dict], role: str) -> None:
    """``role`` 'train': test data is an error, validation data a warning; 'validation': test data is an error,
    training data a warning."""
    for r in records:
        s = split_of(r)
        where = Path(r["path"]) / SYNTH_YAML
        if s == "test":
            what = ("a replay of a real flight with a seed outside the training and validation seeds"
                    if "replay" in r["synth"] else f"seed {r['synth']['seed']}")
            raise InputError(f"{what} is test data (ldyno/splits.py: test seeds {splits.TEST_SEEDS.start}–"
                             f"{splits.TEST_SEEDS.stop - 1}, and replays with other seeds); it cannot be used for "
                             f"{role}", where)
        if role == "train" and s == "validation":
            log.warning("TRAINING ON A VALIDATION SEED (%s): validation figures of this run are not held out",
                        r["path"])
        if role == "validation" and s == "train":
            log.warning("VALIDATING ON A TRAINING SEED (%s): the selection is not held out", r["path"])
        if role == "train" and s is None and r["synth"] is not None:
            log.warning("synthetic sequence %s has a seed outside every split (ldyno/splits.py)", r["path"])
