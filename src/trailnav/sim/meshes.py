"""Triangle meshes of MuJoCo primitives, so thousands of plants can be merged into one mesh (one draw call).

MuJoCo's renderer pays a fixed cost per geom (about 12 us on llvmpipe); a forest of several thousand
primitives would cost more than the whole frame budget, while the same triangles in one mesh cost little.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .controller import quat_to_rot


@lru_cache(maxsize=None)
def _icosphere(sub: int = 1) -> tuple[np.ndarray, np.ndarray]:
    t = (1 + 5 ** 0.5) / 2
    v = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6],
         [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
         [8, 6, 7], [9, 8, 1]]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    faces = f
    for _ in range(sub):
        cache: dict[tuple[int, int], int] = {}

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        nf = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = nf
    v = np.array(verts)
    return v, outward_faces(v, np.array(faces, dtype=np.int64))


@lru_cache(maxsize=None)
def _cylinder(n: int = 8, cone: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Unit cylinder (radius 1, z in [-1, 1]) or cone (apex at z=+1), sides and bottom cap."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.column_stack([np.cos(a), np.sin(a)])
    bot = np.column_stack([ring, -np.ones(n)])
    top = np.array([[0.0, 0.0, 1.0]]) if cone else np.column_stack([ring, np.ones(n)])
    verts = [bot, top, np.array([[0.0, 0.0, -1.0]])]
    faces = []
    for i in range(n):
        j = (i + 1) % n
        if cone:
            faces.append([i, j, n])
        else:
            faces += [[i, j, n + j], [i, n + j, n + i]]
    centre = n + (1 if cone else n)
    faces += [[centre, (i + 1) % n, i] for i in range(n)]  # bottom cap, facing down
    v = np.concatenate(verts)
    return v, outward_faces(v, np.array(faces, dtype=np.int64))


@lru_cache(maxsize=None)
def _box() -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    f = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6],
         [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    return v, np.array(f, dtype=np.int64)


@lru_cache(maxsize=None)
def _frond() -> tuple[np.ndarray, np.ndarray]:
    """A leaf/frond: a thin double-sided diamond in the xy plane (x in [-1, 1], y in [-1, 1])."""
    # Top and bottom faces have their own vertices, so each side gets its own (flat) normal: 4 triangles.
    v = np.array([[-1, 0, 0.5], [0, -1, 0.5], [1, 0, 0.5], [0, 1, 0.5],
                  [-1, 0, -0.5], [0, -1, -0.5], [1, 0, -0.5], [0, 1, -0.5]], float)
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]])
    return v, f


@lru_cache(maxsize=None)
def _blade() -> tuple[np.ndarray, np.ndarray]:
    """A grass blade: a thin upright triangle prism, base at z=-1, tip at z=+1."""
    v = np.array([[-1, 0, -1], [1, 0, -1], [0, 0, 1], [0, 1, -1]], float)
    f = np.array([[0, 1, 2], [1, 3, 2], [3, 0, 2], [0, 3, 1]])
    return v, f


def _template(kind: str, size, detail: int) -> tuple[tuple, np.ndarray, np.ndarray, np.ndarray]:
    """(template key, unit vertices, faces, per-axis scale) of one primitive; vertices * scale = local mesh."""
    size = np.asarray(size, float)
    if kind in ("frond", "blade", "box"):
        v, f = {"frond": _frond, "blade": _blade, "box": _box}[kind]()
        return (kind,), v, f, size[:3]
    if kind in ("sphere", "ellipsoid"):
        v, f = _icosphere(detail)
        return ("sphere", detail), v, f, (size[:3] if kind == "ellipsoid" else np.full(3, size[0]))
    if kind in ("cylinder", "capsule"):
        sides = 5 if size[0] < 0.08 else 8
        v, f = _cylinder(sides)
        half = size[1] + (size[0] if kind == "capsule" else 0.0)
        return ("cylinder", sides), v, f, np.array([size[0], size[0], half])
    if kind == "cone":
        v, f = _cylinder(9, cone=True)
        return ("cone",), v, f, np.array([size[0], size[0], size[1]])
    raise ValueError(f"no mesh for primitive {kind!r}")


def _quats_to_rots(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], 1)


def outward_faces(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Orient every face so its normal points away from the mesh centroid (all our shapes are star-shaped)."""
    c = v.mean(axis=0)
    a, b, d = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, d - a)
    flip = np.einsum("ij,ij->i", n, (a + b + d) / 3 - c) < 0
    f = f.copy()
    f[flip] = f[flip][:, [0, 2, 1]]
    return f


