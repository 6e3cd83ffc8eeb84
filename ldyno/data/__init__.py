"""Data sets: the :class:`Sequence` type and its readers (:func:`open_sequence` picks one)."""

from __future__ import annotations

from pathlib import Path

from ldyno.data.sequence import (CameraModel, GroundTruth, ImageStream, ImuData, ImuNoise, Sequence)
from ldyno.errors import InputError

DATASETS = ("euroc", "kitti", "synthetic", "rosbag")


def open_sequence(dataset: str, path: str | Path, bag=None) -> Sequence:
    """Read the sequence at ``path`` in format ``dataset`` (synthetic folders are EuRoC folders).

    ``bag``: a :class:`ldyno.data.rosbag.BagConfig` (calibration files, topics, ground truth), needed by
    ``rosbag`` and refused by the other formats when any of its fields is set."""
    if dataset == "rosbag":
        from ldyno.data.rosbag import BagConfig, read_rosbag
        return read_rosbag(path, bag or BagConfig())
    if bag is not None and bag.given():
        raise InputError(f"{', '.join(bag.given())} only with --dataset rosbag (not {dataset})")
    if dataset in ("euroc", "synthetic"):
        from ldyno.data.euroc import read_euroc
        return read_euroc(path, dataset=dataset)
    if dataset == "kitti":
        from ldyno.data.kitti import read_kitti
        return read_kitti(path)
    raise InputError(f"unknown dataset '{dataset}' (one of {', '.join(DATASETS)})")


__all__ = ["CameraModel", "GroundTruth", "ImageStream", "ImuData", "ImuNoise", "Sequence", "open_sequence", "DATASETS"]
