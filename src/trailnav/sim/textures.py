"""Procedural textures (numpy): seamless world-space value noise and the forest-floor / trail ground tiles.

Ground tiles are textured in world coordinates, so neighbouring tiles join without seams: every noise octave
is a lattice whose values come from a hash of the integer world lattice coordinates.
"""

from __future__ import annotations

import numpy as np

from .trail import Trail
from .world import Look

_M = np.uint64(0xFFFFFFFF)


def _hash01(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) for integer lattice coordinates."""
    h = (ix.astype(np.int64) * 374761393 + iy.astype(np.int64) * 668265263 + seed * 2147483647) & 0xFFFFFFFF
    h = h.astype(np.uint64)
    h = ((h ^ (h >> np.uint64(13))) * np.uint64(1274126177)) & _M
    h = (h ^ (h >> np.uint64(16))) & _M
    return (h.astype(np.float64) / 4294967296.0).astype(np.float32)


def value_noise(xs: np.ndarray, ys: np.ndarray, cell_m: float, seed: int, period: int = 0) -> np.ndarray:
    """Smooth noise in [0, 1] on the evenly spaced grid xs (columns) x ys (rows), lattice spacing cell_m.

    The lattice values are hashed from world lattice coordinates, then resampled onto the pixel grid with
    one cubic affine warp (fast, and exact alignment, so tiles are seamless)."""
    import cv2

    pad = 2
    gx0, gx1 = xs.min() / cell_m, xs.max() / cell_m
    gy0, gy1 = ys.min() / cell_m, ys.max() / cell_m
    bx, by = int(np.floor(gx0)) - pad, int(np.floor(gy0)) - pad
    nx, ny = int(np.floor(gx1)) - bx + pad + 2, int(np.floor(gy1)) - by + pad + 2
    LX, LY = np.meshgrid(np.arange(nx) + bx, np.arange(ny) + by)
    if period:  # periodic lattice: the noise repeats every ``period`` cells (detail layers shared by tiles)
        LX, LY = LX % period, LY % period
    lat = _hash01(LX, LY, seed)
    dx = (xs[-1] - xs[0]) / max(len(xs) - 1, 1) / cell_m
    dy = (ys[-1] - ys[0]) / max(len(ys) - 1, 1) / cell_m
    M = np.array([[dx, 0.0, xs[0] / cell_m - bx], [0.0, dy, ys[0] / cell_m - by]], np.float64)
    out = cv2.warpAffine(lat, M, (len(xs), len(ys)), flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_REPLICATE)
    return np.clip(out, 0.0, 1.0)


def fbm(xs, ys, cell_m: float, seed: int, octaves: int = 4, gain: float = 0.5, period_m: float = 0.0) -> np.ndarray:
    """Fractal noise, roughly zero-mean in [-1, 1] (periodic over period_m if given; cells must divide it)."""
    total = np.zeros((len(ys), len(xs)), np.float32)
    amp, norm = 1.0, 0.0
    for o in range(octaves):
        cell = cell_m / (2 ** o)
        per = int(round(period_m / cell)) if period_m else 0
        total += amp * (value_noise(xs, ys, cell, seed + 101 * o, per) - 0.5)
        norm += amp * 0.5
        amp *= gain
    return total / norm


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


class GroundTexturer:
    """Forest-floor and trail textures for square ground tiles of one world.

    The fine detail (grain, leaves, twigs, pebbles, paving, edge raggedness) is computed once per world as
    layers periodic over one tile; per tile only the large-scale colour (moss and needle patches, brightness,
    sun flecks; computed at 1/4 resolution) and the trail mask are new, then combined with a few full-size
    operations.
    """

    def __init__(self, trail: Trail, look: Look, tile_m: float, px: int, seed: int,
                 occluders: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None):
        """``occluders``: (Nx2 xy, N radii, N strengths) of things that shade the ground at their base (trunks,
        plants, rocks): baked in as soft dark patches, a cheap stand-in for ambient occlusion and shadows."""
        self.trail, self.look, self.T, self.px, self.seed = trail, look, float(tile_m), int(px), int(seed)
        self.occluders = occluders
        step = self.T / px
        xs = (np.arange(px) + 0.5) * step
        ys = self.T - (np.arange(px) + 0.5) * step
        per = self.T
        fine = fbm(xs, ys, 0.25, seed + 1, octaves=3, period_m=per)[..., None]
        self.edge_noise = 0.3 * fbm(xs, ys, 0.5, seed + 4, octaves=3, period_m=per)
        speck = value_noise(xs, ys, 0.0625, seed + 5, period=int(round(per / 0.0625)))[..., None]
        # Floor detail: a multiplier of the floor colour (grain, light leaves, dark holes).
        det = (0.8 + 0.6 * fine) * np.ones(3, np.float32)
        det = np.where(speck > 0.83, det * np.array([1.35, 1.15, 0.8], np.float32), det)
        self.floor_detail = np.where(speck < 0.06, det * 0.55, det).astype(np.float32)
        # Trail surface, complete (its large-scale variation is a per-tile multiplier).
        dirt = look.dirt_rgb.astype(np.float32)
        litter = look.litter_rgb.astype(np.float32)
        moss = self._moss()
        surf = look.surface
        if surf == "gravel":
            base = np.array([0.50, 0.47, 0.42], np.float32) * float(dirt.mean() / 0.32)
            tex = base * (1.0 + 0.35 * fine) * np.where(speck > 0.6, 1.25, 0.9)
        elif surf == "stones":
            cells = value_noise(xs, ys, 0.5, seed + 7, period=int(round(per / 0.5)))[..., None]
            mortar = np.abs(fbm(xs, ys, 0.5, seed + 8, octaves=1, period_m=per))[..., None] < 0.03
            base = np.array([0.48, 0.46, 0.43], np.float32) * (0.75 + 0.5 * cells)
            tex = np.where(mortar, dirt * 0.6, base) * (1.0 + 0.15 * fine)
        elif surf == "grass":
            tex = (dirt * 0.6 + moss * 0.5) * (1.0 + 0.4 * fine)
        elif surf == "leaves":
            tex = (dirt * 0.5 + litter * 0.6 * np.array([1.2, 1.0, 0.8], np.float32)) * (1.0 + 0.5 * fine)
            tex = np.where(speck > 0.7, tex * np.array([1.3, 1.05, 0.7], np.float32), tex)
        else:  # packed dirt with small pebbles
            tex = dirt * (1.0 + 0.16 * fine)
            tex = np.where(speck > 0.9, tex * 1.25, tex)
            tex = np.where(speck < 0.04, tex * 0.75, tex)
        self.trail_tex = np.ascontiguousarray(tex, dtype=np.float32)

    def _occlusion(self, x0, y0, q) -> np.ndarray:
        if self.occluders is None or len(self.occluders[0]) == 0:
            return np.ones((q, q), np.float32)
        return _occlusion_impl(self.occluders, x0, y0, self.T, q)

    def _moss(self) -> np.ndarray:
        return self.look.green_rgb.astype(np.float32) * np.array([0.9, 0.85, 0.7], np.float32)

    def _coarse(self, x0, y0, cell_m, seed, octaves=2, n=64, out_px=None):
        """Low-frequency noise sampled on an n x n grid that includes the tile edges (shared with the
        neighbours, so no seams), bilinearly resampled to out_px (default: the texture size)."""
        import cv2

        out_px = out_px or self.px
        xs = x0 + np.arange(n) * self.T / (n - 1)
        ys = y0 + self.T - np.arange(n) * self.T / (n - 1)
        k = (n - 1) / out_px
        M = np.array([[k, 0.0, 0.5 * k], [0.0, k, 0.5 * k]], np.float64)
        return cv2.warpAffine(fbm(xs, ys, cell_m, seed, octaves), M, (out_px, out_px),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)

    # the trail / forest-floor blend of ``tile``: smoothstep(EDGE_LO, EDGE_HI, edge + edge_noise)
    EDGE_LO, EDGE_HI = -0.25, 0.2

    def edge_field(self, i: int, j: int) -> np.ndarray:
        """Per texel of tile (i, j): distance outside the trail's edge in metres (< 0 on the trail), from a coarse
        grid (65 x 65) of exact distances, interpolated. Row 0 is the +y edge."""
        import cv2

        T, px = self.T, self.px
        n_c = 65
        cxs = i * T + np.arange(n_c) * T / (n_c - 1)
        cys = j * T + T - np.arange(n_c) * T / (n_c - 1)
        CX, CY = np.meshgrid(cxs, cys)
        d, s = self.trail.distance_field(np.column_stack([CX.ravel(), CY.ravel()]))
        half = np.interp(s, self.trail.s, self.trail.widths).reshape(n_c, n_c) / 2
        edge_c = (d.reshape(n_c, n_c) - half).astype(np.float32)
        k = (n_c - 1) / px
        return cv2.warpAffine(edge_c, np.array([[k, 0, 0.5 * k], [0, k, 0.5 * k]]), (px, px),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)

    def trail_texels(self, i: int, j: int) -> np.ndarray:
        """Which texels of tile (i, j) show the trail: where ``tile`` blends less than half-way to the floor."""
        mid = (self.EDGE_LO + self.EDGE_HI) / 2  # smoothstep is 1/2 half-way between its edges
        return self.edge_field(i, j) + self.edge_noise < mid

    def tile(self, i: int, j: int) -> np.ndarray:
        """RGB uint8 texture of tile (i, j) = [i*T, (i+1)*T) x [j*T, (j+1)*T). Row 0 is the +y edge."""
        import cv2

        T, px, look, seed = self.T, self.px, self.look, self.seed
        x0, y0 = i * T, j * T
        edge = self.edge_field(i, j)
        # Large-scale colour at a quarter of the resolution (it varies over metres).
        q = max(px // 4, 8)
        mid = self._coarse(x0, y0, 1.5, seed + 2, 3, out_px=q)
        big = self._coarse(x0, y0, 7.0, seed + 3, 2, n=16, out_px=q)
        needle = self._coarse(x0, y0, 2.5, seed + 6, 2, n=32, out_px=q)
        litter = look.litter_rgb.astype(np.float32)
        moss = self._moss()
        needles = np.array([0.45, 0.33, 0.22], np.float32) * float(litter.mean() / 0.28)
        moss_w = _smoothstep(-0.1, 0.45, mid + 0.3 * big)[..., None]
        needle_w = 0.4 * _smoothstep(0.2, 0.6, needle)[..., None]
        floor_c = litter + (moss - litter) * moss_w
        floor_c = (floor_c + (needles - floor_c) * needle_w) * (1.0 + 0.25 * big[..., None])
        light = 0.92 + 0.16 * big
        if look.sunfleck > 0:  # dappled light: sun flecks through the canopy
            fleck = _smoothstep(0.15, 0.35, self._coarse(x0, y0, 1.2, seed + 9, 2, out_px=q))
            light = light * (1.0 + 1.2 * look.sunfleck * fleck)
        light = light * self._occlusion(x0, y0, q)
        trail_mod = (1.0 + 0.1 * mid) if look.surface == "dirt" else np.ones_like(mid)
        up = lambda a: cv2.resize(np.ascontiguousarray(a, np.float32), (px, px), interpolation=cv2.INTER_LINEAR)  # noqa: E731
        floor = up(floor_c) * self.floor_detail
        tex = self.trail_tex * up(trail_mod)[..., None]
        # Soft, ragged edge where litter and moss creep onto the path.
        blend = _smoothstep(self.EDGE_LO, self.EDGE_HI, edge + self.edge_noise)[..., None]
        img = (tex + (floor - tex) * blend) * up(light)[..., None]
        return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def _occlusion_impl(occ, x0, y0, T, q):
    import cv2

    xy, rad, strength = occ
    margin = 3.0
    sel = ((xy[:, 0] > x0 - margin) & (xy[:, 0] < x0 + T + margin) & (xy[:, 1] > y0 - margin)
           & (xy[:, 1] < y0 + T + margin))
    shade = np.zeros((q, q), np.float32)
    scale = q / T
    for (x, y), r, st in zip(xy[sel], rad[sel], strength[sel]):
        c = (int(round((x - x0) * scale)), int(round((y0 + T - y) * scale)))
        cv2.circle(shade, c, max(1, int(round(r * scale))), float(st), -1)
    k = max(3, int(q / T * 0.6) | 1)  # soft edges: ~0.6 m blur
    shade = cv2.GaussianBlur(np.minimum(shade, 0.8), (k * 2 + 1, k * 2 + 1), 0)
    return 1.0 - shade


def bark_texture(seed: int, px: int = 128) -> np.ndarray:
    """A neutral (grey, mean ~0.8) bark pattern: vertical ridges, dark fissures and pale lichen spots; tiles in
    both directions. Trunk materials tint it with their colour."""
    import cv2

    rng = np.random.default_rng(seed)
    ridges = rng.random((8, 24)).astype(np.float32)  # coarse in v (rows), fine in u (columns)
    ridges = cv2.resize(np.concatenate([ridges, ridges[:1]], 0), (px, px), interpolation=cv2.INTER_CUBIC)
    fine = cv2.resize(rng.random((64, 96)).astype(np.float32), (px, px), interpolation=cv2.INTER_LINEAR)
    fiss = (ridges < 0.25).astype(np.float32)
    lichen = cv2.resize(rng.random((12, 12)).astype(np.float32), (px, px), interpolation=cv2.INTER_CUBIC) > 0.8
    g = 0.78 + 0.25 * (ridges - 0.5) + 0.12 * (fine - 0.5) - 0.35 * fiss
    img = np.repeat(g[..., None], 3, axis=2)
    img = np.where(lichen[..., None], img * 0.5 + np.array([0.55, 0.6, 0.5], np.float32) * 0.5, img)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def plank_texture(seed: int, px: int = 128) -> np.ndarray:
    """A neutral (grey, mean ~0.8) pattern of weathered boards: five level planks a texture high, each its own
    shade, with wood grain along them, dark gaps between them and a few knots; tiles in both directions. Crate
    materials tint it with their colour (a real crate has edges, grain and shadows to track, not flat paint)."""
    import cv2

    rng = np.random.default_rng(seed)
    rows = np.arange(px)
    boards = 5
    board = (rows * boards) // px
    shade = rng.uniform(-0.12, 0.12, boards)[board]
    # streaks along u: fine across the boards (rows), long along them (columns)
    grain = cv2.resize(rng.random((px, 6)).astype(np.float32), (px, px), interpolation=cv2.INTER_CUBIC)
    fine = cv2.resize(rng.random((48, 64)).astype(np.float32), (px, px), interpolation=cv2.INTER_LINEAR)
    g = 0.82 + shade[:, None] + 0.16 * (grain - 0.5) + 0.08 * (fine - 0.5)
    gap = (rows * boards) % px < 2 * boards  # the first two rows of each board
    g[gap] = 0.3
    for _ in range(6):  # knots
        cy, cx = rng.integers(0, px, 2)
        cv2.circle(g, (int(cx), int(cy)), int(rng.integers(2, 5)), 0.45, -1)
    img = np.repeat(np.clip(g, 0, 1)[..., None], 3, axis=2)
    return (img * 255).astype(np.uint8)


def palette_texture(colours: np.ndarray, cell: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A texture holding each colour as a cell x cell block, and the (u, v) centre of each colour's block.

    Merged meshes colour their sub-objects by texture coordinates into this palette (MuJoCo meshes have no
    vertex colours). Blocks of 4x4 texels keep the colours pure through two mipmap levels.
    """
    colours = np.asarray(colours, dtype=np.float32).reshape(-1, 3)
    n = max(1, len(colours))
    side = int(np.ceil(np.sqrt(n)))
    tex = np.zeros((side * cell, side * cell, 3), np.uint8)
    uv = np.zeros((n, 2), np.float32)
    for i, c in enumerate(colours):
        r, q = divmod(i, side)
        tex[r * cell:(r + 1) * cell, q * cell:(q + 1) * cell] = np.clip(c * 255, 0, 255).astype(np.uint8)
        uv[i] = ((q + 0.5) * cell / (side * cell), (r + 0.5) * cell / (side * cell))
    return tex, uv
