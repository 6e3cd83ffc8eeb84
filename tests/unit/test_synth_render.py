"""Synthetic renderer: depth/ids against the scene geometry, near clipping, anti-aliasing, coverage."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ldyno.data.synthetic.config import SynthConfig
from ldyno.data.synthetic.render import NEAR_M, Renderer
from ldyno.data.synthetic.scene import ID_STATIC


def _surface_distance(X: np.ndarray, objects, t_s: float, margin_m) -> np.ndarray:
    """Distance of world points X (N,3) to the nearest rectangle among ``objects`` posed at ``t_s``.

    A point counts as over a rectangle when it is within ``margin_m`` (per point) of its edges: the
    rasteriser fills pixels whose centre is up to about a pixel outside a polygon.
    """
    best = np.full(len(X), np.inf)
    for obj in objects:
        T = np.eye(4) if obj.pose is None else obj.pose(t_s)
        for s in obj.surfaces:
            o = T[:3, :3] @ s.origin + T[:3, 3]
            u, v, n = T[:3, :3] @ s.u, T[:3, :3] @ s.v, T[:3, :3] @ s.normal
            rel = X - o
            lu, lv = np.linalg.norm(u), np.linalg.norm(v)
            a, b = rel @ u / lu, rel @ v / lv
            inside = (a > -margin_m) & (a < lu + margin_m) & (b > -margin_m) & (b < lv + margin_m)
            best = np.where(inside, np.minimum(best, np.abs(rel @ n)), best)
    return best


def _backproject(r: Renderer, frame, i: int):
    cam = r.motion.camera
    H, W = frame.depth_m.shape
    us, vs = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    norm = cam.undistort_points(np.stack([us.ravel(), vs.ravel()], 1))
    z = frame.depth_m.ravel().astype(float)
    Xc = np.concatenate([norm * z[:, None], z[:, None]], 1)
    T = r.motion.T_world_cam(r.motion.cam_t_ns[i])[0]
    return Xc @ T[:3, :3].T + T[:3, 3], z


# Silhouette pixels (~0.5 %) are filled from the nearer surface's plane one pixel beyond its edge, and
# with distortion depth/ids are resampled to the nearest pinhole pixel: hence 99 %, not all.
@pytest.mark.parametrize("camera,distort,tol_abs,tol_rel", [("radtan", False, 1e-3, 1e-4), ("radtan", True, 0.01, 0.01),
                                                            ("equidistant", True, 0.01, 0.01)])
def test_depth_and_ids_lie_on_the_scene_surfaces(camera, distort, tol_abs, tol_rel):
    r = Renderer(SynthConfig(seed=1, duration_s=20.0, width=188, height=120, distort=distort, distractors=4,
                             camera=camera))
    assert r.motion.camera.distortion_model == (camera if distort else "none")
    for i in (40, 250):
        f = r.render(i)
        assert np.all(f.depth_m > 0) and np.all(f.ids > 0)   # a closed room: every pixel sees a surface
        X, z = _backproject(r, f, i)
        t_s = float(r.motion.seconds(r.motion.cam_t_ns[i]))
        ids = f.ids.ravel()
        for oid in np.unique(ids):
            objs = [o for o in r.scene.objects if o.object_id == oid]
            sel = ids == oid
            d = _surface_distance(X[sel], objs, t_s, 1.5 * z[sel] / r.motion.camera.K[0, 0])
            ok = d <= tol_abs + tol_rel * z[sel]
            assert ok.mean() >= 0.99, (oid, ok.mean(), np.percentile(d, 99))
        assert f.dynamic_mask.sum() == (f.ids >= 2).sum() and (f.ids == ID_STATIC).mean() > 0.5


def test_near_plane_clipping_close_to_a_wall():
    """A camera 0.2 m from the +x wall looking along it: the wall spans behind the camera."""
    r = Renderer(SynthConfig(seed=0, width=188, height=120, distort=False, distractors=0, image_noise_std=0))
    z_c = np.array([np.sin(np.radians(10)), np.cos(np.radians(10)), 0.0])   # along +y, 10° into the wall
    x_c = np.cross([0, 0, -1.0], z_c)      # camera x (right) = down × forward
    y_c = np.cross(z_c, x_c)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x_c, y_c, z_c])
    T[:3, 3] = [3.8, -1.0, 1.5]
    f = r.render_pose(T, 0.0)
    assert np.all(f.depth_m >= NEAR_M) and np.all(f.ids > 0)
    H, W = f.depth_m.shape
    us, vs = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    K = r.motion.camera.K
    rays = np.stack([(us - K[0, 2]) / K[0, 0], (vs - K[1, 2]) / K[1, 1], np.ones_like(us)], -1).reshape(-1, 3)
    X = (rays * f.depth_m.reshape(-1, 1)) @ T[:3, :3].T + T[:3, 3]
    d = _surface_distance(X, r.scene.objects, 0.0, 1.5 * f.depth_m.ravel() / K[0, 0])
    assert np.all(d <= 1e-3 + 1e-4 * f.depth_m.ravel())
    on_wall = np.abs(X[:, 0] - 4.0) < 1e-3
    assert on_wall.mean() > 0.2 and f.depth_m.ravel()[on_wall].min() < 0.3   # the clipped wall is close


def test_low_resolution_render_is_the_area_average_of_full_resolution():
    """Mip-mapped sampling: rendering at 1/4 size ≈ INTER_AREA of the full render (aliasing would not)."""
    kw = dict(seed=0, distort=False, image_noise_std=0, distractors=0)
    hi = Renderer(SynthConfig(width=752, height=480, **kw))
    lo = Renderer(SynthConfig(width=188, height=120, **kw))
    for i in (50, 400):
        ref = cv2.resize(hi.render(i).image.astype(np.float32), (188, 120), interpolation=cv2.INTER_AREA)
        err = np.abs(ref - lo.render(i).image.astype(np.float32))
        assert err.mean() <= 4.5 and np.median(err) <= 3.0, (err.mean(), np.median(err))


def test_distractor_coverage_and_visibility():
    r = Renderer(SynthConfig(seed=0, distractors=4, width=188, height=120))
    cov = np.array([[(r.render(i).ids == 2 + k).mean() for k in range(4)] for i in range(0, len(r), 20)])
    for k, (lo, hi) in enumerate([(0.05, 0.25), (0.05, 0.25), (0.02, 0.25), (0.02, 0.25)]):
        vis = cov[:, k] > 0.01
        assert vis.mean() >= 0.6, (k, vis.mean())
        assert lo <= np.median(cov[vis, k]) <= hi, (k, np.median(cov[vis, k]))
        assert cov[:, k].max() <= 0.45
    assert (cov.sum(1) > 0.01).mean() >= 0.95           # nearly every frame shows a mover


def test_render_is_deterministic_and_noise_is_small():
    cfg = SynthConfig(seed=3, duration_s=2.0, width=188, height=120)
    a, b = Renderer(cfg).render(7), Renderer(cfg).render(7)
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    clean = Renderer(SynthConfig(**{**cfg.__dict__, "image_noise_std": 0.0})).render(7)
    diff = a.image.astype(float) - clean.image
    assert 0.8 <= diff.std() <= 1.2 and abs(diff.mean()) < 0.1
    other = Renderer(SynthConfig(**{**cfg.__dict__, "seed": 4})).render(7)
    assert not np.array_equal(a.image, other.image)
