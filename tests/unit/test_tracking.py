"""frontend.tracking: KLT tracks move with the image to sub-pixel accuracy, keep their ids, end outside the keep
mask, and new ones respect the spacing and the cap."""

import cv2
import numpy as np
import pytest

from frontend.errors import FrontendError
from frontend.tracking import KltConfig, KltTracker

F = 450.0


def _texture(seed: int = 0, hw=(240, 320)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, hw).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _shift(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    return cv2.warpAffine(img, np.float32([[1, 0, dx], [0, 1, dy]]), img.shape[::-1], flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)


def _undistort(px: np.ndarray) -> np.ndarray:       # a pinhole camera without distortion, centre (160, 120)
    return (np.asarray(px, np.float64) - [160.0, 120.0]) / F


def _grid(step: int = 30) -> np.ndarray:
    ys, xs = np.mgrid[30:210:step, 30:290:step]
    return np.c_[xs.ravel(), ys.ravel()].astype(np.float32)


def test_tracks_follow_a_subpixel_shift_and_keep_their_ids():
    img0 = _texture()
    img1 = _shift(img0, 2.3, -1.7)
    t = KltTracker(KltConfig(max_tracks=500, min_distance_px=10), _undistort, F)
    ids0, p0 = t.step(img0, _grid())
    ids1, p1 = t.step(img1, np.zeros((0, 2), np.float32))
    assert len(ids0) == len(_grid()) and np.array_equal(ids0, np.arange(len(ids0)))
    assert len(ids1) >= 0.9 * len(ids0)
    common, a, b = np.intersect1d(ids0, ids1, return_indices=True)
    err = np.linalg.norm(p1[b] - p0[a] - [2.3, -1.7], axis=1)
    assert np.median(err) < 0.05 and err.max() < 0.3


def test_the_mask_ends_tracks_and_spacing_and_cap_hold():
    img0 = _texture(1)
    t = KltTracker(KltConfig(max_tracks=20, min_distance_px=40, mask_end_frames=1, seed_corners="never"), _undistort, F)
    ids, p = t.step(img0, _grid(20))
    assert len(ids) == 20                                            # the cap
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 1e9
    assert d.min() >= 40 - 1e-6                                      # the spacing
    mask = np.zeros(img0.shape, bool)
    mask[:, :160] = True                                             # keep the left half only
    ids2, p2 = t.step(_shift(img0, 1.0, 0.0), np.zeros((0, 2), np.float32), mask)
    left = p[:, 0] + 1.0 < 159
    assert set(ids2.tolist()) == set(ids[left].tolist()) and np.all(p2[:, 0] < 160)
    t2 = KltTracker(KltConfig(max_tracks=20, min_distance_px=40, mask_end_frames=0, seed_corners="never"), _undistort, F)
    ids3, _ = t2.step(img0, _grid(20))
    ids4, _ = t2.step(_shift(img0, 1.0, 0.0), np.zeros((0, 2), np.float32), mask)
    assert len(ids4) >= 0.9 * len(ids3)                              # the mask only seeds: tracks live on


def test_a_track_ends_after_mask_end_frames_outside_the_mask_in_a_row():
    img0 = _texture(1)
    left = np.zeros(img0.shape, bool)
    left[:, :160] = True
    none = np.zeros((0, 2), np.float32)
    t = KltTracker(KltConfig(max_tracks=20, min_distance_px=40, mask_end_frames=3, seed_corners="never"), _undistort, F)
    ids0, p0 = t.step(img0, _grid(20))
    full = np.ones(img0.shape, bool)
    # outside twice, back inside (the count resets), outside twice again: every track lives on
    for k, m in enumerate([left, left, full, left, left]):
        ids, _ = t.step(_shift(img0, 0.2 * (k + 1), 0.0), none, m)
        assert len(ids) >= 0.9 * len(ids0)
    ids, p = t.step(_shift(img0, 1.2, 0.0), none, left)              # the third frame in a row outside: they end
    assert set(ids.tolist()) == set(ids0[p0[:, 0] + 1.2 < 160].tolist()) and np.all(p[:, 0] < 160)
    assert 0 < len(ids) < 0.8 * len(ids0)


def test_a_track_that_does_not_come_back_ends():
    img0 = _texture(2)
    t = KltTracker(KltConfig(max_tracks=200, min_distance_px=10), _undistort, F)
    ids, _ = t.step(img0, _grid())
    ids2, _ = t.step(_texture(3), np.zeros((0, 2), np.float32))      # an unrelated image: nothing tracks
    assert len(ids2) <= 0.1 * len(ids)


def test_bad_image_and_config_are_errors():
    t = KltTracker(KltConfig(), _undistort, F)
    with pytest.raises(FrontendError, match="uint8"):
        t.step(np.zeros((10, 10), np.float32), np.zeros((0, 2)))
    with pytest.raises(FrontendError):
        KltConfig(max_tracks=0)


def test_seed_corners_starts_tracks_at_corners_inside_the_mask_only():
    img0 = _texture(4)
    mask = np.zeros(img0.shape, bool)
    mask[:, 160:] = True                                             # the right half only
    t = KltTracker(KltConfig(max_tracks=40, min_distance_px=15, seed_corners=True), _undistort, F)
    ids, p = t.step(img0, np.zeros((0, 2), np.float32), mask)        # no detector keypoints: corners seed them
    assert len(ids) == 40 and np.all(p[:, 0] >= 160)
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 1e9
    assert d.min() >= 15 - 1e-6
    t2 = KltTracker(KltConfig(max_tracks=40, min_distance_px=15, seed_corners="never"), _undistort, F)
    assert len(t2.step(img0, np.zeros((0, 2), np.float32), mask)[0]) == 0   # never: the detector's keypoints only


def test_keypoint_seeds_start_tracks_inside_the_mask_only():
    """seed_corners never with a mask: the detector's keypoints (found under the wider keep mask) start tracks only
    inside the mask given (the track area); before session 37 every keypoint did, so the track area was ignored."""
    img0 = _texture(5)
    mask = np.zeros(img0.shape, bool)
    mask[:, 160:] = True                                             # the right half only
    t = KltTracker(KltConfig(max_tracks=500, min_distance_px=10, seed_corners="never"), _undistort, F)
    ids, p = t.step(img0, _grid(), mask)
    right = _grid()[:, 0] >= 160
    assert len(ids) == right.sum() and np.allclose(np.sort(p[:, 0]), np.sort(_grid()[right, 0]))
    assert len(KltTracker(KltConfig(max_tracks=500, min_distance_px=10, seed_corners="never"), _undistort, F)
               .step(img0, _grid())[0]) == len(_grid())              # no mask: all of them


def test_seed_corners_masked_uses_corners_only_under_a_keep_mask():
    img0 = _texture(4)
    mask = np.zeros(img0.shape, bool)
    mask[:, 160:] = True
    kp = np.array([[50.0, 60.0], [200.0, 100.0]], np.float32)
    cfg = KltConfig(max_tracks=40, min_distance_px=15)
    assert cfg.seed_corners == "masked"
    ids, p = KltTracker(cfg, _undistort, F).step(img0, kp, mask)            # a mask: corners inside it
    assert len(ids) == 40 and np.all(p[:, 0] >= 160)
    ids, p = KltTracker(cfg, _undistort, F).step(img0, kp, None)            # no mask: the keypoints
    assert len(ids) == 2 and np.allclose(np.sort(p[:, 0]), [50.0, 200.0])
    assert KltConfig(seed_corners=True).seed_corners == "always" and KltConfig(seed_corners=False).seed_corners == "never"
    with pytest.raises(FrontendError, match="seed_corners"):
        KltConfig(seed_corners="sometimes")


def test_no_track_starts_where_the_undistortion_stretches_pixels_past_the_limit():
    """An equidistant-like lens (r_px = f·θ, so one rim pixel spans sec²θ pixels of the normalised plane): stretch
    1 at the centre, 1/cos²(60°) = 4 at θ = 60°. With a limit of 3 (cos²θ = 1/3: θ = 54.7°, r = 430 px at
    f = 450 px) no track starts beyond that radius; with 10 they do; the default 2 stops at θ = 45° (r = 353 px)."""
    c = np.array([160.0, 120.0])

    def fish(px):
        d = np.asarray(px, float) - c
        r = np.linalg.norm(d, axis=1, keepdims=True)
        theta = r / F
        return np.where(r > 0, d / np.maximum(r, 1e-12) * np.tan(theta), 0.0)

    t = KltTracker(KltConfig(max_tracks=50, min_distance_px=1, seed_corners="never", max_seed_stretch=3), fish, F)
    pts = c + np.array([[0, 0], [100, 0], [400, 0], [0, 425], [0, 440], [500, 0]], float)
    s = t.stretch(pts)
    theta = np.array([0, 100, 400, 425, 440, 500]) / F
    np.testing.assert_allclose(s, 1 / np.cos(theta) ** 2, rtol=0.02)
    assert t._inside(pts, (2000, 2000)).all()
    ids, p = t._seed(np.zeros(0, np.int64), np.zeros((0, 2), np.float32), pts.astype(np.float32), (2000, 2000))
    np.testing.assert_allclose(p, pts[:4])                              # r = 440 and 500 px (stretch 3.2, 5.2) left out
    t10 = KltTracker(KltConfig(max_tracks=50, min_distance_px=1, seed_corners="never", max_seed_stretch=10), fish, F)
    assert len(t10._seed(np.zeros(0, np.int64), np.zeros((0, 2), np.float32), pts.astype(np.float32), (2000, 2000))[0]) == 6
    t2 = KltTracker(KltConfig(max_tracks=50, min_distance_px=1, seed_corners="never"), fish, F)
    assert KltConfig().max_seed_stretch == 2.0
    np.testing.assert_allclose(t2._seed(np.zeros(0, np.int64), np.zeros((0, 2), np.float32), pts.astype(np.float32),
                                        (2000, 2000))[1], pts[:2])              # r = 400 px: stretch 2.5, left out
    with pytest.raises(FrontendError, match="max_seed_stretch"):
        KltConfig(max_seed_stretch=0.5)


def test_still_parallax_is_the_median_image_motion_of_shared_tracks_with_no_rotation_removed():
    """run's stationarity test (``ldyno.pipeline.still_parallax_px``): tracks that moved 0.25 px → 0.25; the
    tracks two frames do not share do not count; a 1 mrad turn in place moves the image by f · 1 mrad (a still
    camera neither moves nor turns); nothing shared → inf."""
    from backend.vio import TrackObservations
    from ldyno.pipeline import still_parallax_px
    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.05, 0.05, (60, 2))                     # normalised, near the optical axis
    before = TrackObservations(track_id=np.arange(60), xy_norm=xy)
    moved = xy + np.array([0.15, -0.2]) / F                    # 0.25 px
    moved[40:] += 30.0 / F                                     # tracks 40-59 jump 42 px ...
    now = TrackObservations(track_id=np.r_[np.arange(40), np.arange(100, 120)], xy_norm=moved)   # ... as new ones
    assert still_parallax_px(before, now, F) == pytest.approx(0.25, rel=0.01)
    a = 1e-3                                                    # 1 mrad about the camera's y axis
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    b = np.c_[xy, np.ones(len(xy))] @ R.T
    turned = TrackObservations(track_id=np.arange(60), xy_norm=b[:, :2] / b[:, 2:])
    assert still_parallax_px(before, turned, F) == pytest.approx(F * a, rel=0.01)
    other = TrackObservations(track_id=np.arange(200, 260), xy_norm=xy)
    assert still_parallax_px(before, other, F) == np.inf
    assert still_parallax_px(None, now, F) == np.inf