class MeshMerger:
    """Accumulates transformed primitives into one vertex/face/texcoord list.

    Primitives are grouped by template and transformed in one batch per template when the arrays are built
    (a forest chunk holds tens of thousands of primitives)."""

    def __init__(self):
        self._groups: dict[tuple, tuple[np.ndarray, np.ndarray, list]] = {}
        self._raw: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def add(self, kind, pos, size, quat, uv, detail: int = 1):
        key, v, f, scale = _template(kind, size, detail)
        if key not in self._groups:
            self._groups[key] = (v, f, [])
        self._groups[key][2].append((*pos, *scale, *quat, *uv))

    def add_raw(self, v: np.ndarray, f: np.ndarray, uv: np.ndarray):
        self._raw.append((np.asarray(v, float), np.asarray(f, np.int64), np.asarray(uv, np.float32)))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        verts, faces, uvs = [], [], []
        n = 0
        for key in sorted(self._groups):
            v, f, rows = self._groups[key]
            a = np.array(rows, dtype=np.float64)  # (N, 3 pos + 3 scale + 4 quat + 2 uv)
            R = _quats_to_rots(a[:, 6:10])
            local = v[None, :, :] * a[:, None, 3:6]
            world = np.einsum("nij,nvj->nvi", R, local) + a[:, None, 0:3]
            k = len(rows)
            verts.append(world.reshape(-1, 3))
            faces.append((f[None, :, :] + (n + np.arange(k) * len(v))[:, None, None]).reshape(-1, 3))
            uvs.append(np.repeat(a[:, 10:12].astype(np.float32), len(v), axis=0))
            n += k * len(v)
        for v, f, uv in self._raw:
            verts.append(v)
            faces.append(f + n)
            uvs.append(uv)
            n += len(v)
        if not verts:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 2), np.float32)
        return np.concatenate(verts), np.concatenate(faces), np.concatenate(uvs)


def trunk_mesh(pos, radius: float, half_height: float, quat, sides: int = 8, v_period_m: float = 1.6):
    """An open cylinder with bark texture coordinates: u around (seam vertices duplicated), v along the trunk."""
    a = np.linspace(0, 2 * np.pi, sides + 1)
    ring = np.column_stack([np.cos(a) * radius, np.sin(a) * radius])
    bot = np.column_stack([ring, np.full(sides + 1, -half_height)])
    top = np.column_stack([ring, np.full(sides + 1, half_height)])
    v = np.concatenate([bot, top])
    u_rep = max(1, int(round(radius * 2 * np.pi / 0.6)))  # about 0.6 m of bark per texture width
    u = np.tile(np.linspace(0, u_rep, sides + 1), 2)
    vv = np.concatenate([np.zeros(sides + 1), np.full(sides + 1, 2 * half_height / v_period_m)])
    i = np.arange(sides)
    n1 = sides + 1
    f = np.concatenate([np.column_stack([i, i + 1, n1 + i + 1]), np.column_stack([i, n1 + i + 1, n1 + i])])
    R = quat_to_rot(quat)
    return v @ R.T + np.asarray(pos, float), f.astype(np.int64), np.column_stack([u, vv]).astype(np.float32)


def grid_mesh(x0: float, y0: float, size: float, n: int, height_fn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A terrain tile: (n+1)^2 vertices on the terrain, texture (0,0) at the (x0, y0+size) corner."""
    xs = np.linspace(x0, x0 + size, n + 1)
    ys = np.linspace(y0, y0 + size, n + 1)
    X, Y = np.meshgrid(xs, ys)
    Z = height_fn(X, Y)
    v = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    uv = np.column_stack([(X.ravel() - x0) / size, 1.0 - (Y.ravel() - y0) / size]).astype(np.float32)
    idx = np.arange((n + 1) * (n + 1)).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    f = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    return v, f, uv


def box_mesh(pos, half_sizes, quat, texture_m: float = 0.9):
    """A closed box (MuJoCo's box: half sizes) with its own texture coordinates on each face (one texture width
    per ``texture_m``; on the sides u runs along the horizontal edge and v up), so planks run level."""
    h = np.array([float(s) for s in half_sizes])
    verts, faces, uvs = [], [], []
    for axis, sign in ((0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)):  # each face's normal
        a, b = (i for i in range(3) if i != axis)  # its in-plane axes, in order: the first is horizontal
        corners = []
        for da, db in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            c = np.zeros(3)
            c[axis] = sign * h[axis]
            c[a], c[b] = da * h[a], db * h[b]
            corners.append(c)
        corners = np.array(corners)
        n0 = len(verts) * 4
        u = (corners[:, a] + h[a]) / texture_m
        v = (corners[:, b] + h[b]) / texture_m
        verts.append(corners)
        uvs.append(np.column_stack([u, v]))
        # wind counter-clockwise seen from outside (the normal along +sign on axis)
        outward = np.cross(corners[1] - corners[0], corners[2] - corners[0])
        quad = [[0, 1, 2], [0, 2, 3]] if outward[axis] * sign > 0 else [[0, 2, 1], [0, 3, 2]]
        faces.append(np.array(quad) + n0)
    R = quat_to_rot(quat)
    v = np.concatenate(verts) @ R.T + np.asarray(pos, float)
    return v, np.concatenate(faces).astype(np.int64), np.concatenate(uvs).astype(np.float32)
