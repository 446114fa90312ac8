"""Rendering: determinism, camera geometry against the rendered image, metric depth, segmentation."""

import math

import numpy as np
import pytest

from trailnav.sim.camera import CameraConfig, camera_rotation, project
from trailnav.sim.render import WorldRenderer
from trailnav.sim.rigs import VIEW_YAW
from trailnav.sim.world import CLASS_ID, WorldConfig, generate_world

CAM = CameraConfig(width=160, height=90)


def _pose(world, s, yaw_offset=0.0, lateral=0.0, height=1.5, pitch_deg=12.0):
    p, yaw = world.trail.pose_at(s)
    normal = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    return p + lateral * normal + [0, 0, height], camera_rotation(yaw + yaw_offset, math.radians(pitch_deg))


def _ground_edge(world, out, pos, R, cam=CAM):
    """(mask of ground and trail pixels, their ground point's distance outside the trail edge: centre-line
    distance minus half-width, < 0 on the trail), back-projected from the rendered depth."""
    depth = out["depth"]
    K = cam.K
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    ok = np.isfinite(depth) & np.isin(out["seg_class"], [CLASS_ID["ground"], CLASS_ID["trail"]])
    x = (u[ok] + 0.5 - K[0, 2]) / K[0, 0] * depth[ok]
    y = -(v[ok] + 0.5 - K[1, 2]) / K[1, 1] * depth[ok]
    pts = pos + np.column_stack([x, y, -depth[ok]]) @ R.T
    d, s = world.trail.distance_field(pts[:, :2])
    return ok, d - np.interp(s, world.trail.s, world.trail.widths) / 2


def _trail_pixel_columns(world, out, pos, R, cam=CAM):
    """Columns of pixels whose back-projected ground point lies on the trail (from the rendered depth)."""
    ok, edge = _ground_edge(world, out, pos, R, cam)
    return np.mgrid[0:cam.height, 0:cam.width][1][ok][edge < -0.1]


