"""The synthetic room: textured planar surfaces, static furniture and moving distractors.

Room: x ∈ [-4, 4], y ∈ [-3, 3], z ∈ [0, 3] m (world z up). The body flies a loop of about
2.5 × 1.7 m radius around the centre (see :mod:`motion`), looking across the room. Inside the
loop stand two pillars; along the walls stand boxes, a cabinet, a shelf, a bench and a table.
Distractors move inside the loop, in disjoint regions, so they are in view most of the time:

  1. ``walker``  — a person-sized box pacing along x through the centre,
  2. ``door``    — a door swinging on a hinge at pillar 1,
  3. ``sign``    — a board spinning about a vertical axis, left of the door,
  4. ``hanging`` — a sign spinning above head height (above the walker's lane).

Texture axes follow image axes: a surface's ``u`` is the texture's x (right), ``v`` its y (down);
the visible (front) side is the one whose normal is ``v × u``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Optional

import numpy as np

from ldyno.data.synthetic import textures as tx
from ldyno.data.synthetic.config import SynthConfig
from ldyno.data.synthetic.motion import STREAM_DISTRACTORS, STREAM_SCENE, component_rng

DEFAULT_ROOM_M = (8.0, 6.0, 3.0)   # the room's length (x), width (y) and height (z), metres


def room_bounds(room_m: tuple[float, float, float] = DEFAULT_ROOM_M) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners of a room of ``room_m`` (length x, width y, height z): centred on x = y = 0, floor at z = 0."""
    lx, ly, lz = (float(v) for v in room_m)
    return np.array([-lx / 2, -ly / 2, 0.0]), np.array([lx / 2, ly / 2, lz])


ROOM_MIN, ROOM_MAX = room_bounds()   # the default room: x ∈ [-4, 4], y ∈ [-3, 3], z ∈ [0, 3]
TILE_M = 3.0            # large surfaces are cut into tiles of at most this size (per-tile mip level;
                        # 3 m rendered 25 % faster than 1.5 m with the same anti-aliasing error)
ID_NONE, ID_STATIC = 0, 1   # id buffer values; distractor k (0-based) has id 2 + k
DISTRACTOR_NAMES = ("walker", "door", "sign", "hanging")


@dataclass(frozen=True)
class Surface:
    """A textured rectangle ``origin + a·u + b·v`` (a, b ∈ [0, 1]) in its object's frame."""

    origin: np.ndarray               # (3,) corner at texel (0, 0)
    u: np.ndarray                    # (3,) edge along the texture's x axis (m)
    v: np.ndarray                    # (3,) edge along the texture's y axis (m)
    texture: tuple[np.ndarray, ...]  # mip pyramid, level 0 first (uint8)
    two_sided: bool = False          # drawn from both sides (thin boards); else back faces are culled
    tiles: tuple[tuple[float, float, float, float], ...] = ((0.0, 1.0, 0.0, 1.0),)  # (a0, a1, b0, b1)

    @cached_property
    def normal(self) -> np.ndarray:
        n = np.cross(self.v, self.u)
        return n / np.linalg.norm(n)

    @cached_property
    def tile_ab(self) -> np.ndarray:
        """(T,4,2) surface coordinates (a, b) of each tile's corners, in polygon order."""
        return np.array([[(a0, b0), (a1, b0), (a1, b1), (a0, b1)] for a0, a1, b0, b1 in self.tiles], float)


@dataclass(frozen=True)
class SceneObject:
    """A rigid set of surfaces; ``pose(t_s)`` gives ``T_world_object`` (None = static, world frame)."""

    name: str
    object_id: int                                   # value written to the id buffer
    surfaces: tuple[Surface, ...]
    pose: Optional[Callable[[float], np.ndarray]]    # T_world_object at time t (s since start)
    bounds: tuple[np.ndarray, np.ndarray]            # world AABB (swept over all times for movers)


@dataclass(frozen=True)
class Scene:
    objects: tuple[SceneObject, ...]

    @property
    def distractors(self) -> tuple[SceneObject, ...]:
        return tuple(o for o in self.objects if o.pose is not None)


# ---------------------------------------------------------------------------------- geometry

