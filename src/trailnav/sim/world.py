"""Procedural forest-trail worlds, reproducible from (seed, config).

A World is plain data: the trail, the terrain, the objects (each a list of primitives with colours) and the
look (surface, lighting, sky, fog). Turning it into a MuJoCo scene is ``trailnav.sim.scene``'s job; the
quadrotor uses only the objects' collision primitives. Objects are only placed within ``band_m`` of the trail
so scenes stay small and fast to render.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..control.frames import quat_rotate
from ..errors import BadInputError
from .terrain import Terrain
from .trail import SAMPLE_M, TRAIL_KINDS, Trail, centreline_xy, curvature_profile, widths_profile

SURFACES = ("dirt", "gravel", "stones", "grass", "leaves")
# Object classes; the segmentation class id is the index (0 = sky / nothing, 1 = ground).
CLASSES = ("none", "ground", "trail", "tree", "foliage", "undergrowth", "rock", "branch", "obstacle", "person",
           "animal", "vehicle", "quadrotor")
CLASS_ID = {c: i for i, c in enumerate(CLASSES)}
# Classes the renderer may merge into one mesh per chunk (segmented per class, not per object).
MERGEABLE = ("tree", "foliage", "undergrowth", "rock", "branch")
# Classes that count as obstacles for ground truth and collisions.
OBSTACLE_CLASSES = ("tree", "rock", "obstacle", "person", "animal", "vehicle")
_UP = (0.0, 0.0, 1.0)

PRESETS = ("default", "tiny", "paper250", "hilly1km", "straight", "zigzag")
PERSON_POSES = ("standing", "crouching")
PLACEABLE = ("person", "crouching", "animal", "vehicle", "trunk", "crate", "branch")
FACING = {"away": 0.0, "towards": math.pi, "across": math.pi / 2}  # heading relative to the trail's direction

# Bumped when the same seed and config give a different world, so cached flights are flown again
# (2: the trail's curvature noise scaled by its filter's gain, not each sample's spread;
# 3: trails on hills benched level across their width; flat worlds are unchanged;
# 4: a fifth of the people scattered along a trail crouch; worlds without people are unchanged;
# 5: half the animals on a trail stand at any angle to it (deer cross trails), not only along it; worlds without
# animals are unchanged; 6: placed obstacles (fallen trunks, branches, stumps, crates) drawn in bark and weathered
# planks instead of flat colour; worlds without them are unchanged).
WORLD_REVISION = 6
MAX_LENGTH_M = 20000.0  # longest trail a world may have


@dataclass
class WorldConfig:
    """How a world is generated. Defaults: a 120 m mixed trail in a dense Pacific-Northwest-like forest."""

    length_m: float = 120.0
    trail_kind: str = "mixed"  # straight | gentle | zigzag | mixed
    turns: int | None = None  # sharp turns (zigzag/mixed); None = about one per 35-60 m
    width_min_m: float = 1.2
    width_max_m: float = 2.5
    hill_amplitude_m: float = 0.0  # 0 = flat-ish ground (small bumps only)
    band_m: float = 20.0  # forest is built this far from the centreline (trees 8 m further, over the tile edge)
    tree_density: float = 0.09  # trees per m^2 outside the trail
    undergrowth_density: float = 1.6  # fern/bush clumps per m^2 near the trail edge, thinning with distance
    rock_density: float = 0.02
    branch_density: float = 0.03  # fallen branches per m^2
    surface: str = "random"  # one of SURFACES or random
    people: int = 0
    animals: int = 0
    vehicles: int = 0
    low_branches: int = 0  # obstacles across the trail at 1-2 m
    # Objects set where an experiment wants them, after the random ones: (class, s along the trail in m, metres
    # left (+) / right (-) of the centre line, facing "towards" the start | "away" | "across")
    placed: tuple = ()
    fog: bool = True
    randomize_look: bool = True  # randomise colours, sun, sky and fog (domain randomisation)

    @classmethod
    def preset(cls, name: str, **overrides) -> "WorldConfig":
        if name not in PRESETS:
            raise BadInputError(f"world preset {name!r} is not one of {', '.join(PRESETS)}")
        base = {
            "default": {},
            "tiny": dict(length_m=30.0, band_m=8.0, tree_density=0.05, undergrowth_density=0.3),
            "paper250": dict(length_m=250.0, trail_kind="zigzag", turns=6),
            "hilly1km": dict(length_m=1000.0, trail_kind="mixed", turns=12, hill_amplitude_m=6.0),
            "straight": dict(trail_kind="straight"),
            "zigzag": dict(trail_kind="zigzag"),
        }[name]
        return dataclasses.replace(cls(), **{**base, **overrides})

    def validate(self) -> "WorldConfig":
        if self.trail_kind not in TRAIL_KINDS:
            raise BadInputError(f"trail_kind {self.trail_kind!r} is not one of {', '.join(TRAIL_KINDS)}")
        if not 5.0 <= self.length_m <= MAX_LENGTH_M:
            raise BadInputError(f"length_m {self.length_m} must be between 5 and {MAX_LENGTH_M:g}")
        if not 0.3 <= self.width_min_m <= self.width_max_m <= 10.0:
            raise BadInputError("need 0.3 <= width_min_m <= width_max_m <= 10")
        if self.surface != "random" and self.surface not in SURFACES:
            raise BadInputError(f"surface {self.surface!r} is not one of random, {', '.join(SURFACES)}")
        if self.band_m < 2.0:
            raise BadInputError("band_m must be at least 2 m")
        for name in ("tree_density", "undergrowth_density", "rock_density", "branch_density"):
            if not 0.0 <= getattr(self, name) <= 5.0:  # per m^2; the defaults are 0.02-1.6
                raise BadInputError(f"{name} {getattr(self, name)} must be between 0 and 5 per m^2")
        for name in ("people", "animals", "vehicles", "low_branches"):
            if not 0 <= getattr(self, name) <= 1000:
                raise BadInputError(f"{name} {getattr(self, name)} must be between 0 and 1000")
        for item in self.placed:
            if not (isinstance(item, (tuple, list)) and len(item) == 4 and item[0] in PLACEABLE
                    and all(isinstance(v, (int, float)) and math.isfinite(v) for v in item[1:3])
                    and 0 <= item[1] <= self.length_m and item[3] in FACING):
                raise BadInputError(f"placed object {item!r} must be (class, s_m, lateral_m, facing) with class "
                                    f"one of {', '.join(PLACEABLE)}, 0 <= s_m <= length_m and facing one of "
                                    f"{', '.join(FACING)}")
        if self.turns is not None and not 0 <= self.turns <= 1000:
            raise BadInputError(f"turns {self.turns} must be between 0 and 1000")
        if not 0.0 <= self.hill_amplitude_m <= 100.0:
            raise BadInputError(f"hill_amplitude_m {self.hill_amplitude_m} must be between 0 and 100")
        return self


@dataclass
class Prim:
    """One primitive: kind in sphere|ellipsoid|cylinder|capsule|box (MuJoCo's size meaning) or the mesh-only
    cone (radius, half-height), frond (half-length, half-width, thickness) and blade; quat wxyz; rgba 0..1.
    Mesh-only kinds appear only in classes the renderer merges (world.MERGEABLE)."""

    kind: str
    pos: np.ndarray
    size: np.ndarray
    rgba: np.ndarray
    quat: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))


@dataclass
class WorldObject:
    id: int
    cls: str
    position: np.ndarray  # base point on the ground, ENU
    radius: float  # horizontal extent (for culling and obstacle distance)
    prims: list[Prim]
    collide: bool = False
    name: str = ""


@dataclass
class Look:
    """Appearance parameters: ground surface, sun, ambient light, sky and fog."""

    surface: str
    sun_dir: np.ndarray
    sun_rgb: np.ndarray
    ambient_rgb: np.ndarray
    sky_top: np.ndarray
    sky_horizon: np.ndarray
    fog_rgb: np.ndarray
    fog_start_m: float
    fog_end_m: float
    fog: bool
    dirt_rgb: np.ndarray
    litter_rgb: np.ndarray
    green_rgb: np.ndarray
    bark_rgb: np.ndarray
    sunfleck: float  # strength of dappled-light patches baked into the ground


@dataclass
class World:
    seed: int
    config: WorldConfig
    trail: Trail
    terrain: Terrain
    objects: list[WorldObject]
    look: Look

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min xy, max xy) of the area that holds the trail and its forest band."""
        p = self.trail.points[:, :2]
        pad = self.config.band_m + 10.0
        return p.min(axis=0) - pad, p.max(axis=0) + pad

    def objects_of(self, *classes: str) -> list[WorldObject]:
        return [o for o in self.objects if o.cls in classes]

    def obstacle_axes(self, classes=OBSTACLE_CLASSES) -> tuple[list[WorldObject], np.ndarray, np.ndarray]:
        """(objects, N x 3 point on each one's axis, N x 2 horizontal drift of the axis per metre of height) for
        obstacle-distance ground truth at any height; see ``trunk_axis``."""
        objs = [o for o in self.objects if o.cls in classes]
        pts, drift = np.zeros((len(objs), 3)), np.zeros((len(objs), 2))
        for i, o in enumerate(objs):
            pts[i], drift[i] = trunk_axis(o)
        return objs, pts, drift


def shift_object(world: "World", obj: WorldObject, xy) -> np.ndarray:
    """Move ``obj`` (its base point and every primitive) to the ground point at ``xy``; returns the 3-D shift.
    Only the world's description moves: what was built from it (a physics model, a renderer's scenes) is moved by
    its owner (``QuadrotorSim.move_object``)."""
    x, y = float(xy[0]), float(xy[1])
    delta = np.array([x - obj.position[0], y - obj.position[1],
                      world.terrain.height_at(x, y) - world.terrain.height_at(*obj.position[:2])])
    obj.position = obj.position + delta
    for prim in obj.prims:
        prim.pos = prim.pos + delta
    return delta


def trunk_axis(obj: WorldObject) -> tuple[np.ndarray, np.ndarray]:
    """(a point on the object's axis, the axis' horizontal drift per metre of height). A tree's axis is its
    trunk's (``prims[0]``, the one geom of it that collides): trunks lean from their foot, a few centimetres per
    metre of height. Everything else stands upright on its base point."""
    trunk = obj.prims[0] if obj.cls == "tree" and obj.prims and obj.prims[0].kind == "cylinder" else None
    if trunk is not None:
        axis = quat_rotate(trunk.quat, _UP)
        if axis[2] > 0.1:
            return np.asarray(trunk.pos, dtype=np.float64), axis[:2] / axis[2]
    return np.asarray(obj.position, dtype=np.float64), np.zeros(2)


def _jitter(rng, rgb, amount=0.08):
    """Colour variation, mostly in brightness with a little hue shift (independent per-channel noise would
    turn browns purple or orange); keeps an alpha channel if there is one."""
    k = 1.0 + rng.uniform(-amount, amount)
    h = rng.uniform(-amount, amount, 3)
    out = [min(max(float(rgb[i]) * k * (1.0 + 0.3 * float(h[i])), 0.0), 1.0) for i in range(3)]
    return np.array(out + [float(v) for v in rgb[3:]])


def _make_look(rng: np.random.Generator, cfg: WorldConfig) -> Look:
    r = rng if cfg.randomize_look else np.random.default_rng(0)
    surface = cfg.surface if cfg.surface != "random" else str(r.choice(SURFACES, p=[0.45, 0.15, 0.08, 0.12, 0.2]))
    elev = math.radians(r.uniform(25, 70))
    az = r.uniform(0, 2 * math.pi)
    sun_dir = -np.array([math.cos(elev) * math.cos(az), math.cos(elev) * math.sin(az), math.sin(elev)])
    overcast = r.uniform(0, 1)  # 0 = sunny, 1 = overcast (the real photos are mostly overcast)
    sun = (0.55 + 0.35 * (1 - overcast)) * _jitter(r, [1.0, 0.96, 0.88], 0.05)
    ambient = (0.34 + 0.2 * overcast) * _jitter(r, [0.92, 0.97, 1.0], 0.05)
    # Seen from under the canopy the sky is mostly a bright, nearly white overcast.
    sky_top = _jitter(r, [0.62, 0.74, 0.90] if overcast < 0.35 else [0.88, 0.90, 0.92], 0.06)
    fog_rgb = np.clip(0.7 * (sky_top * 0.5 + 0.5 * np.array([0.95, 0.96, 0.97])) + 0.3 * _jitter(r, [0.62, 0.68, 0.62], 0.1), 0, 1)
    sky_hor = fog_rgb  # the fogged ground meets the sky without a visible horizon line
    # Trail dirt is lighter and redder than the dark, mossy litter beside it (as in the real photos).
    dirt = _jitter(r, [0.40, 0.30, 0.27], 0.15)
    litter = _jitter(r, [0.25, 0.20, 0.14], 0.2)
    green = _jitter(r, [0.17, 0.30, 0.10], 0.25)
    bark = _jitter(r, [0.27, 0.23, 0.20], 0.2)
    fog_end = r.uniform(35.0, 70.0)
    if cfg.hill_amplitude_m > 0:  # on hills the terrain beyond the forest band would show: thicker haze
        fog_end = min(fog_end, cfg.band_m + 25.0)
    return Look(surface, sun_dir, sun, ambient, sky_top, sky_hor, fog_rgb,
                fog_start_m=r.uniform(4.0, 12.0), fog_end_m=fog_end, fog=cfg.fog,
                dirt_rgb=dirt, litter_rgb=litter, green_rgb=green, bark_rgb=bark,
                sunfleck=float(r.uniform(0.0, 0.35) * (1 - overcast)))


def _build_trail(rng, cfg: WorldConfig) -> tuple[Trail, Terrain]:
    kappa = curvature_profile(cfg.trail_kind, cfg.length_m, rng, cfg.turns)
    xy = centreline_xy(kappa, start_yaw=rng.uniform(-math.pi, math.pi))
    widths = widths_profile(cfg.length_m, cfg.width_min_m, cfg.width_max_m, rng)
    terrain = Terrain(rng, cfg.hill_amplitude_m)
    if cfg.hill_amplitude_m > 0:  # on flat ground the tread keeps its small bumps
        terrain.bench(xy, widths)
    z = terrain.height(xy[:, 0], xy[:, 1])
    return Trail(np.column_stack([xy, z]), widths[:len(xy)]), terrain


def _quat_z(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _quat_axis(axis, angle) -> np.ndarray:
    ax, ay, az = (float(v) for v in axis)
    n = math.sqrt(ax * ax + ay * ay + az * az) + 1e-12
    sa = math.sin(angle / 2) / n
    return np.array([math.cos(angle / 2), sa * ax, sa * ay, sa * az])


def _quat_mul(a, b) -> np.ndarray:
    w1, x1, y1, z1 = (float(v) for v in a)
    w2, x2, y2, z2 = (float(v) for v in b)
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _scatter(rng, trail: Trail, cfg: WorldConfig, density: float, dmin_extra: float, dmax: float,
             near_bias: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random xy points whose distance to the trail edge lies in [dmin_extra, dmax]; returns (xy, dist, s).

    ``near_bias`` > 0 thins points with distance (undergrowth is lush at the trail edge)."""
    area_band = trail.length * 2 * dmax
    n = int(rng.poisson(max(density * area_band * 1.0, 0.0)))
    # Sample along the trail (not in the bounding box: a winding 1 km trail has a huge box).
    s = rng.uniform(0, trail.length, n * 2)
    side = rng.choice([-1.0, 1.0], n * 2)
    off = rng.uniform(0, dmax + 2.5, n * 2)
    idx = np.clip((s / SAMPLE_M).astype(int), 0, len(trail.points) - 1)
    yaw = trail.yaw[idx]
    normal = np.stack([-np.sin(yaw), np.cos(yaw)], axis=1)
    xy = trail.points[idx, :2] + normal * (side * off)[:, None] + rng.normal(0, 0.4, (n * 2, 2))
    d, s_near = trail.distance_field(xy)
    half = np.interp(s_near, trail.s, trail.widths) / 2
    edge = d - half
    keep = (edge >= dmin_extra) & (d <= dmax)
    if near_bias > 0:
        keep &= rng.random(len(d)) < np.exp(-np.maximum(edge, 0) * near_bias)
    xy, d, s_near = xy[keep], d[keep], s_near[keep]
    return xy[:n], d[:n], s_near[:n]


class _Builder:
    def __init__(self, rng, world_look: Look, terrain: Terrain):
        self.rng, self.look, self.terrain = rng, world_look, terrain
        self.objects: list[WorldObject] = []

    def add(self, cls, pos, radius, prims, collide=False, name=""):
        self.objects.append(WorldObject(len(self.objects) + 1, cls, np.asarray(pos, float), float(radius), prims,
                                        collide, name or f"{cls}{len(self.objects) + 1}"))

    def ground(self, x, y):
        return self.terrain.height_at(x, y)

    def green(self, amount=0.2):
        g = self.look.green_rgb * self.rng.uniform(0.55, 1.2) + self.rng.uniform(-0.03, 0.03, 3)
        g = 0.8 * g + 0.2 * g.mean()  # a little desaturated: real foliage is olive more than emerald
        return np.clip(np.append(_jitter(self.rng, g, amount), 1.0), 0, 1)

    def tree(self, x, y):
        r = self.rng
        z = self.ground(x, y) - 0.1
        species = r.choice(["conifer", "conifer", "broadleaf", "snag", "sapling", "alder"], p=[.3, .2, .15, .08, .15, .12])
        grey = float(np.mean(self.look.bark_rgb))
        bark = np.append(_jitter(r, (0.6 * self.look.bark_rgb + 0.4 * grey) * r.uniform(0.55, 1.35), 0.08), 1.0)
        prims = []
        if species == "sapling":
            rad, h = r.uniform(0.03, 0.07), r.uniform(2.5, 6.0)
        elif species == "alder":  # pale, thin, tall, leaning slightly
            rad, h = r.uniform(0.08, 0.18), r.uniform(10.0, 20.0)
            bark = np.append(np.clip(np.array([0.55, 0.55, 0.50]) * r.uniform(0.7, 1.15) + r.uniform(-.05, .05, 3), 0, 1), 1)
        else:
            rad, h = r.uniform(0.1, 0.45) * (1.0 if r.random() < 0.7 else 0.5), r.uniform(14.0, 32.0)
        if species in ("conifer", "snag") and r.random() < 0.5:
            bark[:3] = bark[:3] * np.array([1.0, 0.9, 0.82])  # browner fir bark
        if r.random() < 0.3:
            bark[:3] = 0.8 * bark[:3] + 0.2 * self.look.green_rgb  # moss on the trunk
        lean = _quat_mul(_quat_z(r.uniform(0, 2 * np.pi)), _quat_axis([1, 0, 0], r.normal(0, 0.03)))
        # the trunk leans from its foot (a cylinder is placed by its middle): pivoting at the middle put the foot
        # and the flight-height part of a tall trunk up to ~1 m from the tree's place, sometimes inside the trail
        foot_to_middle = quat_rotate(lean, _UP) * h / 2
        prims.append(Prim("cylinder", np.array([x, y, z]) + foot_to_middle, np.array([rad, h / 2, 0]), bark, lean))
        if species == "conifer":
            base = r.uniform(4.0, 10.0)
            n = r.integers(3, 6)
            crown_r = r.uniform(1.5, 3.2)
            for k in range(n):
                frac = k / n
                zc = z + base + frac * (h - base)
                cr = crown_r * (1 - 0.75 * frac)
                ch = (h - base) / n * 1.6
                g = self.green(0.15) * np.array([0.7, 0.85, 0.8, 1.0])
                prims.append(Prim("cone", np.array([x, y, zc + ch / 2]), np.array([cr, ch / 2, 0]), g))
        elif species == "sapling":  # vine-maple-like: sprays of leaves on a thin stem, no solid crown
            g = self.green(0.25)
            for _ in range(r.integers(3, 6)):
                zc = z + r.uniform(0.5, 0.95) * h
                cx, cy = x + r.normal(0, 0.3), y + r.normal(0, 0.3)
                for _ in range(r.integers(6, 11)):
                    yaw, tilt = r.uniform(0, 2 * np.pi), r.uniform(-0.5, 0.5)
                    q = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], tilt))
                    c = np.array([cx + r.normal(0, 0.25), cy + r.normal(0, 0.25), zc + r.normal(0, 0.12)])
                    sz = r.uniform(0.07, 0.13)
                    prims.append(Prim("frond", c, np.array([sz, sz * 0.8, 0.01]), _jitter(r, g, 0.15), q))
        elif species in ("broadleaf", "alder"):
            n = r.integers(2, 5)
            top = h
            for _ in range(n):
                cr = r.uniform(0.6, 2.2) * (0.5 if species == "sapling" else 1.0)
                zc = top - r.uniform(0.5, 0.35 * h)
                dx, dy = r.normal(0, 0.6 * cr, 2)
                prims.append(Prim("ellipsoid", np.array([x + dx, y + dy, max(zc, z + 1.2 + cr * 0.6)]),
                                  np.array([cr, cr * r.uniform(0.7, 1.1), cr * r.uniform(0.5, 0.8)]),
                                  self.green(0.25)))
            if species != "sapling" and r.random() < 0.6:  # a few low dead branches: the thin sticks of the photos
                for _ in range(r.integers(1, 4)):
                    L = r.uniform(0.5, 1.8)
                    yaw = r.uniform(0, 2 * np.pi)
                    zb = z + r.uniform(1.5, 4.0)
                    q = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], math.radians(r.uniform(50, 80))))
                    c = np.array([x + math.cos(yaw) * L / 2, y + math.sin(yaw) * L / 2, zb])
                    prims.append(Prim("cylinder", c, np.array([0.015, L / 2, 0]), bark, q))
        # Tree objects: the trunk collides; crowns are high and soft.
        self.add("tree", [x, y, z + 0.1], rad, prims, collide=True, name=f"{species}{len(self.objects) + 1}")

    def undergrowth(self, x, y, edge):
        """A clump of undergrowth whose centre is ``edge`` metres outside the trail edge."""
        r = self.rng
        z = self.ground(x, y)
        kind = r.choice(["fern", "bush", "grass", "salal", "stems"], p=[0.46, 0.12, 0.12, 0.22, 0.08])
        if kind in ("bush", "salal") and edge < 0.5:
            kind = "fern" if r.random() < 0.7 else "grass"  # the trail stays clear: only low plants at its edge
        prims = []
        if kind == "fern":  # fronds: flat thin ellipsoids radiating and arching out from a centre
            n = r.integers(7, 13)
            L = r.uniform(0.3, 0.6 + min(max(edge, 0.0), 2.0) * 0.2)  # smaller at the trail edge
            g = self.green(0.2)
            for k in range(n):
                yaw = 2 * np.pi * k / n + r.normal(0, 0.3)
                tilt = math.radians(r.uniform(20, 55))
                q = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], -tilt))
                c = np.array([x + math.cos(yaw) * L * 0.45, y + math.sin(yaw) * L * 0.45, z + L * 0.45 * math.sin(tilt) + 0.05])
                prims.append(Prim("frond", c, np.array([L / 2, L * 0.14, 0.01]), _jitter(r, g, 0.1), q))
            rad = L
        elif kind == "salal":  # low leafy shrub: a dark core with leaves sticking out
            rad = r.uniform(0.3, 0.7)
            g = self.green(0.2)
            prims.append(Prim("ellipsoid", np.array([x, y, z + rad * 0.2]), np.array([rad * 0.4, rad * 0.35, rad * 0.22]),
                              np.append(g[:3] * 0.7, 1)))
            for _ in range(r.integers(6, 11)):
                yaw, tilt = r.uniform(0, 2 * np.pi), r.uniform(-0.6, 0.9)
                q = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], -tilt))
                dx, dy = r.normal(0, rad * 0.45, 2)
                sz = r.uniform(0.06, 0.12)
                prims.append(Prim("frond", np.array([x + dx, y + dy, z + r.uniform(0.1, 0.75 * rad + 0.2)]),
                                  np.array([sz, sz * 0.55, 0.01]), _jitter(r, g, 0.2), q))
        elif kind == "bush":  # taller shrub (huckleberry, vine maple): a few leafy blobs and leaf sprays
            n = r.integers(1, 3)
            rad = r.uniform(0.4, 1.0)
            g = self.green(0.3)
            for _ in range(n):
                dx, dy = r.normal(0, rad * 0.4, 2)
                sz = rad * r.uniform(0.25, 0.45)
                zc = z + sz * 0.6 + r.uniform(0, 0.6)
                prims.append(Prim("ellipsoid", np.array([x + dx, y + dy, zc]),
                                  np.array([sz, sz * r.uniform(0.7, 1.0), sz * r.uniform(0.5, 0.9)]), _jitter(r, g, 0.15)))
                for _ in range(12):
                    yaw = r.uniform(0, 2 * np.pi)
                    q = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], r.uniform(-0.8, 0.8)))
                    reach = sz * r.uniform(0.8, 1.6)
                    c = np.array([x + dx + math.cos(yaw) * reach, y + dy + math.sin(yaw) * reach, zc + r.uniform(-0.6, 0.6) * sz])
                    prims.append(Prim("frond", c, np.array([0.12, 0.07, 0.01]) * r.uniform(0.8, 1.5), _jitter(r, g, 0.2), q))
            prims.append(Prim("cylinder", np.array([x, y, z + 0.3]), np.array([0.015, 0.3, 0]), np.array([0.25, 0.2, 0.15, 1.0])))
        elif kind == "stems":  # thin bare stems and twigs standing out of the undergrowth (as in the photos)
            rad = 0.3
            col = np.append(_jitter(r, self.look.bark_rgb * r.uniform(0.6, 1.1), 0.1), 1)
            for _ in range(r.integers(1, 4)):
                hgt = r.uniform(0.8, 2.6)
                q = _quat_mul(_quat_z(r.uniform(0, 2 * np.pi)), _quat_axis([1, 0, 0], r.normal(0, 0.15)))
                prims.append(Prim("cylinder", np.array([x + r.normal(0, .15), y + r.normal(0, .15), z + hgt / 2]),
                                  np.array([r.uniform(0.006, 0.015), hgt / 2, 0]), col, q))
            for _ in range(r.integers(0, 4)):  # a few leaves near the top
                c = prims[0].pos + np.array([r.normal(0, 0.15), r.normal(0, 0.15), r.uniform(0, prims[0].size[1])])
                q = _quat_mul(_quat_z(r.uniform(0, 2 * np.pi)), _quat_axis([0, 1, 0], r.uniform(-0.5, 0.5)))
                prims.append(Prim("frond", c, np.array([0.08, 0.05, 0.01]), self.green(0.2), q))
        else:  # grass tuft: thin upright blades
            n = r.integers(4, 8)
            rad = 0.2
            g = self.green(0.2) * np.array([1.1, 1.05, 0.8, 1.0])
            for _ in range(n):
                q = _quat_mul(_quat_z(r.uniform(0, 2 * np.pi)), _quat_axis([1, 0, 0], r.normal(0, 0.35)))
                hgt = r.uniform(0.15, 0.45)
                prims.append(Prim("blade", np.array([x + r.normal(0, .08), y + r.normal(0, .08), z + hgt / 2]),
                                  np.array([0.015, 0.004, hgt / 2]), np.clip(g, 0, 1), q))
        self.add("undergrowth", [x, y, z], rad, prims)

    def rock(self, x, y, size=None):
        r = self.rng
        s = size or r.uniform(0.08, 0.6)
        z = self.ground(x, y)
        grey = np.append(np.clip(np.array([0.45, 0.44, 0.40]) * r.uniform(0.6, 1.2) + r.uniform(-.04, .04, 3), 0, 1), 1)
        mossy = r.random() < 0.5
        col = grey if not mossy else np.clip(0.5 * grey + 0.5 * self.green(0.1), 0, 1)
        q = _quat_mul(_quat_z(r.uniform(0, 2 * np.pi)), _quat_axis([1, 0, 0], r.normal(0, 0.2)))
        prims = [Prim("ellipsoid", np.array([x, y, z + s * 0.15]), np.array([s, s * r.uniform(0.6, 1), s * r.uniform(0.35, 0.7)]), col, q)]
        self.add("rock", [x, y, z], s, prims, collide=s > 0.25)

    def fallen_branch(self, x, y, max_len=4.0):
        r = self.rng
        z = self.ground(x, y)
        L = r.uniform(0.3, max_len) if max_len < 1 else r.uniform(0.6, max_len)
        rad = r.uniform(0.02, 0.12) * (L / 2.5) ** 0.5
        yaw = r.uniform(0, 2 * np.pi)
        q = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], math.pi / 2 + r.normal(0, 0.05)))
        col = np.append(_jitter(r, self.look.bark_rgb * r.uniform(0.7, 1.3), 0.1), 1)
        prims = [Prim("cylinder", np.array([x, y, z + rad * 0.8]), np.array([rad, L / 2, 0]), col, q)]
        self.add("branch", [x, y, z], L / 2, prims)

    def low_branch(self, trail: Trail, s):
        """An obstacle across the trail: a branch at 1-2 m spanning the trail, from a trunk at one side."""
        r = self.rng
        p, yaw = trail.pose_at(s)
        w = trail.width_at(s)
        h = r.uniform(1.0, 2.0)
        L = w + r.uniform(1.5, 3.0)
        col = np.append(_jitter(r, self.look.bark_rgb, 0.1), 1)
        q = _quat_mul(_quat_z(yaw + math.pi / 2 + r.normal(0, 0.2)), _quat_axis([0, 1, 0], math.pi / 2 + r.normal(0, 0.1)))
        prims = [Prim("capsule", np.array([p[0], p[1], p[2] + h]), np.array([r.uniform(0.04, 0.09), L / 2, 0]), col, q)]
        leaves = self.green(0.2)
        for _ in range(r.integers(2, 5)):
            off = r.uniform(-L / 2, L / 2)
            c = np.array([p[0] - math.sin(yaw) * off, p[1] + math.cos(yaw) * off, p[2] + h + r.uniform(-0.1, 0.2)])
            prims.append(Prim("ellipsoid", c, np.array([0.25, 0.25, 0.12]) * r.uniform(0.7, 1.5), leaves))
        self.add("obstacle", [p[0], p[1], p[2] + h], w / 2 + 0.3, prims, collide=True, name=f"low_branch{len(self.objects) + 1}")

    def trunk(self, x, y, yaw):
        """A fallen trunk lying along ``yaw`` at body height (its axis 1.2-1.8 m up; placed ``across``, it spans the
        trail), held by a stump at one end: an obstacle the drone cannot fly under or over at its flight height."""
        r = self.rng
        z = self.ground(x, y)
        h, half, rad = r.uniform(1.2, 1.8), r.uniform(2.5, 3.5), r.uniform(0.12, 0.22)
        col = np.append(_jitter(r, self.look.bark_rgb, 0.1), 1)
        across = yaw + r.normal(0, 0.15)
        q = _quat_mul(_quat_z(across), _quat_axis([0, 1, 0], math.pi / 2))
        prims = [Prim("capsule", np.array([x, y, z + h]), np.array([rad, half, 0]), col, q)]
        end = np.array([x, y]) + r.choice([-1.0, 1.0]) * (half - 0.4) * np.array([math.cos(across), math.sin(across)])
        ze = self.ground(*end)
        prims.append(Prim("cylinder", np.array([*end, ze + (z + h - ze) / 2]), np.array([rad * 1.4, (z + h - ze) / 2, 0]),
                          col))
        self.add("obstacle", [x, y, z + h], rad + 0.3, prims, collide=True, name=f"trunk{len(self.objects) + 1}")

    def crate(self, x, y, yaw):
        """Three crates stacked on the trail (2.1-3 m tall), each a shade apart: a box the drone cannot pass."""
        r = self.rng
        z = self.ground(x, y)
        half = r.uniform(0.35, 0.5)
        base = r.uniform(0.25, 0.6, 3)
        prims = [Prim("box", np.array([x, y, z + half * (2 * k + 1)]), np.array([half, half, half]),
                      np.append(np.clip(base * r.uniform(0.6, 1.3), 0, 1), 1), _quat_z(yaw + r.normal(0, 0.25)))
                 for k in range(3)]
        self.add("obstacle", [x, y, z], half * 1.4, prims, collide=True, name=f"crate{len(self.objects) + 1}")

    def branch(self, x, y, yaw):
        """A leafy branch along ``yaw`` at 1.3-1.7 m, 5-6 m long (placed ``across``: a low branch over the trail)."""
        r = self.rng
        z = self.ground(x, y) + r.uniform(1.3, 1.7)
        half = r.uniform(2.5, 3.0)
        across = yaw + r.normal(0, 0.2)
        q = _quat_mul(_quat_z(across), _quat_axis([0, 1, 0], math.pi / 2))
        prims = [Prim("capsule", np.array([x, y, z]), np.array([r.uniform(0.05, 0.09), half, 0]),
                      np.append(_jitter(r, self.look.bark_rgb, 0.1), 1), q)]
        for off in np.linspace(-half * 0.8, half * 0.8, 5):
            c = np.array([x + math.cos(across) * off, y + math.sin(across) * off, z + r.uniform(-0.1, 0.15)])
            prims.append(Prim("ellipsoid", c, np.array([0.3, 0.3, 0.15]) * r.uniform(0.7, 1.3), self.green(0.2)))
        self.add("obstacle", [x, y, z], 0.4, prims, collide=True, name=f"branch{len(self.objects) + 1}")

    def person(self, x, y, yaw, pose: str | None = None):
        """A person: standing in mid-stride or crouching (knees bent, torso leaning forward); ``pose`` None draws
        one (a fifth crouch), as the people scattered along a trail do."""
        r = self.rng
        z = self.ground(x, y)
        hgt = r.uniform(1.55, 1.9)
        shirt = np.append(r.uniform(0.05, 0.9, 3), 1)
        pants = np.append(r.uniform(0.05, 0.4, 3), 1)
        skin = np.append(np.array([0.85, 0.65, 0.5]) * r.uniform(0.45, 1.1), 1)
        if pose is None:
            pose = "crouching" if r.random() < 0.2 else "standing"
        if pose not in PERSON_POSES:
            raise BadInputError(f"person pose must be one of {', '.join(PERSON_POSES)}, got {pose!r}")
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        side = np.array([-fwd[1], fwd[0]])
        stride = r.uniform(-0.25, 0.25)
        prims = []
        if pose == "standing":
            leg = 0.47 * hgt
            for sgn in (-1, 1):  # legs, slightly apart, in mid-stride
                base = np.array([x, y]) + side * 0.1 * sgn
                tilt = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], sgn * stride))
                prims.append(Prim("capsule", np.array([*base, z + leg / 2 + 0.03]), np.array([0.07, leg / 2 - 0.05, 0]),
                                  pants, tilt))
            torso_z, lean = z + leg + 0.15 * hgt, 0.0
        else:
            shin, thigh = 0.25 * hgt, 0.23 * hgt
            along = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], math.pi / 2 - 0.35))  # thighs rise to the hips
            for sgn in (-1, 1):  # shins upright under the knees, thighs back to the hips
                knee = np.array([x, y]) + side * 0.12 * sgn + fwd * 0.18
                prims.append(Prim("capsule", np.array([*knee, z + shin / 2]), np.array([0.07, shin / 2 - 0.04, 0]), pants))
                mid = knee - fwd * thigh / 2 * math.cos(0.35)
                prims.append(Prim("capsule", np.array([*mid, z + shin + thigh / 2 * math.sin(0.35)]),
                                  np.array([0.075, thigh / 2 - 0.04, 0]), pants, along))
            lean = r.uniform(0.25, 0.5)  # the torso leans forward over the knees
            torso_z = z + shin + thigh * math.sin(0.35) + 0.12 * hgt
        cx, cy = np.array([x, y]) + fwd * math.sin(lean) * 0.12 * hgt
        torso_q = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], lean))
        prims.append(Prim("capsule", np.array([cx, cy, torso_z]), np.array([0.16, 0.12 * hgt, 0]), shirt, torso_q))
        for sgn in (-1, 1):  # arms
            base = np.array([cx, cy]) + side * 0.22 * sgn
            tilt = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], -sgn * stride + lean))
            prims.append(Prim("capsule", np.array([*base, torso_z - 0.02]), np.array([0.05, 0.25, 0]), shirt, tilt))
        head_xy = np.array([x, y]) + fwd * math.sin(lean) * 0.3 * hgt
        head_z = torso_z + 0.12 * hgt * math.cos(lean) + 0.2
        prims.append(Prim("sphere", np.array([*head_xy, head_z]), np.array([0.11, 0, 0]), skin))
        if r.random() < 0.5:  # backpack
            c = np.array([cx, cy]) - fwd * 0.2
            prims.append(Prim("box", np.array([*c, torso_z + 0.05]), np.array([0.08, 0.16, 0.22]),
                              np.append(r.uniform(0.1, 0.7, 3), 1), torso_q))
        self.add("person", [x, y, z], 0.35, prims, collide=True, name=f"{pose}{len(self.objects) + 1}")

    def animal(self, x, y, yaw):
        """A deer- or dog-like quadruped: body capsule, four legs, neck and head."""
        r = self.rng
        z = self.ground(x, y)
        big = r.random() < 0.5
        L, leg = (1.3, 0.8) if big else (0.7, 0.4)
        L, leg = L * r.uniform(0.85, 1.15), leg * r.uniform(0.85, 1.15)
        col = np.append(np.array([0.5, 0.36, 0.22]) * r.uniform(0.5, 1.3), 1)
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        side = np.array([-fwd[1], fwd[0]])
        body_q = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], math.pi / 2))
        prims = [Prim("capsule", np.array([x, y, z + leg + 0.1]), np.array([0.18 * L, 0.3 * L, 0]), col, body_q)]
        for a in (-1, 1):
            for b in (-1, 1):
                c = np.array([x, y]) + fwd * a * 0.35 * L + side * b * 0.1 * L
                prims.append(Prim("capsule", np.array([*c, z + leg / 2]), np.array([0.04 * L, leg / 2, 0]), col))
        head = np.array([x, y]) + fwd * 0.62 * L
        neck_q = _quat_mul(_quat_z(yaw), _quat_axis([0, 1, 0], math.radians(35)))
        prims.append(Prim("capsule", np.array([*(np.array([x, y]) + fwd * 0.5 * L), z + leg + 0.25 * L]),
                          np.array([0.07 * L, 0.16 * L, 0]), col, neck_q))
        prims.append(Prim("ellipsoid", np.array([*head, z + leg + 0.42 * L]), np.array([0.16, 0.08, 0.08]) * L * 1.2, col, _quat_z(yaw)))
        self.add("animal", [x, y, z], 0.5 * L, prims, collide=True, name=("deer" if big else "dog") + str(len(self.objects) + 1))

    def vehicle(self, x, y, yaw):
        """A quad bike / small utility vehicle: body box, cabin, four wheels."""
        r = self.rng
        z = self.ground(x, y)
        col = np.append(r.uniform(0.1, 0.9, 3), 1)
        dark = np.array([0.08, 0.08, 0.08, 1])
        Lh, Wh = r.uniform(1.0, 1.8), r.uniform(0.55, 0.8)
        q = _quat_z(yaw)
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        side = np.array([-fwd[1], fwd[0]])
        prims = [Prim("box", np.array([x, y, z + 0.65]), np.array([Lh, Wh, 0.3]), col, q),
                 Prim("box", np.array([*(np.array([x, y]) - fwd * 0.2 * Lh), z + 1.2]), np.array([0.5 * Lh, Wh * 0.9, 0.3]),
                      np.append(col[:3] * 0.7, 1), q)]
        wq = _quat_mul(q, _quat_axis([1, 0, 0], math.pi / 2))
        for a in (-1, 1):
            for b in (-1, 1):
                c = np.array([x, y]) + fwd * a * 0.7 * Lh + side * b * Wh
                prims.append(Prim("cylinder", np.array([*c, z + 0.35]), np.array([0.35, 0.12, 0]), dark, wq))
        self.add("vehicle", [x, y, z], Lh + 0.3, prims, collide=True)


def check_seed(seed, name: str = "seed") -> int:
    """A world seed as an int; anything but a non-negative integer is a one-line error naming ``name``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise BadInputError(f"{name} must be a non-negative integer, got {seed!r}")
    return int(seed)


def _world_streams(seed: int) -> list[np.random.Generator]:
    """The world's independent random streams: trail, look, objects."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(check_seed(seed)).spawn(3)]


def generate_world(seed: int, config: WorldConfig | None = None) -> World:
    """A forest trail world, the same for the same (seed, config)."""
    cfg = (config or WorldConfig()).validate()
    s_trail, s_look, s_obj = _world_streams(seed)
    trail, terrain = _build_trail(s_trail, cfg)
    look = _make_look(s_look, cfg)
    b = _Builder(s_obj, look, terrain)
    r = s_obj
    band = cfg.band_m
    # Trees reach a little beyond the band, over the edge of the ground tiles, so no bare ground shows there.
    for (x, y), d, s in zip(*_scatter(r, trail, cfg, cfg.tree_density, 0.4, band + 8.0)):
        b.tree(x, y)
    # Dense undergrowth hugging the trail edge, thinning into the forest.
    for (x, y), d, s in zip(*_scatter(r, trail, cfg, cfg.undergrowth_density, -0.15, min(band, 12.0), near_bias=0.3)):
        b.undergrowth(x, y, d)
    for (x, y), d, s in zip(*_scatter(r, trail, cfg, cfg.rock_density, -0.4, band)):
        b.rock(x, y)
    for (x, y), d, s in zip(*_scatter(r, trail, cfg, cfg.branch_density, 0.3, band)):
        b.fallen_branch(x, y)
    for (x, y), d, s in zip(*_scatter(r, trail, cfg, cfg.branch_density * 0.5, -2.0, 1.5)):
        b.fallen_branch(x, y, max_len=0.5)  # twigs on and beside the path
    lo_s = min(8.0, trail.length * 0.3)
    for _ in range(cfg.low_branches):
        b.low_branch(trail, r.uniform(lo_s, trail.length - 2))
    for cls_name, count in (("person", cfg.people), ("animal", cfg.animals), ("vehicle", cfg.vehicles)):
        for _ in range(count):
            s = r.uniform(lo_s, trail.length - 2)
            p, yaw = trail.pose_at(s)
            w = trail.width_at(s)
            on_trail = r.random() < (0.6 if cls_name != "vehicle" else 0.3)
            off = r.uniform(-w / 3, w / 3) if on_trail else r.choice([-1, 1]) * r.uniform(w / 2 + 0.8, w / 2 + 4.0)
            x, y = p[0] - math.sin(yaw) * off, p[1] + math.cos(yaw) * off
            # on the trail people and vehicles face along it; an animal as often stands across it as along it
            along = on_trail and (cls_name != "animal" or r.random() < 0.5)
            heading = yaw + (r.choice([0.0, math.pi]) if along else r.uniform(-math.pi, math.pi)) + r.normal(0, 0.3)
            getattr(b, cls_name)(x, y, heading)
    for cls_name, s, off, facing in cfg.placed:
        p, yaw = trail.pose_at(float(s))
        x, y = p[0] - math.sin(yaw) * off, p[1] + math.cos(yaw) * off
        if cls_name in ("person", "crouching"):  # a placed person takes the pose asked for
            b.person(x, y, yaw + FACING[facing], pose="standing" if cls_name == "person" else "crouching")
        else:
            getattr(b, cls_name)(x, y, yaw + FACING[facing])
    return World(int(seed), cfg, trail, terrain, b.objects, look)


def generate_look(seed: int, config: WorldConfig | None = None) -> Look:
    """The look (surface, light, sky, fog) of ``generate_world(seed, config)`` alone, from its own stream."""
    return _make_look(_world_streams(seed)[1], (config or WorldConfig()).validate())


def generate_trail(seed: int, config: WorldConfig | None = None) -> Trail:
    """The trail of ``generate_world(seed, config)`` alone (the same random stream), without the forest: cheap
    enough to recover a dataset trail's centre line from its world seed."""
    return _build_trail(_world_streams(seed)[0], (config or WorldConfig()).validate())[0]
