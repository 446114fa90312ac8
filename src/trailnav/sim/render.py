"""Rendering a world from any camera pose: RGB, metric depth and per-object segmentation.

``WorldRenderer`` builds scene chunks lazily (``trailnav.sim.scene``) around the camera's nearest trail
point and keeps the two most recent, so a 1 km trail costs no more per frame than a 100 m one.
"""

from __future__ import annotations

import math
import threading

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from .camera import CameraConfig
from .controller import rot_to_quat
from .scene import CAMERA_BODY, ChunkScene, SceneOptions, TileCache, build_scene
from .world import CLASS_ID, World

SKY_OBJECT = 0

# Renderers dropped in a thread other than the one that made them (a garbage collection in the video writer's or
# the inference pool's thread), kept alive here until their own thread frees them: a GL context is bound to the
# thread that made it current, and freeing through it from another one corrupts the driver's state.
_orphans: dict[int, list[mujoco.Renderer]] = {}
_orphans_lock = threading.Lock()

# One GL context per thread, for the thread's life, shared by every renderer made there. mujoco.Renderer makes and
# destroys a context of its own each time; with the EGL driver of a CPU machine (Mesa llvmpipe) that churn (a
# flight's chunks, hundreds of renderers in a test session, a dataset's trails) corrupts the heap now and then: a
# segfault much later, somewhere else. A renderer's own GPU state (MjrContext: textures, framebuffers) is still
# made and freed with it, inside the shared context.
_thread_gl = threading.local()
_new_renderer_lock = threading.Lock()


class _SharedContext:
    """Stands in for MuJoCo's GLContext class while a renderer is made: every instance on a thread uses that
    thread's one context, and ``free`` leaves it alive."""

    platform = None  # the platform's GLContext class (EGL, OSMesa, GLFW), set when first used

    def __init__(self, max_width: int, max_height: int):
        ctx = getattr(_thread_gl, "context", None)
        if ctx is None:
            ctx = _thread_gl.context = _SharedContext.platform(max(max_width, 1280), max(max_height, 1280))
        self._context = ctx
        _clean_slate(ctx)

    def make_current(self):
        self._context.make_current()

    def as_current(self):
        return self._context.as_current()

    def free(self):
        pass  # the thread's context outlives its renderers

    def __del__(self):
        pass


def _clean_slate(ctx) -> None:
    """Before a renderer's GPU state is made in the shared context: the default framebuffer bound (not the
    last renderer's offscreen one) and no GL error left pending from earlier calls, which MuJoCo would otherwise
    report as its own (a MUJOCO_LOG.TXT warning in the working folder)."""
    try:
        from OpenGL import GL

        ctx.make_current()
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, 0)
        for _ in range(8):
            if GL.glGetError() == GL.GL_NO_ERROR:
                break
    except Exception:  # no PyOpenGL for this platform: MuJoCo's own checks still run
        pass


def _new_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A mujoco.Renderer on this thread's shared GL context (see ``_SharedContext``)."""
    from mujoco.rendering.classic import gl_context

    with _new_renderer_lock:
        platform = gl_context.GLContext
        if platform is None:  # MUJOCO_GL=disable: no context at all
            return mujoco.Renderer(model, height, width)
        _SharedContext.platform = platform  # the lock keeps the swap below from nesting: this is the real class
        gl_context.GLContext = _SharedContext
        try:
            return mujoco.Renderer(model, height, width)
        finally:
            gl_context.GLContext = platform


def close_renderer(renderer: mujoco.Renderer) -> None:
    """Free a renderer's GPU state (its context stays: ``_SharedContext``)."""
    renderer.close()


def _free_orphans() -> None:
    with _orphans_lock:
        mine = _orphans.pop(threading.get_ident(), [])
    for r in mine:
        close_renderer(r)


