"""The run's work ahead of the smoother (``_MaskMaker.ahead``: attention + detection in one thread, KLT tracks in
another, frames in flight) gives what one thread computing frame after frame gives, bit for bit."""

import numpy as np


def test_the_two_stage_stream_equals_one_thread_in_order(synth_short):
    from frontend import detectors
    from frontend.tracking import KltTracker
    from ldyno.data import open_sequence
    from ldyno.pipeline import RunConfig, _MaskMaker

    seq = open_sequence("synthetic", synth_short)
    cfg = RunConfig(dataset="synthetic", path=str(synth_short), mask="learned", threads=1)
    cam = seq.camera
    hw = (cam.height, cam.width)
    idx = np.arange(40)
    detector = detectors.create_detector(cfg.detector, cfg.detectors)

    def tracker():
        klt = KltTracker(cfg.klt, cam.undistort_points, float(cam.K[0, 0]))
        return lambda img, feat, seed_mask, keep_mask: klt.step(img, feat.keypoints_px, seed_mask)

    def detect(k, img, mask):
        return detector.detect(img, mask)

    with seq.images.prefetch(idx) as frames:
        streamed = list(_MaskMaker(cfg, seq, hw).ahead(frames, idx, detect, track=tracker()))

    masks, track = _MaskMaker(cfg, seq, hw), tracker()
    assert len(streamed) == len(idx)
    moved = 0
    for k, got in zip(idx, streamed):
        img = seq.images.load(int(k))
        mask, scores, cells, _ = masks(int(k), img)
        feat = detect(int(k), img, mask)
        ids, pts = track(img, feat, masks.track_mask(mask, scores, cells), mask)
        g_mask, g_scores, g_cells, g_ms, g_feat, g_det_ms, (g_ids, g_pts) = got
        assert np.array_equal(g_mask, mask) and np.array_equal(g_cells, cells)
        assert np.array_equal(g_scores, scores)                     # attention: the same floats
        assert np.array_equal(g_feat.keypoints_px, feat.keypoints_px)
        assert np.array_equal(g_feat.descriptors, feat.descriptors)
        assert np.array_equal(g_ids, ids) and np.array_equal(g_pts, pts)
        assert g_ms > 0 and g_det_ms > 0
        moved += int(len(ids) > 0)
    assert moved == len(idx)                                        # tracks in every frame: a real comparison
    assert len(np.unique(np.concatenate([s[1].ravel() for s in streamed]))) > 100   # scores that vary


def test_a_run_decodes_each_depth_once(synth_short, monkeypatch):
    """The run's prefetcher holds every frame the loop reads again (the depth of the frame before the one it works
    on, while the mask stream has asked for frames ahead): each measured pair's depth is decoded once."""
    from ldyno.data import open_sequence
    from ldyno.data.sequence import ImageStream
    from ldyno.pipeline import RunConfig, run_sequence
    decode = ImageStream.load_depth_m
    calls: list[int] = []
    monkeypatch.setattr(ImageStream, "load_depth_m", lambda self, i: calls.append(int(i)) or decode(self, i))
    seq = open_sequence("synthetic", synth_short)
    res = run_sequence(seq, RunConfig(dataset="synthetic", path=str(synth_short), mask="random", max_frames=40),
                       progress=False)
    pairs = res.record["pairs_measured"]
    assert pairs >= 9 and res.record["true_outlier_ratio"] is not None     # the depths were read and used
    assert len(calls) == len(set(calls)) == pairs, sorted(calls)
