"""A run freezes the objects built before its frame loop out of the garbage collector's passes (``gc.freeze``) for
that loop only, and leaves a caller's own freeze alone."""

from __future__ import annotations

import gc

from ldyno.data import open_sequence
from ldyno.data.sequence import FramePrefetcher
from ldyno.pipeline import RunConfig, run_sequence


def _run_recording_freeze(synth_short, monkeypatch) -> list[int]:
    """Run 6 frames of the short sequence; the freeze count each time a frame is loaded (inside the loop)."""
    seen: list[int] = []
    load = FramePrefetcher.load

    def recording(self, i):
        seen.append(gc.get_freeze_count())
        return load(self, i)
    monkeypatch.setattr(FramePrefetcher, "load", recording)
    cfg = RunConfig(dataset="synthetic", path=str(synth_short), backend="vo", mask="none", max_frames=6)
    run_sequence(open_sequence("synthetic", synth_short), cfg, progress=False)
    return seen


def test_the_frame_loop_runs_frozen_and_unfreezes_after(synth_short, monkeypatch):
    assert gc.get_freeze_count() == 0
    seen = _run_recording_freeze(synth_short, monkeypatch)
    assert len(seen) >= 6 and min(seen) > 1000, seen   # everything imported and built so far (~10^5 objects)
    assert gc.get_freeze_count() == 0                  # nothing stays frozen after the run


def test_a_callers_freeze_is_left_to_the_caller(synth_short, monkeypatch):
    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        seen = _run_recording_freeze(synth_short, monkeypatch)
        # the run froze nothing more, and undid nothing of the caller's (frozen objects freed by their reference
        # counts leave the count: a few)
        assert seen and all(frozen - 100 <= n <= frozen for n in seen), (frozen, seen)
        assert frozen - 100 <= gc.get_freeze_count() <= frozen
    finally:
        gc.unfreeze()