def test_same_seed_identical_frames(tiny_world):
    w2 = generate_world(5, WorldConfig.preset("tiny", trail_kind="gentle"))
    pos, R = _pose(tiny_world, 8.0)
    a = WorldRenderer(tiny_world, CAM).render(pos, R)["rgb"]
    b = WorldRenderer(w2, CAM).render(pos, R)["rgb"]
    assert a.shape == (90, 160, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert a.std() > 10  # a real picture, not a blank frame


def test_lc_sees_trail_right_and_rc_left(tiny_world):
    r = WorldRenderer(tiny_world, CAM)
    means = {}
    for view in ("lc", "sc", "rc"):
        pos, R = _pose(tiny_world, 8.0, VIEW_YAW[view])
        out = r.render(pos, R, depth=True, segmentation=True)
        cols = _trail_pixel_columns(tiny_world, out, pos, R)
        assert len(cols) > 200
        means[view] = cols.mean()
        # The projected centre line 3-12 m ahead agrees with the rendered trail pixels.
        s_ahead = np.arange(11.0, 20.0, 0.5)
        pts = np.array([tiny_world.trail.pose_at(s)[0] for s in s_ahead])
        uv, dep = project(CAM.K, R, pos, pts)
        means[view + "_proj"] = uv[dep > 0, 0].mean()
    assert means["lc"] > CAM.width / 2 + 10 and means["lc_proj"] > CAM.width / 2
    assert means["rc"] < CAM.width / 2 - 10 and means["rc_proj"] < CAM.width / 2
    assert means["rc"] < means["sc"] < means["lc"]


def test_camera_shifted_left_sees_centre_line_to_its_right(tiny_world):
    r = WorldRenderer(tiny_world, CAM)
    pos, R = _pose(tiny_world, 8.0, lateral=1.2)
    out = r.render(pos, R, depth=True, segmentation=True)
    assert _trail_pixel_columns(tiny_world, out, pos, R).mean() > CAM.width / 2 + 5
    pos, R = _pose(tiny_world, 8.0, lateral=-1.2)
    out = r.render(pos, R, depth=True, segmentation=True)
    assert _trail_pixel_columns(tiny_world, out, pos, R).mean() < CAM.width / 2 - 5


def test_segmentation_labels_the_trail(tiny_world):
    # The trail is only painted into the ground textures; its pixels are labelled "trail" (they once all
    # came out "ground": class 2 never appeared), by the same ragged edge as the texture (+-0.3 m of noise).
    r = WorldRenderer(tiny_world, CAM)
    pos, R = _pose(tiny_world, 8.0, pitch_deg=25)
    out = r.render(pos, R, depth=True, segmentation=True)
    trail = out["seg_class"] == CLASS_ID["trail"]
    assert trail.mean() > 0.15 and (out["seg_class"] == CLASS_ID["ground"]).mean() > 0.02
    ok, edge = _ground_edge(tiny_world, out, pos, R)
    on = trail[ok]
    assert on[edge < -0.35].all() and not on[edge > 0.3].any()
    # Looking down the trail its pixels are under the camera, straddling the image centre.
    cols = np.nonzero(trail[-CAM.height // 4:])[1]
    assert abs(cols.mean() - CAM.width / 2) < CAM.width / 8
    # The labels do not depend on asking for depth, and trail pixels look different from the forest floor.
    again = r.render(pos, R, segmentation=True)
    assert np.array_equal(again["seg_class"], out["seg_class"])
    rgb = out["rgb"].astype(float)
    assert abs(rgb[trail].mean() - rgb[out["seg_class"] == CLASS_ID["ground"]].mean()) > 10


def test_depth_is_metric_on_flat_ground():
    r = WorldRenderer(None, CAM)
    h, pitch = 2.0, math.radians(30)
    out = r.render(np.array([0, 0, h]), camera_rotation(0.3, pitch), depth=True)
    centre = out["depth"][CAM.height // 2 - 1:CAM.height // 2 + 1, CAM.width // 2 - 1:CAM.width // 2 + 1].mean()
    assert centre == pytest.approx(h / math.sin(pitch), rel=0.02)
    assert np.isfinite(out["depth"]).all()  # the whole view is ground
    up = r.render(np.array([0, 0, h]), camera_rotation(0.3, math.radians(-10)), depth=True)["depth"]
    assert np.isinf(up[0]).all() and np.isfinite(up[-1]).all()  # sky (inf) above the horizon, ground below


def test_segmentation_separates_a_person():
    w = generate_world(8, WorldConfig.preset("tiny", people=1, tree_density=0.0, undergrowth_density=0.0,
                                             rock_density=0.0, branch_density=0.0))
    person = w.objects_of("person")[0]
    tp = w.trail.nearest(person.position[:2])
    # Stand 5 m back along the trail and look at the person.
    p, yaw = w.trail.pose_at(max(tp.s - 5.0, 0.0))
    pos = p + [0, 0, 1.5]
    d = person.position[:2] - pos[:2]
    R = camera_rotation(math.atan2(d[1], d[0]), math.radians(10))
    out = WorldRenderer(w, CAM).render(pos, R, segmentation=True)
    mask = out["seg_object"] == person.id
    assert mask.sum() > 30
    assert (out["seg_class"][mask] == CLASS_ID["person"]).all()
    assert (out["seg_class"] == CLASS_ID["ground"]).any()
    from trailnav.sim.labels import object_boxes

    boxes = object_boxes(out["seg_object"], out["seg_class"])
    assert [b["object"] for b in boxes] == [person.id] and boxes[0]["class"] == "person"
    ys, xs = np.nonzero(mask)
    b = boxes[0]
    assert (b["x"], b["y"], b["x"] + b["w"] - 1, b["y"] + b["h"] - 1) == (xs.min(), ys.min(), xs.max(), ys.max())
    assert b["h"] > b["w"]  # a standing figure


def test_long_trail_renders_in_chunks_with_nearby_objects():
    w = generate_world(12, WorldConfig(length_m=160, band_m=5, tree_density=0.02, undergrowth_density=0.1,
                                       rock_density=0.0, branch_density=0.0, people=1, trail_kind="straight"))
    person = w.objects_of("person")[0]
    s_person = w.trail.nearest(person.position[:2]).s
    r = WorldRenderer(w, CAM, chunk_m=40.0, single_chunk_max_m=0.0)
    pos, R = _pose(w, 1.0)
    r.render(pos, R)
    p, _ = w.trail.pose_at(max(s_person - 6.0, 0.0))
    d = person.position[:2] - p[:2]
    R2 = camera_rotation(math.atan2(d[1], d[0]), math.radians(10))
    out = r.render(p + [0, 0, 1.5], R2, segmentation=True)
    assert (out["seg_object"] == person.id).sum() > 20
    assert r.chunk_builds == (1 if s_person - 6.0 < 40.0 else 2)


def test_a_moved_object_is_seen_where_it_went():
    """WorldRenderer.shift_object (a person walking off the trail, flight.actors): the scene already built moves."""
    from trailnav.sim.world import shift_object

    w = generate_world(8, WorldConfig.preset("tiny", people=1, tree_density=0.0, undergrowth_density=0.0,
                                             rock_density=0.0, branch_density=0.0))
    person = w.objects_of("person")[0]
    tp = w.trail.nearest(person.position[:2])
    p, yaw = w.trail.pose_at(max(tp.s - 6.0, 0.0))
    pos = p + [0, 0, 1.5]
    d = person.position[:2] - pos[:2]
    R = camera_rotation(math.atan2(d[1], d[0]), math.radians(10))
    r = WorldRenderer(w, CAM)
    cols = np.nonzero(r.render(pos, R, segmentation=True)["seg_object"] == person.id)[1]
    right = np.array([math.sin(math.atan2(d[1], d[0])), -math.cos(math.atan2(d[1], d[0]))])  # the camera's right
    r.shift_object(person.id, shift_object(w, person, person.position[:2] + 1.0 * right))
    moved = np.nonzero(r.render(pos, R, segmentation=True)["seg_object"] == person.id)[1]
    r.close()
    assert len(cols) > 30 and len(moved) > 30
    assert moved.mean() > cols.mean() + 10  # 1 m to the right at 6 m: about 20 columns of 160


def test_renderers_share_their_threads_gl_context_and_closing_one_leaves_the_other_whole(tiny_world):
    """mujoco.Renderer makes and destroys a GL context of its own each time; on a CPU's EGL (llvmpipe) that churn
    corrupts the heap now and then. WorldRenderer's renderers share one context per thread, which outlives them."""
    pos, R = _pose(tiny_world, 8.0)
    keep, drop = WorldRenderer(tiny_world, CAM), WorldRenderer(tiny_world, CAM)
    before = keep.render(pos, R)["rgb"]
    drop.render(pos, R)

    def context(r):
        (renderer,) = [x for _, _, rs in r._chunks.values() for x in rs.values()]
        return renderer._gl_context._context

    assert context(keep) is context(drop)
    shared = context(drop)
    drop.close()
    assert np.array_equal(keep.render(pos, R)["rgb"], before)
    assert context(keep) is shared
    again = WorldRenderer(tiny_world, CAM)
    assert np.array_equal(again.render(pos, R)["rgb"], before) and context(again) is shared
    keep.close()
    again.close()


def test_a_renderer_dropped_in_another_thread_is_freed_by_its_own(tiny_world):
    """A garbage collection may run a renderer's __del__ in any thread (the video writer's, the inference
    pool's); its GL contexts belong to the thread that made them, which frees them at its next renderer."""
    import threading

    from trailnav.sim import render

    pos, R = _pose(tiny_world, 8.0)
    r = WorldRenderer(tiny_world, CAM)
    r.render(pos, R)
    t = threading.Thread(target=r.close)
    t.start()
    t.join()
    me = threading.get_ident()
    assert len(render._orphans.get(me, [])) == 1  # not freed by the other thread
    other = WorldRenderer(tiny_world, CAM)
    other.render(pos, R)  # this thread's next renderer frees it
    assert me not in render._orphans
    other.close()


@pytest.mark.parametrize("kind", ["trunk", "crate"])
def test_a_placed_obstacle_is_one_segmented_object_with_texture_to_track(kind):
    """A fallen trunk (bark) and stacked crates (planks) show grain, not flat paint: the odometry needs corners on
    them; each is still one object of class obstacle."""
    import cv2

    w = generate_world(8, WorldConfig.preset("tiny", tree_density=0.0, undergrowth_density=0.0, rock_density=0.0,
                                             branch_density=0.0, placed=((kind, 12.0, 0.0, "across"),)))
    obstacle = w.objects_of("obstacle")[-1]
    cam = CameraConfig(width=320, height=180)
    pos, R = _pose(w, 8.0, pitch_deg=0.0 if kind == "trunk" else 10.0)
    out = WorldRenderer(w, cam).render(pos, R, segmentation=True)
    mask = out["seg_object"] == obstacle.id
    assert mask.sum() > 2000
    assert (out["seg_class"][mask] == CLASS_ID["obstacle"]).all()
    grey = cv2.cvtColor(out["rgb"], cv2.COLOR_RGB2GRAY)
    inner = cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    corners = cv2.goodFeaturesToTrack(grey, 400, 0.005, 5, mask=inner.astype(np.uint8))
    assert corners is not None and len(corners) >= 20  # a flat-coloured primitive gives next to none