def test_corner_seeds_use_the_configured_block_size():
    """The tracker's corner seeds are OpenCV's Shi–Tomasi corners over ``corner_block_px`` × ``corner_block_px``
    (strongest first), so 3 (the default) and 7 start tracks at different places on the same texture."""
    img0 = _texture(4)
    first = {}
    for b in (3, 7):
        t = KltTracker(KltConfig(max_tracks=40, min_distance_px=15, seed_corners="always", corner_block_px=b),
                       _undistort, F)
        ids, p = t.step(img0, np.zeros((0, 2), np.float32), None)
        ref = cv2.goodFeaturesToTrack(img0, 80, 0.01, 15.0, blockSize=b).reshape(-1, 2)
        ref = ref[(ref[:, 0] >= 8) & (ref[:, 0] < 312) & (ref[:, 1] >= 8) & (ref[:, 1] < 232)][:40]
        np.testing.assert_allclose(p, ref)
        first[b] = p
    assert not np.allclose(first[3], first[7])
    for bad in (2, 4, 3.0):
        with pytest.raises(FrontendError, match="corner_block_px"):
            KltConfig(corner_block_px=bad)


def test_corners_in_a_mask_are_opencvs_on_the_whole_image():
    """``shi_tomasi_corners`` looks only at the mask's bounding box (plus the pixels a corner's score and its
    non-maximum test reach into); the corners, their order and their spacing are OpenCV's on the whole image, for
    masks of scattered cells, masks that touch the border, a few pixels, a noise mask, and an empty one."""
    from frontend.tracking import shi_tomasi_corners
    img = _texture(9, (240, 320))
    rng = np.random.default_rng(2)
    masks = []
    cells = np.zeros((240, 320), bool)
    for i in range(0, 240, 20):
        for j in range(0, 320, 20):
            if rng.random() < 0.25:
                cells[i:i + 20, j:j + 20] = True
    masks.append(cells)
    edge = np.zeros((240, 320), bool)
    edge[0:60, 250:320] = True                     # the top-right corner of the frame
    masks.append(edge)
    tiny = np.zeros((240, 320), bool)
    tiny[100:103, 50:54] = True
    masks.append(tiny)
    masks.append(rng.random((240, 320)) < 0.5)
    for mask in masks:
        for block in (3, 7):
            got = shi_tomasi_corners(img, mask, 60, 15.0, block)
            want = cv2.goodFeaturesToTrack(img, 60, 0.01, 15.0, mask=mask.astype(np.uint8), blockSize=block)
            want = np.zeros((0, 2), np.float32) if want is None else want.reshape(-1, 2)
            assert len(got) > 0 or mask is tiny
            np.testing.assert_array_equal(got, want)
    assert shi_tomasi_corners(img, np.zeros((240, 320), bool), 60, 15.0).shape == (0, 2)
    x = img.copy()
    x[:] = 0                                      # no texture: no corner anywhere
    assert shi_tomasi_corners(x, cells, 60, 15.0).shape == (0, 2)
