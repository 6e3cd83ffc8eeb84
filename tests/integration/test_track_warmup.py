"""The track warm-up (RunConfig.track_warmup_s / track_warmup_from) from the config to the track seeding."""


def test_run_passes_the_still_start_plus_the_warm_up_to_the_track_seeding(synth_short, monkeypatch):
    """The run computes the warm-up once from its own IMU (the fixture's still start is 0.5 s, then the motion
    fades in over 0.5 s) and hands it to the track seeding; off by default."""
    from ldyno.data import open_sequence
    from ldyno.pipeline import RunConfig, _MaskMaker, run_sequence
    seen = []
    orig = _MaskMaker.ahead

    def spy(self, *a, warm_up_s=0.0, **kw):
        seen.append(warm_up_s)
        return orig(self, *a, warm_up_s=warm_up_s, **kw)
    monkeypatch.setattr(_MaskMaker, "ahead", spy)
    seq = open_sequence("synthetic", synth_short)
    base = dict(dataset="synthetic", path=str(synth_short), mask="random", max_frames=12, pair_figures=False)
    run_sequence(seq, RunConfig(**base, track_warmup_s=0.25, track_warmup_from="still_end"), progress=False)
    run_sequence(seq, RunConfig(**base, track_warmup_s=0.25), progress=False)
    run_sequence(seq, RunConfig(**base), progress=False)
    assert 0.25 + 0.4 <= seen[0] <= 0.25 + 0.8, seen
    assert seen[1:] == [0.25, 0.0]
