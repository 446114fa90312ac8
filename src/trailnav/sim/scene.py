"""World -> MuJoCo visual scene (MjSpec), built per chunk of trail so long trails stay fast to render.

What a chunk holds: the ground tiles (terrain meshes with world-space procedural textures) and the objects
within ``band_m`` of its stretch of trail. Trees, foliage, undergrowth, rocks and fallen branches are merged
into one mesh per class (one draw call each), coloured through a palette texture; people, animals, vehicles
and obstacles stay separate geoms so segmentation tells them apart. Nothing in the scene collides: this
model is for rendering only (the quadrotor has its own physics model).

Fog distances are in metres: the model's statistical extent is fixed at 1 m, so MuJoCo's extent-relative
fog and clip distances become absolute.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from .meshes import MeshMerger, box_mesh, grid_mesh, trunk_mesh
from .textures import GroundTexturer, bark_texture, palette_texture, plank_texture
from .world import CLASS_ID, CLASSES, MERGEABLE, World

TILE_M = 16.0
MERGE_CELL_M = 8.0  # merged vegetation is split into cells this big, so distant cells can be hidden
# Beyond these distances (m) a class's cells are not drawn: small plants there are a few pixels in the fog.
CLASS_MAXDIST = {"undergrowth": 20.0, "branch": 20.0, "rock": 30.0}
NATIVE = {"sphere": mujoco.mjtGeom.mjGEOM_SPHERE, "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
          "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
          "box": mujoco.mjtGeom.mjGEOM_BOX}
CAMERA_BODY = "camrig"


@dataclass
class SceneOptions:
    tile_m: float = TILE_M
    tile_px: int = 512  # 3 cm per texel at 16 m tiles
    tile_grid: int = 16  # terrain mesh cells per tile side
    far_m: float = 90.0
    foliage_detail: int = 1  # icosphere subdivisions for ellipsoids


@dataclass
class ChunkScene:
    model: mujoco.MjModel
    geom_class: np.ndarray  # (ngeom,) class id (world.CLASSES index)
    geom_object: np.ndarray  # (ngeom,) object id, 0 for merged meshes and ground
    s_range: tuple[float, float]
    geom_centre: np.ndarray  # (ngeom, 3) bounding-sphere centre, for view culling
    geom_radius: np.ndarray  # (ngeom,) bounding-sphere radius (inf = never culled)
    fog: bool = False
    geom_maxdist: np.ndarray | None = None  # (ngeom,) hide beyond this distance (small things fade into fog)


def _light_and_sky(spec: mujoco.MjSpec, world: World | None, opts: SceneOptions):
    vis = spec.visual
    vis.quality.offsamples = 0  # no MSAA: 2-3x faster on llvmpipe (ecosystem.md)
    vis.quality.shadowsize = 0
    spec.stat.extent = 1.0  # makes fog/znear/zfar absolute metres
    spec.stat.center = [0, 0, 0]
    vis.map.znear = 0.05
    vis.map.zfar = opts.far_m
    if world is None:
        sky_top, sky_hor, fog_rgb = np.array([0.6, 0.7, 0.85]), np.array([0.85, 0.88, 0.9]), np.array([0.8, 0.83, 0.86])
        sun_dir, sun, amb, fog, f0, f1 = np.array([-0.3, -0.2, -0.9]), np.array([0.8, 0.78, 0.72]), np.array([0.35] * 3), False, 30, 200
    else:
        L = world.look
        sky_top, sky_hor, fog_rgb = L.sky_top, L.sky_horizon, L.fog_rgb
        sun_dir, sun, amb, fog, f0, f1 = L.sun_dir, L.sun_rgb, L.ambient_rgb, L.fog, L.fog_start_m, L.fog_end_m
    vis.map.fogstart = float(f0)
    vis.map.fogend = float(f1)
    vis.map.haze = 0.4
    vis.rgba.fog = [*fog_rgb, 1.0]
    vis.rgba.haze = [*sky_hor, 1.0]
    vis.headlight.ambient = list(amb)
    vis.headlight.diffuse = [0.12, 0.12, 0.12]
    vis.headlight.specular = [0, 0, 0]
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=list(sky_top), rgb2=list(sky_hor), width=64, height=64)
    light = spec.worldbody.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=False)
    light.dir = list(sun_dir / np.linalg.norm(sun_dir))
    light.diffuse = list(sun)
    light.specular = [0.05, 0.05, 0.05]
    light.ambient = [0, 0, 0]
    return fog


def _texture(spec, name, img: np.ndarray):
    h, w = img.shape[:2]
    tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, width=w, height=h, nchannel=3)
    tex.data = np.ascontiguousarray(img).tobytes()


def _material(spec, name, texture=None, rgba=(1, 1, 1, 1), specular=0.02):
    m = spec.add_material(name=name, rgba=list(rgba), specular=specular, shininess=0.05, reflectance=0.0)
    if texture is not None:
        m.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture
    return m


def _add_mesh_geom(spec, name, v, f, uv, material, cls, classes, objects, bounds, object_id: int = 0):
    mesh = spec.add_mesh(name=name)
    mesh.uservert = v.astype(np.float32).ravel().tolist()
    mesh.userface = f.astype(np.int32).ravel().tolist()
    mesh.usertexcoord = uv.astype(np.float32).ravel().tolist()
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    mesh.maxhullvert = 4
    spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, material=material,
                            contype=0, conaffinity=0, group=0)
    classes.append(CLASS_ID[cls])
    objects.append(object_id)
    c = (v.min(0) + v.max(0)) / 2
    bounds.append((c, float(np.linalg.norm(v.max(0) - c))))


def _occluders(world: World):
    """Where the ground is shaded at the base of things: trunks (wide, light shade), plants, rocks."""
    share = {"tree": (2.5, 0.35), "undergrowth": (0.8, 0.3), "rock": (1.3, 0.35), "vehicle": (1.0, 0.4),
             "person": (1.2, 0.25), "animal": (1.0, 0.25)}
    xy, rad, st = [], [], []
    for o in world.objects:
        if o.cls in share:
            k, a = share[o.cls]
            xy.append(o.position[:2])
            rad.append(max(o.radius, 0.1) * k)
            st.append(a)
    return np.array(xy).reshape(-1, 2), np.array(rad), np.array(st)


class TileCache:
    """Ground textures by tile index, kept so neighbouring chunks share work."""

    def __init__(self, world: World, opts: SceneOptions):
        self.world, self.opts = world, opts
        self._tex: dict[tuple[int, int], np.ndarray] = {}
        self._texturer: GroundTexturer | None = None
        self._masks: dict[tuple[int, int], np.ndarray] = {}

    def _get_texturer(self) -> GroundTexturer:
        if self._texturer is None:
            self._texturer = GroundTexturer(self.world.trail, self.world.look, self.opts.tile_m,
                                            self.opts.tile_px, seed=(self.world.seed * 7919 + 17) % 100003,
                                            occluders=_occluders(self.world))
        return self._texturer

    def texture(self, i: int, j: int) -> np.ndarray:
        key = (i, j)
        if key not in self._tex:
            self._tex[key] = self._get_texturer().tile(i, j)
            if len(self._tex) > 160:  # bounded memory on long trails
                self._tex.pop(next(iter(self._tex)))
        return self._tex[key]

    def trail_mask(self, i: int, j: int) -> np.ndarray:
        """Tile (i, j)'s texels (as ``texture``) that show the trail (``GroundTexturer.trail_texels``)."""
        key = (i, j)
        if key not in self._masks:
            self._masks[key] = self._get_texturer().trail_texels(i, j)
            if len(self._masks) > 64:  # 256 kB each
                self._masks.pop(next(iter(self._masks)))
        return self._masks[key]

    def on_trail(self, xy: np.ndarray) -> np.ndarray:
        """Which ground points (N x 2 ENU) the ground textures show as trail (see ``trail_mask``)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        T, px = self.opts.tile_m, self.opts.tile_px
        ij = np.floor(xy / T).astype(np.int64)
        col = np.clip(((xy[:, 0] - ij[:, 0] * T) * px / T).astype(int), 0, px - 1)
        row = np.clip((((ij[:, 1] + 1) * T - xy[:, 1]) * px / T).astype(int), 0, px - 1)  # row 0 = the +y edge
        out = np.zeros(len(xy), bool)
        if not len(xy):
            return out
        lo = ij.min(0)
        key = (ij[:, 0] - lo[0]) * (ij[:, 1].max() - lo[1] + 1) + ij[:, 1] - lo[1]  # one int per tile: fast grouping
        order = np.argsort(key, kind="stable")
        bounds = np.flatnonzero(np.diff(key[order])) + 1
        for sel in np.split(order, bounds):
            i, j = ij[sel[0]]
            out[sel] = self.trail_mask(int(i), int(j))[row[sel], col[sel]]
        return out


def region_samples(world: World, s_range: tuple[float, float]) -> np.ndarray:
    s0, s1 = max(0.0, s_range[0]), min(world.trail.length, s_range[1])
    ss = np.arange(s0, s1 + 1e-9, 1.0)
    return np.array([world.trail.pose_at(s)[0][:2] for s in ss]).reshape(-1, 2)


def _checker_ground(spec, classes, objects, bounds) -> None:
    """The ground of a scene with no world: one textured plane with a noisy checker pattern."""
    yy, xx = np.mgrid[0:256, 0:256]
    chk = (((xx // 32) + (yy // 32)) % 2).astype(np.float32)
    noise = np.random.default_rng(0).random((256, 256)).astype(np.float32)
    img = np.stack([0.30 + 0.08 * chk + 0.05 * noise, 0.36 + 0.08 * chk + 0.05 * noise, 0.22 + 0.04 * chk], -1)
    _texture(spec, "ground_tex", (img * 255).astype(np.uint8))
    m = _material(spec, "ground_mat", "ground_tex")
    m.texrepeat = [0.25, 0.25]
    m.texuniform = True
    spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[300, 300, 1],
                            material="ground_mat", contype=0, conaffinity=0)
    classes.append(CLASS_ID["ground"])
    objects.append(0)
    bounds.append((np.zeros(3), np.inf))


def _ground_tiles(spec, world: World, opts: SceneOptions, tiles: TileCache, pts: np.ndarray, band: float,
                  classes, objects, bounds) -> None:
    """One terrain mesh per ground tile whose centre is within ``band`` (plus a tile's half-diagonal) of ``pts``."""
    ptree = cKDTree(pts)
    T = opts.tile_m
    lo = np.floor((pts.min(0) - band - T) / T).astype(int)
    hi = np.floor((pts.max(0) + band + T) / T).astype(int)
    for i in range(lo[0], hi[0] + 1):
        for j in range(lo[1], hi[1] + 1):
            centre = np.array([(i + 0.5) * T, (j + 0.5) * T])
            if ptree.query(centre)[0] > band + 0.71 * T:
                continue
            name = f"tile_{i}_{j}"
            _texture(spec, name, tiles.texture(i, j))
            _material(spec, name, name, specular=0.0)
            v, f, uv = grid_mesh(i * T, j * T, T, opts.tile_grid, world.terrain.height)
            _add_mesh_geom(spec, name, v, f, uv, name, "ground", classes, objects, bounds)


def _objects_near(world: World, pts: np.ndarray, reach: float, object_tree: cKDTree | None) -> list:
    """The world's objects within ``reach`` of any of ``pts``, in object order."""
    positions = np.array([o.position[:2] for o in world.objects]).reshape(-1, 2)
    otree = object_tree or (cKDTree(positions) if len(positions) else None)
    chosen: set[int] = set()
    if otree is not None:
        for lst in otree.query_ball_point(pts, reach):
            chosen.update(lst)
    return [world.objects[k] for k in sorted(chosen)]


def _merge_cell(obj) -> tuple[int, int]:
    return tuple(int(c) for c in np.floor(obj.position[:2] / MERGE_CELL_M))


def _sort_prims(spec, objs: list, classes, objects, bounds) -> tuple[dict, list, dict]:
    """Add the objects that stay separate geoms (people, animals, vehicles, obstacles) to ``spec`` and sort the
    mergeable ones' prims into (trunks by (bark bin, cell), other prims to merge, their palette colours)."""
    colours: dict[tuple[int, int, int], int] = {}
    pending: list[tuple[str, object, tuple, tuple]] = []  # (class, prim, colour key, cell)
    trunks: dict[tuple, list] = {}  # (bark bin, cell) -> trunk prims, drawn with the bark texture
    for obj in objs:
        if obj.cls in MERGEABLE:
            for k, p in enumerate(obj.prims):
                cls = obj.cls
                if obj.cls == "tree" and k == 0 and p.kind == "cylinder" and p.size[0] >= 0.06:
                    rgb = np.asarray(p.rgba[:3])
                    lum = float(rgb.mean())
                    key = (min(int(lum / 0.08), 5), int(rgb[1] > rgb[0]))  # brightness bin, mossy
                    trunks.setdefault((key, _merge_cell(obj)), []).append(p)
                    continue
                if obj.cls == "tree" and k > 0 and p.kind in ("cone", "ellipsoid", "frond"):
                    cls = "foliage"
                key = tuple(int(c) for c in np.round(np.asarray(p.rgba[:3]) * 63))
                if key not in colours:
                    colours[key] = len(colours)
                pending.append((cls, p, key, _merge_cell(obj)))
        else:
            for k, p in enumerate(obj.prims):
                size = _textured_obstacle(spec, obj, k, p, classes, objects, bounds) if obj.cls == "obstacle" \
                    else p.size
                if size is None:
                    continue
                spec.worldbody.add_geom(name=f"{obj.name}_{k}", type=NATIVE[p.kind], pos=list(p.pos),
                                        quat=list(p.quat), size=list(size), rgba=list(p.rgba), contype=0,
                                        conaffinity=0)
                classes.append(CLASS_ID[obj.cls])
                objects.append(obj.id)
                bounds.append((obj.position + [0, 0, 1.0], obj.radius + 2.0))
    return trunks, pending, colours


# A textured obstacle's wood hides a plain primitive this much thinner, which shows only as the rounded ends
# of a capsule (the trunk's sawn or broken ends).
OBSTACLE_CORE = 0.97


def _textured_obstacle(spec, obj, k: int, p, classes, objects, bounds):
    """Draw an obstacle's wooden part as it looks: a trunk, stump or branch (capsule, cylinder) in bark, a crate
    (box) in weathered planks, tinted by its colour, as a geom of its own (segmentation keeps the object). Returns
    the size of the plain primitive still to draw: the capsule's or cylinder's a little thinner (its rounded ends
    show beyond the bark), none for a box, the prim's own for leaves and other kinds. Real obstacles have bark and
    board edges to track; a flat-coloured one had almost no corners for the odometry (docs/odometry.md)."""
    tint = (*np.clip(np.asarray(p.rgba[:3]) / 0.8, 0, 1), 1.0)
    name = f"{obj.name}_{k}_wood"
    have = {t.name for t in spec.textures}
    if p.kind in ("capsule", "cylinder"):
        if "obstacle_bark" not in have:
            _texture(spec, "obstacle_bark", bark_texture(obj.id % 100003 + 7))
        half = p.size[1] + (p.size[0] if p.kind == "capsule" else 0.0) * 0.5
        v, f, uv = trunk_mesh(p.pos, p.size[0], half, p.quat, sides=12)
        texture, core = "obstacle_bark", np.array(p.size, float) * [OBSTACLE_CORE, 1.0, 1.0]
    elif p.kind == "box":
        if "planks" not in have:
            _texture(spec, "planks", plank_texture(obj.id % 100003 + 11))
        v, f, uv = box_mesh(p.pos, p.size, p.quat)
        texture, core = "planks", None
    else:
        return p.size
    _material(spec, f"{name}_mat", texture, rgba=tint)
    _add_mesh_geom(spec, name, v, f, uv, f"{name}_mat", "obstacle", classes, objects, bounds, obj.id)
    return core


def _bark_trunks(spec, world: World, trunks: dict, classes, objects, bounds) -> None:
    """One bark-textured mesh per (bark bin, cell) of tree trunks, tinted by the bin's mean trunk colour."""
    _texture(spec, "bark", bark_texture(world.seed % 100003))
    tints: dict[tuple, np.ndarray] = {}
    for (key, cell), prims in trunks.items():
        tints.setdefault(key, []).extend(np.asarray(p.rgba[:3]) for p in prims)
    for key, cols in tints.items():
        tint = np.clip(np.mean(cols, axis=0) / 0.78, 0, 1)
        _material(spec, f"bark_{key[0]}_{key[1]}", "bark", rgba=(*tint, 1.0), specular=0.02)
    for (key, cell), prims in sorted(trunks.items()):
        mm = MeshMerger()
        for p in prims:
            mm.add_raw(*trunk_mesh(p.pos, p.size[0], p.size[1], p.quat))
        v, f, uv = mm.arrays()
        _add_mesh_geom(spec, f"trunks_{key[0]}_{key[1]}_{cell[0]}_{cell[1]}", v, f, uv,
                       f"bark_{key[0]}_{key[1]}", "tree", classes, objects, bounds)


def _merged_vegetation(spec, pending: list, colours: dict, classes, objects, bounds) -> None:
    """The other mergeable prims as one palette-coloured mesh per class per ground cell."""
    pal = np.array(sorted(colours, key=colours.get), np.float32) / 63.0
    tex, uvs = palette_texture(pal)
    _texture(spec, "palette", tex)
    _material(spec, "palette_mat", "palette", specular=0.03)
    # One mesh per class per ground cell, so whole cells can be culled outside the view.
    mergers: dict[tuple, MeshMerger] = {}
    for cls, p, key, cell in pending:
        detail = 0 if cls in ("foliage", "undergrowth") else 1  # icosahedra: faceted clumps read as leaves
        mergers.setdefault((cls, *cell), MeshMerger()).add(p.kind, p.pos, p.size, p.quat, uvs[colours[key]],
                                                           detail)
    for (cls, ci, cj), mm in sorted(mergers.items()):
        v, f, uv = mm.arrays()
        if len(v) >= 4:
            _add_mesh_geom(spec, f"merged_{cls}_{ci}_{cj}", v, f, uv, "palette_mat", cls, classes, objects,
                           bounds)


def build_scene(world: World | None, s_range: tuple[float, float] | None = None, opts: SceneOptions | None = None,
                tiles: TileCache | None = None, object_tree: cKDTree | None = None) -> ChunkScene:
    """A render-only MjModel of the part of ``world`` near trail arc lengths ``s_range`` (all of it if None)."""
    opts = opts or SceneOptions()
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    fog = _light_and_sky(spec, world, opts)
    classes: list[int] = []
    objects: list[int] = []
    bounds: list[tuple[np.ndarray, float]] = []
    if world is None:
        _checker_ground(spec, classes, objects, bounds)
        s_range = (0.0, 0.0)
    else:
        s_range = s_range or (0.0, world.trail.length)
        pts = region_samples(world, s_range)
        band = world.config.band_m
        _ground_tiles(spec, world, opts, tiles or TileCache(world, opts), pts, band, classes, objects, bounds)
        objs = _objects_near(world, pts, band + 10.0, object_tree)
        trunks, pending, colours = _sort_prims(spec, objs, classes, objects, bounds)
        if trunks:
            _bark_trunks(spec, world, trunks, classes, objects, bounds)
        if pending:
            _merged_vegetation(spec, pending, colours, classes, objects, bounds)
    cam = spec.worldbody.add_body(name=CAMERA_BODY, mocap=True)
    cam.add_camera(name="cam", fovy=45.0)
    model = spec.compile()
    model.vis.global_.fovy = 45.0
    centres = np.array([b[0] for b in bounds]).reshape(-1, 3)
    radii = np.array([b[1] for b in bounds])
    maxdist = np.array([CLASS_MAXDIST.get(CLASSES[c], np.inf) for c in classes])
    return ChunkScene(model, np.array(classes, np.int32), np.array(objects, np.int32), tuple(s_range), centres, radii,
                      bool(fog), maxdist)