def face(center, normal, up, width: float, height: float, img: np.ndarray, *, two_sided=False,
         tile_m: float = TILE_M) -> Surface:
    """Rectangle centred at ``center`` facing ``normal``; texture up = ``up``, right = up × normal."""
    n, up = np.asarray(normal, float), np.asarray(up, float)
    right = np.cross(up, n)
    u, v = right * width, -up * height
    origin = np.asarray(center, float) - u / 2 - v / 2
    nu, nv = max(1, int(np.ceil(width / tile_m))), max(1, int(np.ceil(height / tile_m)))
    tiles = tuple((i / nu, (i + 1) / nu, j / nv, (j + 1) / nv) for i in range(nu) for j in range(nv))
    return Surface(origin, u, v, tx.pyramid(img), two_sided, tiles)


def _tex_size(width_m: float, height_m: float, texel_m: float) -> tuple[int, int]:
    return max(8, int(round(height_m / texel_m))), max(8, int(round(width_m / texel_m)))


def box(center, size, tex: Callable[[float, float, str], np.ndarray], *, bottom: bool = False) -> list[Surface]:
    """Axis-aligned box (in its frame) centred at ``center`` with ``size`` (sx, sy, sz); outward faces."""
    c, (sx, sy, sz) = np.asarray(center, float), size
    ez = np.array([0.0, 0.0, 1.0])
    out = []
    for n, w in (((1, 0, 0), sy), ((-1, 0, 0), sy), ((0, 1, 0), sx), ((0, -1, 0), sx)):
        n = np.array(n, float)
        out.append(face(c + n * np.array([sx, sy, sz]) / 2, n, ez, w, sz, tex(w, sz, "side")))
    out.append(face(c + ez * sz / 2, ez, (0, 1, 0), sx, sy, tex(sx, sy, "top")))
    if bottom:
        out.append(face(c - ez * sz / 2, -ez, (0, 1, 0), sx, sy, tex(sx, sy, "bottom")))
    return out


def _aabb(center, size) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.asarray(center, float), np.asarray(size, float) / 2
    return c - s, c + s


# ---------------------------------------------------------------------------------- textures

def _wall_texture(rng: np.random.Generator, width_m: float, texel_m: float, *, bricks_at=None,
                  plain_at=None, height_m: float = 3.0) -> np.ndarray:
    """A painted wall: posters, pin boards, frames, switches, skirting; optional bricks / plain area. A wall
    taller than 3 m (a room grown for a replayed flight) stacks the upper parts of further such walls above it."""
    band = _wall_band(rng, width_m, texel_m, bricks_at=bricks_at, plain_at=plain_at)
    above = []
    left = height_m - 3.0
    while left > 1e-9:
        extra = _wall_band(rng, width_m, texel_m)
        rows = min(extra.shape[0], max(1, int(round(left / texel_m))))
        above.insert(0, extra[:rows])
        left -= 3.0
    return np.vstack(above + [band]) if above else band