class WorldRenderer:
    def __init__(self, world: World | None, camera: CameraConfig | None = None, chunk_m: float = 50.0,
                 options: SceneOptions | None = None, max_chunks: int = 2, single_chunk_max_m: float = 400.0):
        self.world = world
        self.camera = (camera or CameraConfig()).validate()
        self.chunk_m = float(chunk_m)
        # A chunk spans 25 m behind + chunk_m + the fog distance ahead (~150 m). Trails up to 400 m are one
        # scene: a chunk build (scene, compile, GL context, textures) stalls a flight 2.5-3 s, 5 times (12 s)
        # in a 250 m flight, while one scene of its 272 m rendered no slower per frame (p50 18.6 vs 19.9 ms).
        self.single_chunk_max_m = float(single_chunk_max_m)
        self.opts = options or SceneOptions()
        self.max_chunks = max_chunks
        self._chunks: dict[int, tuple[ChunkScene, mujoco.MjData, dict]] = {}
        self._tiles = TileCache(world, self.opts) if world is not None else None
        self._otree = None
        if world is not None and world.objects:
            self._otree = cKDTree(np.array([o.position[:2] for o in world.objects]))
        self.chunk_builds = 0
        self._thread = threading.get_ident()  # the GL contexts are this thread's (see _orphans)

    # ------------------------------------------------------------------ chunks
    def _chunk_index(self, pos) -> int:
        if self._single():
            return 0
        s = self.world.trail.nearest(pos[:2]).s
        return int(min(s, self.world.trail.length - 1e-6) // self.chunk_m)

    def _s_range(self, c: int) -> tuple[float, float] | None:
        if self._single():
            return None
        ahead = max(45.0, self.world.look.fog_end_m + 10.0) if self.world.look.fog else 80.0
        return (c * self.chunk_m - 25.0, (c + 1) * self.chunk_m + ahead)

    def _single(self) -> bool:
        return self.world is None or self.world.trail.length <= max(2 * self.chunk_m, self.single_chunk_max_m)

    def chunk(self, pos) -> tuple[ChunkScene, mujoco.MjData, dict]:
        c = self._chunk_index(pos)
        if c not in self._chunks:
            while len(self._chunks) >= self.max_chunks:
                old = next(iter(self._chunks))
                for r in self._chunks[old][2].values():
                    close_renderer(r)
                del self._chunks[old]
            scene = build_scene(self.world, self._s_range(c), self.opts, self._tiles, self._otree)
            self.chunk_builds += 1
            scene.model.vis.global_.offwidth = max(scene.model.vis.global_.offwidth, 1280)
            scene.model.vis.global_.offheight = max(scene.model.vis.global_.offheight, 1280)
            self._chunks[c] = (scene, mujoco.MjData(scene.model), {})
        return self._chunks[c]

    # ------------------------------------------------------------------ rendering
    def _renderer(self, scene, renderers: dict, cam: CameraConfig) -> mujoco.Renderer:
        key = (cam.width, cam.height)
        if key not in renderers:
            _free_orphans()
            try:
                renderers[key] = _new_renderer(scene.model, cam.height, cam.width)
            except Exception as e:  # no GL platform, no EGL device, ...
                import os

                from ..errors import TrailnavError

                raise TrailnavError(f"cannot create an OpenGL context for rendering (MUJOCO_GL="
                                    f"{os.environ.get('MUJOCO_GL', 'unset')}): {e}".splitlines()[0]) from None
        return renderers[key]

    def render(self, position, R_wc: np.ndarray, depth: bool = False, segmentation: bool = False,
               camera: CameraConfig | None = None) -> dict:
        """Render from a camera at ``position`` with world-from-camera rotation ``R_wc`` (columns: right, up,
        backward). Returns {"rgb": HxWx3 uint8, "depth": HxW float32 metres (inf = sky), "seg_class": HxW uint8,
        "seg_object": HxW int32}; depth/seg only when asked."""
        cam = camera or self.camera
        position = np.asarray(position, dtype=float)
        scene, data, renderers = self.chunk(position)
        m = scene.model
        bid = m.body(CAMERA_BODY).mocapid[0]
        data.mocap_pos[bid] = position
        data.mocap_quat[bid] = rot_to_quat(np.asarray(R_wc, dtype=float))
        m.cam_fovy[0] = cam.vfov_deg
        mujoco.mj_kinematics(m, data)
        mujoco.mj_camlight(m, data)
        self._cull(scene, position, np.asarray(R_wc, dtype=float), cam)
        r = self._renderer(scene, renderers, cam)
        out = {}
        r.update_scene(data, camera="cam")
        self._flags(r.scene, scene)
        out["rgb"] = r.render()
        trail_labels = segmentation and self.world is not None  # needs the depth, to find each pixel's ground point
        if depth or trail_labels:
            r.enable_depth_rendering()
            r.update_scene(data, camera="cam")
            self._flags(r.scene, scene)
            d = r.render().astype(np.float32)
            r.disable_depth_rendering()
            d[d >= 0.98 * self.opts.far_m] = np.inf
            if depth:
                out["depth"] = d
        if segmentation:
            r.enable_segmentation_rendering()
            r.update_scene(data, camera="cam")
            seg = r.render()
            r.disable_segmentation_rendering()
            gid = seg[..., 0]
            is_geom = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (gid >= 0)
            safe = np.where(is_geom, gid, 0)
            cls = np.where(is_geom, scene.geom_class[safe], 0).astype(np.uint8)
            if trail_labels:
                self._label_trail(cls, d, position, np.asarray(R_wc, dtype=float), cam)
            out["seg_class"] = cls
            out["seg_object"] = np.where(is_geom, scene.geom_object[safe], SKY_OBJECT).astype(np.int32)
        return out

    def shift_object(self, object_id: int, delta) -> None:
        """Move one object's geoms by ``delta`` in every scene built so far (scenes built later read the world,
        which ``world.shift_object`` has moved)."""
        d = np.asarray(delta, dtype=float)
        for scene, _, _ in self._chunks.values():
            idx = np.flatnonzero(scene.geom_object == int(object_id))
            scene.model.geom_pos[idx] += d
            scene.geom_centre[idx] += d
        if self._otree is not None:
            self._otree = cKDTree(np.array([o.position[:2] for o in self.world.objects]))

    def object_masks(self, position, R_wc: np.ndarray, object_ids, camera: CameraConfig | None = None
                     ) -> dict[int, np.ndarray]:
        """Each object's whole silhouette in this view, as if nothing else were there (HxW bool per id): one
        segmentation pass per object with every other geom hidden. Compared with ``render(...,
        segmentation=True)``'s ``seg_object`` at the same pose it gives how much of the object is occluded."""
        cam = camera or self.camera
        position = np.asarray(position, dtype=float)
        R_wc = np.asarray(R_wc, dtype=float)
        scene, data, renderers = self.chunk(position)
        m = scene.model
        bid = m.body(CAMERA_BODY).mocapid[0]
        data.mocap_pos[bid] = position
        data.mocap_quat[bid] = rot_to_quat(R_wc)
        m.cam_fovy[0] = cam.vfov_deg
        mujoco.mj_kinematics(m, data)
        mujoco.mj_camlight(m, data)
        self._cull(scene, position, R_wc, cam)
        shown = m.geom_rgba[:, 3].copy()
        r = self._renderer(scene, renderers, cam)
        masks = {}
        try:
            r.enable_segmentation_rendering()
            for oid in object_ids:
                m.geom_rgba[:, 3] = shown * (scene.geom_object == int(oid))
                r.update_scene(data, camera="cam")
                seg = r.render()
                is_geom = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (seg[..., 0] >= 0)
                masks[int(oid)] = is_geom & (scene.geom_object[np.where(is_geom, seg[..., 0], 0)] == int(oid))
        finally:
            r.disable_segmentation_rendering()
            m.geom_rgba[:, 3] = shown
        return masks

    def _label_trail(self, cls: np.ndarray, depth: np.ndarray, position, R_wc, cam: CameraConfig):
        """Relabel ground pixels that show the trail (in place). The trail is only painted into the ground
        textures, so it is found from geometry: each pixel's ground point (depth along the optical axis, back
        through the pinhole) tested against the trail's textured edge."""
        v, u = np.nonzero((cls == CLASS_ID["ground"]) & np.isfinite(depth))
        if not len(v):
            return
        K = cam.K
        z = depth[v, u]
        x = (u + 0.5 - K[0, 2]) / K[0, 0] * z  # camera frame: x right, y up, z backward
        y = -(v + 0.5 - K[1, 2]) / K[1, 1] * z
        xy = position[:2] + np.column_stack([x, y, -z]) @ R_wc[:2].T
        on = self._tiles.on_trail(xy)
        cls[v[on], u[on]] = CLASS_ID["trail"]

    def _cull(self, scene: ChunkScene, position, R_wc, cam: CameraConfig):
        """Hide geoms (alpha 0: MuJoCo skips them) whose bounding sphere is outside the view or beyond fog."""
        rel = scene.geom_centre - position
        fwd = -R_wc[:, 2]
        dist = np.linalg.norm(rel, axis=1)
        far = self.opts.far_m
        if scene.fog:
            far = min(far, self.world.look.fog_end_m + 5.0) if self.world is not None else far
        r = scene.geom_radius
        half_diag = math.radians(max(cam.hfov_deg, cam.vfov_deg) / 2) * 1.25
        cosang = np.einsum("ij,j->i", rel, fwd) / np.maximum(dist, 1e-9)
        ang = np.arccos(np.clip(cosang, -1, 1))
        slack = np.arcsin(np.clip(r / np.maximum(dist, 1e-9), 0, 1))
        limit = far if scene.geom_maxdist is None else np.minimum(far, scene.geom_maxdist)
        visible = (dist <= r) | ((dist - r <= limit) & (ang <= half_diag + slack))
        visible |= ~np.isfinite(r)
        scene.model.geom_rgba[:, 3] = visible.astype(np.float32)

    @staticmethod
    def _flags(vscene, scene):
        vscene.flags[mujoco.mjtRndFlag.mjRND_FOG] = scene.fog
        vscene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        vscene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        vscene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = True

    def close(self):
        """Free the GL contexts: here when called from the thread that rendered, else later by that thread."""
        renderers = [r for _, _, rs in self._chunks.values() for r in rs.values()]
        self._chunks.clear()
        if threading.get_ident() == self._thread:
            for r in renderers:
                close_renderer(r)
            _free_orphans()
        elif renderers:
            with _orphans_lock:
                _orphans.setdefault(self._thread, []).extend(renderers)

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass



