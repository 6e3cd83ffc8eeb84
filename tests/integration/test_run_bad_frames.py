"""`run` over a frame that does not decode: skipped with a warning and counted (``frames_skipped``), or with
``--strict`` the one ``error:`` line (exit 2) on a line of its own even while a progress bar is drawn."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from ldyno.cli import main
from ldyno.evaluation.trajectories import read_trajectory

DECODE = "image fails to decode (empty, truncated or not an image)"


def _images(seq: Path) -> list[Path]:
    return sorted((seq / "mav0/cam0/data").glob("*.png"))


def _run(seq: Path, out: Path, *extra: str) -> int:
    return main(["run", "--dataset", "euroc", "--path", str(seq), "--mask", "none", "--out", str(out), "--quiet",
                 *extra])


def test_strict_error_line_is_not_glued_to_the_progress_bar(tiny_euroc, tmp_path: Path):
    seq = tiny_euroc(n_frames=10, width=64, height=48)
    bad = _images(seq)[4]
    bad.write_bytes(b"\x89PNG\r\n\x1a\n broken")
    proc = subprocess.run([sys.executable, "-m", "ldyno.cli", "run", "--dataset", "euroc", "--path", str(seq),
                           "--mask", "none", "--strict", "--out", str(tmp_path / "out")],   # bar enabled
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "frame/s" in proc.stderr                              # the bar was drawn
    lines = proc.stderr.split("\n")
    assert lines[-1] == "" and lines[-2] == f"error: {bad}: {DECODE}"
    assert sum("error:" in line for line in lines) == 1          # and nothing glued in front of it
    assert not (tmp_path / "out").exists()                       # nothing half-written


def test_bad_frame_is_skipped_and_counted(tiny_euroc, tmp_path: Path, caplog):
    seq = tiny_euroc(n_frames=10, width=64, height=48)
    assert _run(seq, tmp_path / "clean") == 0
    imgs = _images(seq)
    t_bad = int(imgs[4].stem)
    imgs[4].write_bytes(b"not a png at all")
    with caplog.at_level(logging.WARNING, logger="ldyno"):
        rc = _run(seq, tmp_path / "out")
    assert rc == 0
    warnings = [r.getMessage() for r in caplog.records if "skipped" in r.getMessage()]
    assert warnings == [f"{imgs[4]}: {DECODE}; frame 4 (t={t_bad} ns) skipped: no pose there, the IMU is "
                        "integrated across the gap (--strict makes this an error)"]
    rec = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert rec["frames_skipped"] == 1 and rec["frames"] == 10
    assert json.loads((tmp_path / "clean" / "metrics.json").read_text())["frames_skipped"] == 0
    est = read_trajectory(tmp_path / "out" / "trajectory.tum")
    clean = read_trajectory(tmp_path / "clean" / "trajectory.tum")
    expected_t = [int(p.stem) for p in imgs if int(p.stem) != t_bad]
    assert est.t_ns.tolist() == expected_t                       # no row for the skipped frame
    np.testing.assert_array_equal(read_trajectory(tmp_path / "out" / "trajectory.csv").t_ns, expected_t)
    # the IMU bridges the gap: the other poses are those of the clean run (no visual factor on noise images)
    same = np.isin(clean.t_ns, est.t_ns)
    np.testing.assert_allclose(est.positions_xyz, clean.positions_xyz[same], atol=1e-6)
    np.testing.assert_allclose(est.T_world_body[:, :3, :3], clean.T_world_body[same, :3, :3], atol=1e-6)


def test_bad_first_frame_is_skipped_too(tiny_euroc, tmp_path: Path):
    seq = tiny_euroc(n_frames=6, width=64, height=48)
    imgs = _images(seq)
    imgs[0].write_bytes(b"")
    assert _run(seq, tmp_path / "out") == 0
    rec = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert rec["frames_skipped"] == 1
    assert read_trajectory(tmp_path / "out" / "trajectory.tum").t_ns.tolist() == [int(p.stem) for p in imgs[1:]]


def test_fewer_than_two_decodable_frames_is_an_error(tiny_euroc, tmp_path: Path, capsys):
    seq = tiny_euroc(n_frames=3, width=64, height=48)
    imgs = _images(seq)
    imgs[0].write_bytes(b"")
    imgs[2].write_bytes(b"garbage")
    assert _run(seq, tmp_path / "out") == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: {seq}: only 1 of 3 frames decode (need 2); first that does not: {imgs[0]}: {DECODE}"
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("strict", [False, True])
def test_other_bad_frames_stay_errors(tiny_euroc, tmp_path: Path, capsys, strict: bool):
    """Only a failed decode is skipped: a frame of the wrong size is an error with or without --strict."""
    seq = tiny_euroc(n_frames=6, width=64, height=48)
    bad = _images(seq)[3]
    cv2.imwrite(str(bad), np.zeros((48, 63), np.uint8))
    assert _run(seq, tmp_path / "out", *(["--strict"] if strict else [])) == 2
    assert capsys.readouterr().err.strip() == f"error: {bad}: image is 63x48, expected 64x48"


def test_strict_in_process_message_and_exit_code(tiny_euroc, tmp_path: Path, capsys):
    seq = tiny_euroc(n_frames=6, width=64, height=48)
    bad = _images(seq)[2]
    bad.write_bytes(b"not a png at all")
    assert _run(seq, tmp_path / "out", "--strict") == 2
    assert capsys.readouterr().err.strip() == f"error: {bad}: {DECODE}"
