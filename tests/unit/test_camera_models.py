"""frontend.camera projection / unprojection of radtan and equidistant (Kannala–Brandt) against closed forms.

The truths here are written out from the model definitions (OpenCV's plumb-bob and cv2.fisheye / Kalibr's
equidistant), not taken from frontend.camera; the unprojection truth inverts the fisheye polynomial by
bisection, independently of OpenCV's iterative undistortion.
"""

import cv2
import numpy as np
import pytest

from frontend.camera import distort_normalized, project_points, undistort_points
from ldyno.data.synthetic.config import SynthConfig
from ldyno.data.synthetic.motion import synth_camera

EUROC = synth_camera(SynthConfig(camera="radtan"))
FISHEYE = synth_camera(SynthConfig(camera="equidistant"))
TUMVI_K = np.array([[190.97847715, 0.0, 254.93170606], [0.0, 190.97330705, 256.8974429], [0.0, 0.0, 1.0]])
TUMVI_KB4 = np.array([0.0034823894022493434, 0.0007150348452162257, -0.0020532361418706202, 0.00020293673591811182])


def _radtan_closed_form(P: np.ndarray, K: np.ndarray, d: np.ndarray) -> np.ndarray:
    k1, k2, p1, p2 = d
    x, y = P[:, 0] / P[:, 2], P[:, 1] / P[:, 2]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], 1)


def _theta_d(theta: np.ndarray, k: np.ndarray) -> np.ndarray:
    t2 = theta * theta
    return theta * (1 + k[0] * t2 + k[1] * t2 ** 2 + k[2] * t2 ** 3 + k[3] * t2 ** 4)