def _wall_band(rng: np.random.Generator, width_m: float, texel_m: float, *, bricks_at=None,
               plain_at=None) -> np.ndarray:
    """The bottom 3 m of a wall (:func:`_wall_texture`)."""
    h, w = _tex_size(width_m, 3.0, texel_m)
    px = 1.0 / texel_m
    img = np.clip(rng.uniform(150, 190) + 10 * tx.value_noise(rng, h, w, (int(0.8 * px), int(0.1 * px))),
                  0, 255).astype(np.uint8)
    img[int(2.9 * px):, :] = int(rng.uniform(40, 80))                     # skirting board
    img[int(1.95 * px):int(2.0 * px), :] = int(rng.uniform(90, 120))      # dado rail
    def free(x0, x1):
        for region in (bricks_at, plain_at):
            if region is not None and x1 > region[0] - 0.1 and x0 < region[1] + 0.1:
                return False
        return True
    x = rng.uniform(0.1, 0.4)
    while x < width_m - 0.4:
        kind = int(rng.integers(0, 6))
        pw, ph, y_top = {0: (rng.uniform(0.45, 0.9), rng.uniform(0.6, 1.0), rng.uniform(0.5, 0.9)),   # poster
                         1: (rng.uniform(0.8, 1.5), rng.uniform(0.6, 1.0), rng.uniform(0.6, 0.9)),    # pin board
                         2: (rng.uniform(0.4, 0.8), rng.uniform(0.4, 0.7), rng.uniform(0.6, 1.1)),    # picture
                         3: (rng.uniform(0.8, 1.6), 1.8, 1.1),                                         # bookshelf
                         4: (rng.uniform(1.2, 2.0), rng.uniform(0.8, 1.1), rng.uniform(0.6, 0.8)),    # whiteboard
                         5: (rng.uniform(0.8, 1.4), rng.uniform(0.9, 1.2), rng.uniform(0.5, 0.7))}[kind]  # window
        if x + pw < width_m - 0.1 and free(x, x + pw):
            ih, iw = int(ph * px), int(pw * px)
            y0, x0 = int(y_top * px), int(x * px)
            if kind == 0:
                patch = tx.poster(rng, ih, iw)
            elif kind == 1:   # pin board with clutter
                patch = tx.busy(rng, ih, iw, texel_m, (110, 160))
            elif kind == 2:   # framed picture of blobs
                patch = np.clip(128 + 100 * tx.value_noise(rng, ih, iw, (max(4, iw // 3), max(3, iw // 12))),
                                0, 255).astype(np.uint8)
                tx.add_blobs(patch, rng, 8, (max(2, iw // 25), max(3, iw // 6)))
                patch[:8, :] = patch[-8:, :] = 30
                patch[:, :8] = patch[:, -8:] = 30
            elif kind == 3:
                patch = tx.bookshelf(rng, ih, iw, texel_m)
            elif kind == 4:
                patch = tx.whiteboard(rng, ih, iw)
            else:
                patch = tx.window(rng, ih, iw)
            img[y0:y0 + ih, x0:x0 + iw] = patch[:img.shape[0] - y0]
            if kind != 3 and rng.random() < 0.5 and free(x, x + 0.8):   # a radiator or cabinet below
                rh, rw = int(0.45 * px), int(min(pw, 0.8) * px)
                ry = int(2.35 * px)
                img[ry:ry + rh, x0:x0 + rw] = (tx.radiator(rh, rw, max(3, int(0.05 * px))) if rng.random() < 0.5
                                               else tx.busy(rng, rh, rw, texel_m, (90, 150)))
        x += pw + rng.uniform(0.15, 0.6)
    # small corner-rich details: switches, sockets, labels, below the dado rail
    for _ in range(int(width_m * 2)):
        sx = rng.uniform(0.1, width_m - 0.2)
        if free(sx, sx + 0.12):
            y0, x0 = int(rng.uniform(2.05, 2.7) * px), int(sx * px)
            s = int(rng.uniform(0.06, 0.14) * px)
            img[y0:y0 + s, x0:x0 + s] = int(rng.uniform(20, 240))
            img[y0 + s // 3:y0 + 2 * s // 3, x0 + s // 3:x0 + 2 * s // 3] = int(rng.uniform(20, 240))
    if bricks_at is not None:
        x0, x1 = int(bricks_at[0] * px), int(bricks_at[1] * px)
        y0 = int(0.6 * px)
        img[y0:int(2.9 * px), x0:x1] = tx.bricks(rng, int(2.9 * px) - y0, x1 - x0, int(0.24 * px), int(0.075 * px))
    if plain_at is not None:
        x0, x1 = int(plain_at[0] * px), int(plain_at[1] * px)
        flat = np.clip(rng.uniform(175, 200) + 2 * tx.value_noise(rng, int(2.9 * px), x1 - x0, (int(1.0 * px),)), 0, 255)
        img[:int(2.9 * px), x0:x1] = flat.astype(np.uint8)
    return tx.lit(img, rng, rng.uniform(0.85, 1.1))


def _floor_texture(rng: np.random.Generator, texel_m: float, size_m: tuple[float, float] = DEFAULT_ROOM_M[:2]
                   ) -> np.ndarray:
    h, w = _tex_size(size_m[0], size_m[1], texel_m)
    px = 1.0 / texel_m
    img = tx.planks(rng, h, w, int(0.15 * px))
    # a rug with geometric patterns, and some clutter (papers, cables)
    rh, rw = int(1.6 * px), int(2.4 * px)
    rug = tx.busy(rng, rh, rw, texel_m, (60, 120))
    tx.add_checker(rug, rw // 10, rh // 10, rw // 10 + int(0.5 * px), rh // 10 + int(0.5 * px), int(0.1 * px), 30, 200)
    y0, x0 = int(rng.uniform(2.0, 2.4) * px), int(rng.uniform(2.5, 3.2) * px)
    img[y0:y0 + rh, x0:x0 + rw] = rug
    tx.add_rectangles(img, rng, _per_area(25, size_m), (0.08 * px, 0.35 * px), lo=180, hi=250)
    return tx.lit(img, rng, 0.95, 0.3)


def _per_area(n: int, size_m: tuple[float, float]) -> int:
    """``n`` items of the default room's floor, scaled to a floor of ``size_m`` (n itself on the default)."""
    return max(1, int(round(n * size_m[0] * size_m[1] / (DEFAULT_ROOM_M[0] * DEFAULT_ROOM_M[1]))))


def _ceiling_texture(rng: np.random.Generator, texel_m: float, size_m: tuple[float, float] = DEFAULT_ROOM_M[:2]
                     ) -> np.ndarray:
    h, w = _tex_size(size_m[0], size_m[1], texel_m)
    px = 1.0 / texel_m
    img = np.clip(205 + 6 * tx.value_noise(rng, h, w, (int(0.5 * px), int(0.05 * px))), 0, 255).astype(np.uint8)
    step = int(0.6 * px)
    img[::step, :] = 150
    img[:, ::step] = 150
    for _ in range(_per_area(10, size_m)):  # lights and vents
        x0, y0 = int(rng.uniform(0.3, size_m[0] - 1.0) * px), int(rng.uniform(0.3, size_m[1] - 1.0) * px)
        img[y0:y0 + int(0.3 * px), x0:x0 + int(1.1 * px)] = 250 if rng.random() < 0.6 else 90
    return tx.lit(img, rng, 1.0, 0.15)


def _box_tex(rng: np.random.Generator, texel_m: float, base=(90, 190)):
    def tex(w_m: float, h_m: float, which: str) -> np.ndarray:
        h, w = _tex_size(w_m, h_m, texel_m)
        img = tx.busy(rng, h, w, texel_m, base)
        if which == "side" and rng.random() < 0.5:
            lh, lw = max(4, h // 3), max(4, w // 2)
            img[h // 4:h // 4 + lh, w // 4:w // 4 + lw] = tx.poster(rng, lh, lw)
        return tx.lit(img, rng, rng.uniform(0.7, 1.05) if which != "top" else 1.1)
    return tex


def _pillar_tex(rng: np.random.Generator, texel_m: float):
    """Concrete (fine grain) with seams, stickers and a notice at eye level."""
    def tex(w_m: float, h_m: float, which: str) -> np.ndarray:
        h, w = _tex_size(w_m, h_m, texel_m)
        px = 1.0 / texel_m
        img = np.clip(rng.uniform(120, 165) + 22 * tx.value_noise(rng, h, w, (max(4, int(0.25 * px)), 3), [1.0, 0.6]),
                      0, 255).astype(np.uint8)
        if which != "side":
            return img
        for y in np.arange(0.5, h_m, 0.75):      # formwork seams
            img[int(y * px):int(y * px) + 3] = 70
        tx.add_rectangles(img, rng, 6, (0.03 * px, 0.09 * px), rotate=True)
        y0 = int(rng.uniform(1.2, 1.5) * px)
        nh, nw = int(0.3 * px), max(8, w - int(0.06 * px))
        img[y0:y0 + nh, (w - nw) // 2:(w - nw) // 2 + nw] = tx.poster(rng, nh, nw)
        return tx.lit(img, rng, rng.uniform(0.85, 1.05), 0.1)
    return tex


# ------------------------------------------------------------------------------------- scene

def build_scene(cfg: SynthConfig, room_m: tuple[float, float, float] = DEFAULT_ROOM_M) -> Scene:
    """The room of ``cfg.scene`` with ``cfg.distractors`` movers; textures and paths from ``cfg.seed``.

    ``room_m``: the room's length, width and height (m). The default room is the one every ``synth`` sequence uses;
    a replayed flight that does not fit in it gets a larger one (:mod:`.replay`): the walls then stand farther out
    (their textures as wide as they are), the furniture along them keeps its place relative to the walls and its
    size, and a taller room stacks more wall above the usual 3 m."""
    rng = component_rng(cfg.seed, STREAM_SCENE)
    objs: list[SceneObject] = []
    ez, ey = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    wall_tx = 0.005
    lx, ly, lz = (float(v) for v in room_m)
    if lx < DEFAULT_ROOM_M[0] or ly < DEFAULT_ROOM_M[1] or lz < DEFAULT_ROOM_M[2]:
        raise ValueError(f"room {room_m} is smaller than the default {DEFAULT_ROOM_M}")
    room = [
        face((0, 0, 0), ez, ey, lx, ly, _floor_texture(rng, 0.006, (lx, ly))),
        face((0, 0, lz), -ez, ey, lx, ly, _ceiling_texture(rng, 0.008, (lx, ly))),
        face((lx / 2, 0, lz / 2), (-1, 0, 0), ez, ly, lz,
             _wall_texture(rng, ly, wall_tx, plain_at=(3.2, 5.6), height_m=lz)),
        face((-lx / 2, 0, lz / 2), (1, 0, 0), ez, ly, lz, _wall_texture(rng, ly, wall_tx, height_m=lz)),
        face((0, ly / 2, lz / 2), (0, -1, 0), ez, lx, lz,
             _wall_texture(rng, lx, wall_tx, bricks_at=(4.4, 7.4), height_m=lz)),
        face((0, -ly / 2, lz / 2), (0, 1, 0), ez, lx, lz, _wall_texture(rng, lx, wall_tx, height_m=lz)),
    ]
    objs.append(SceneObject("room", ID_STATIC, tuple(room), None, room_bounds(room_m)))
    sx, sy = lx / DEFAULT_ROOM_M[0], ly / DEFAULT_ROOM_M[1]    # furniture positions follow the walls
    furniture = [  # (name, centre of the base, size)
        ("pillar1", (0.7, 0.6), (0.3, 0.3, 3.0)),
        ("pillar2", (-0.8, -0.75), (0.3, 0.3, 3.0)),
        ("crates", (3.4, 2.4), (0.8, 0.8, 0.9)),
        ("crate_top", (3.35, 2.45), (0.5, 0.5, 0.45)),
        ("boxes", (-3.3, -2.3), (1.0, 0.7, 1.2)),
        ("cabinet", (3.6, -2.0), (0.6, 1.4, 1.8)),
        ("shelf", (-3.7, 1.5), (0.5, 1.2, 2.0)),
        ("bench", (0.5, -2.75), (1.2, 0.4, 0.8)),
        ("table", (-1.0, 2.75), (1.4, 0.4, 0.75)),
    ]
    for name, (x, y), size in furniture:
        z0 = 0.9 if name == "crate_top" else 0.0
        if name.startswith("pillar"):
            size = (size[0], size[1], lz)          # floor to ceiling
        c = (x * sx, y * sy, z0 + size[2] / 2)
        tex = _pillar_tex(rng, 0.003) if name.startswith("pillar") else _box_tex(rng, 0.004)
        objs.append(SceneObject(name, ID_STATIC, tuple(box(c, size, tex)), None, _aabb(c, size)))
    drng = component_rng(cfg.seed, STREAM_DISTRACTORS)
    makers = (_walker, _door, _sign, _hanging)
    for k in range(cfg.distractors):
        objs.append(makers[k](drng, 2 + k))
    return Scene(tuple(objs))


# -------------------------------------------------------------------------------- distractors

def _T(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _person_tex(rng: np.random.Generator, texel_m: float):
    def tex(w_m: float, h_m: float, which: str) -> np.ndarray:
        h, w = _tex_size(w_m, h_m, texel_m)
        if which == "top":
            img = np.clip(60 + 40 * tx.value_noise(rng, h, w, (max(4, w // 3),)), 0, 255).astype(np.uint8)
            tx.add_blobs(img, rng, 3, (w // 6, w // 3), 40, 120)
            return img
        img = np.zeros((h, w), np.uint8)
        head, torso = int(0.13 * h), int(0.5 * h)
        img[:head] = 150 + rng.integers(-20, 20)
        tx.add_blobs(img[:head], rng, 3, (max(2, w // 10), max(3, w // 5)), 30, 90)   # hair/eyes
        shirt = tx.busy(rng, torso - head, w, texel_m, (60, 200))
        stripe = max(3, int(0.05 / texel_m))
        shirt[(np.arange(torso - head) // stripe) % 2 == 0] //= 2
        img[head:torso] = shirt
        legs = np.clip(50 + 25 * tx.value_noise(rng, h - torso, w, (max(4, w // 4), 4)), 0, 255).astype(np.uint8)
        legs[:, w // 2 - 2:w // 2 + 2] = 20
        img[torso:] = legs
        return img
    return tex


def _walker(rng: np.random.Generator, oid: int) -> SceneObject:
    """A person (0.5 × 0.3 × 1.7 m box) pacing along x through the room centre."""
    size = (0.5, 0.3, 1.7)
    surf = tuple(box((0, 0, size[2] / 2), size, _person_tex(rng, 0.003)))
    w, ph = 2 * np.pi / rng.uniform(8.0, 10.0), rng.uniform(0, 2 * np.pi)
    wy, phy, phr = rng.uniform(0.3, 0.5), rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)

    def pose(t: float) -> np.ndarray:
        p = (1.1 * np.sin(w * t + ph), -0.25 + 0.05 * np.sin(wy * t + phy), 0.015 * (1 - np.cos(4 * w * t)))
        return _T(_rz(0.3 * np.sin(0.4 * t + phr)), p)
    return SceneObject("walker", oid, surf, pose, (np.array([-1.4, -0.52, 0.0]), np.array([1.4, 0.02, 1.75])))


def _door(rng: np.random.Generator, oid: int) -> SceneObject:
    """A 0.75 × 1.9 m door swinging ±30° about a hinge on pillar 1's -x face."""
    px = 1 / 0.003
    h, w = int(1.9 * px), int(0.75 * px)
    img = np.clip(120 + 30 * tx.value_noise(rng, h, w, (int(0.3 * px), 5), [1.0, 0.4]), 0, 255).astype(np.uint8)
    for (y0, y1) in ((0.1, 0.85), (1.0, 1.8)):                # panels
        tx.add_checker(img, int(0.08 * px), int(y0 * px), int(0.67 * px), int(y1 * px), int(0.08 * px), 70, 180)
    img[int(0.25 * px):int(0.65 * px), int(0.17 * px):int(0.57 * px)] = tx.poster(rng, int(0.4 * px), int(0.4 * px))
    img[int(0.9 * px):int(1.0 * px), int(0.6 * px):int(0.7 * px)] = 30   # handle
    hinge = np.array([0.55, 0.6, 0.0])
    surf = (face((0.375, 0.0, 0.95), (0, -1, 0), (0, 0, 1), 0.75, 1.9, img, two_sided=True),)
    w_, ph = 2 * np.pi / rng.uniform(6.0, 8.0), rng.uniform(0, 2 * np.pi)

    def pose(t: float) -> np.ndarray:
        return _T(_rz(np.pi + np.radians(30) * np.sin(w_ * t + ph)), hinge)
    return SceneObject("door", oid, surf, pose, (np.array([-0.21, 0.22, 0.0]), np.array([0.55, 0.98, 1.9])))


def _board_tex(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    img = tx.poster(rng, h, w)
    tx.add_checker(img, w // 8, h // 8, w // 8 + w // 3, h // 8 + h // 3, max(3, w // 24), 20, 230)
    return img


def _sign(rng: np.random.Generator, oid: int) -> SceneObject:
    """A 0.8 × 0.8 m board spinning about a vertical axis at (-0.9, 0.45), 1.2–2.0 m high."""
    img = _board_tex(rng, 267, 267)
    surf = (face((0, 0, 0), (0, -1, 0), (0, 0, 1), 0.8, 0.8, img, two_sided=True),)
    w, ph = rng.uniform(0.5, 0.8) * rng.choice([-1, 1]), rng.uniform(0, 2 * np.pi)

    def pose(t: float) -> np.ndarray:
        return _T(_rz(w * t + ph), (-0.9, 0.45, 1.6))
    return SceneObject("sign", oid, surf, pose, (np.array([-1.31, 0.04, 1.2]), np.array([-0.49, 0.86, 2.0])))


def _hanging(rng: np.random.Generator, oid: int) -> SceneObject:
    """A 1.0 × 0.6 m sign spinning above head height at (0.75, -0.45), 1.8–2.4 m high."""
    img = _board_tex(rng, 200, 333)
    surf = (face((0, 0, 0), (0, -1, 0), (0, 0, 1), 1.0, 0.6, img, two_sided=True),)
    w, ph = rng.uniform(0.6, 0.9) * rng.choice([-1, 1]), rng.uniform(0, 2 * np.pi)

    def pose(t: float) -> np.ndarray:
        return _T(_rz(w * t + ph), (0.75, -0.45, 2.1))
    return SceneObject("hanging", oid, surf, pose, (np.array([0.24, -0.96, 1.8]), np.array([1.26, 0.06, 2.4])))