def _kb_closed_form(P: np.ndarray, K: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Kannala–Brandt: the ray at angle theta from the axis lands at radius theta_d(theta) on the unit plane."""
    r = np.hypot(P[:, 0], P[:, 1])
    theta = np.arctan2(r, P[:, 2])
    s = _theta_d(theta, k) / r
    return np.stack([K[0, 0] * P[:, 0] * s + K[0, 2], K[1, 1] * P[:, 1] * s + K[1, 2]], 1)


def _kb_inverse_closed_form(px: np.ndarray, K: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Pixels → normalised (x/z, y/z): theta from theta_d by bisection on [0, pi/2) (theta_d is increasing there)."""
    xd = (px[:, 0] - K[0, 2]) / K[0, 0]
    yd = (px[:, 1] - K[1, 2]) / K[1, 1]
    rd = np.hypot(xd, yd)
    lo, hi = np.zeros_like(rd), np.full_like(rd, np.pi / 2 - 1e-6)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        below = _theta_d(mid, k) < rd
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    s = np.tan(0.5 * (lo + hi)) / rd
    return np.stack([xd * s, yd * s], 1)


def _rays(rng, n: int, max_angle_deg: float) -> np.ndarray:
    """Points in front of the camera at angles up to ``max_angle_deg`` from the optical axis, 0.3–20 m away."""
    theta = np.radians(rng.uniform(0.5, max_angle_deg, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    b = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)
    return b * rng.uniform(0.3, 20.0, (n, 1))


def _grid(cam, step: int = 7) -> np.ndarray:
    us, vs = np.meshgrid(np.arange(0, cam.width, step, dtype=float), np.arange(0, cam.height, step, dtype=float))
    g = np.stack([us.ravel(), vs.ravel()], 1)
    return np.concatenate([g, [[0, 0], [cam.width - 1, 0], [0, cam.height - 1], [cam.width - 1, cam.height - 1]]])


@pytest.mark.parametrize("K,k,max_deg", [(FISHEYE.K, FISHEYE.distortion, 80.0), (TUMVI_K, TUMVI_KB4, 89.0)])
def test_equidistant_projection_matches_the_closed_form_and_cv2_fisheye(K, k, max_deg):
    P = _rays(np.random.default_rng(0), 2000, max_deg)
    px, front = project_points(P, K, k, "equidistant")
    assert front.all()
    truth = _kb_closed_form(P, K, k)
    assert np.abs(px - truth).max() < 1e-9                      # px (measured ~3e-13: float64 round-off)
    cv_px, _ = cv2.fisheye.projectPoints(P.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, k)
    assert np.abs(cv_px.reshape(-1, 2) - truth).max() < 1e-9


def test_radtan_projection_matches_the_closed_form():
    P = _rays(np.random.default_rng(1), 2000, 50.0)
    px, front = project_points(P, EUROC.K, EUROC.distortion, "radtan")
    assert front.all()
    assert np.abs(px - _radtan_closed_form(P, EUROC.K, EUROC.distortion)).max() < 1e-9


@pytest.mark.parametrize("cam", [EUROC, FISHEYE], ids=["radtan", "equidistant"])
def test_unproject_then_project_round_trips_over_the_whole_image(cam):
    px = _grid(cam)
    xy = undistort_points(px, cam.K, cam.distortion, cam.distortion_model)
    z = np.random.default_rng(2).uniform(0.3, 20.0, (len(px), 1))
    back, front = project_points(np.concatenate([xy * z, z], 1), cam.K, cam.distortion, cam.distortion_model)
    assert front.all()
    assert np.abs(back - px).max() < 1e-8                       # px (measured ≤ 1e-10: undistortion converged)
    closed = (_radtan_closed_form(np.concatenate([xy, np.ones((len(xy), 1))], 1), cam.K, cam.distortion)
              if cam.distortion_model == "radtan" else _kb_closed_form(np.concatenate([xy, np.ones((len(xy), 1))], 1),
                                                                        cam.K, cam.distortion))
    assert np.abs(closed - px).max() < 1e-8


@pytest.mark.parametrize("K,k", [(FISHEYE.K, FISHEYE.distortion), (TUMVI_K, TUMVI_KB4)])
def test_equidistant_unprojection_matches_the_bisection_inverse(K, k):
    # every pixel of a 752×480 (or TUM-VI 512×512) image within 85° of the axis
    W, H = (752, 480) if K is FISHEYE.K else (512, 512)
    us, vs = np.meshgrid(np.arange(0, W, 5, dtype=float), np.arange(0, H, 5, dtype=float))
    px = np.stack([us.ravel(), vs.ravel()], 1)
    truth = _kb_inverse_closed_form(px, K, k)
    ang = np.arctan(np.hypot(truth[:, 0], truth[:, 1]))
    px, truth, ang = px[ang < np.radians(85)], truth[ang < np.radians(85)], ang[ang < np.radians(85)]
    xy = undistort_points(px, K, k, "equidistant")
    # compared as ray angles (normalised coordinates blow up as tan(theta) near 90°); atan2 keeps precision
    b0, b1 = (np.concatenate([v, np.ones((len(v), 1))], 1) for v in (xy, truth))
    err = np.arctan2(np.linalg.norm(np.cross(b0, b1), axis=1), np.sum(b0 * b1, 1))
    assert np.degrees(err).max() < 1e-9, np.degrees(err).max()  # measured ~6e-14°
    assert np.degrees(ang).max() > 60


def test_fisheye_synth_camera_is_wide():
    """The rendered fisheye sees 123° across the centre row (EuRoC cam0: ~93°), 146° on the diagonal."""
    def angle_deg(cam, u, v):
        return np.degrees(np.arctan(np.hypot(*undistort_points(np.array([[u, v]]), cam.K, cam.distortion,
                                                                cam.distortion_model)[0])))
    row = FISHEYE.K[1, 2]
    across = angle_deg(FISHEYE, -0.5, row) + angle_deg(FISHEYE, FISHEYE.width - 0.5, row)
    diag = angle_deg(FISHEYE, -0.5, -0.5) + angle_deg(FISHEYE, FISHEYE.width - 0.5, FISHEYE.height - 0.5)
    euroc = angle_deg(EUROC, -0.5, EUROC.K[1, 2]) + angle_deg(EUROC, EUROC.width - 0.5, EUROC.K[1, 2])
    assert 120 < across < 126 and 143 < diag < 150 and 90 < euroc < 96, (across, diag, euroc)
    assert (FISHEYE.width, FISHEYE.height, FISHEYE.distortion_model) == (752, 480, "equidistant")


def test_distort_normalized_zero_and_axis():
    # the optical axis lands on the principal point for every model
    for cam in (EUROC, FISHEYE):
        c = distort_normalized(np.zeros((1, 2)), cam.K, cam.distortion, cam.distortion_model)[0]
        assert np.abs(c - cam.K[:2, 2]).max() < 1e-12
