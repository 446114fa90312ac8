"""Monocular visual odometry on the forward camera: a camera pose per frame and metric-free depth for the points it
tracks (the paper's DSO role, section IV-C; redtail never released it).

A feature-based pipeline built from OpenCV's routines (no GPL code):

- **tracking**: Shi-Tomasi corners (``goodFeaturesToTrack``) tracked frame to frame by pyramidal Lucas-Kanade
  (``calcOpticalFlowPyrLK``);
- **initialisation**: corners tracked from a first keyframe until their median flow gives enough parallax; then
  the essential matrix (``findEssentialMat``, RANSAC) and ``recoverPose`` give the relative pose with a unit
  baseline. Over a ground-dominated view that has a twin (planar) solution, so the start waits until a homography
  explains clearly fewer corners than the essential matrix, two successive solutions agree in direction and the
  rays are ``init_parallax_deg`` apart; the inliers are then triangulated. That fixes the odometry's world frame
  (the first keyframe's camera) and its arbitrary scale;
- **pose**: every frame, ``solvePnPRansac`` on the tracked map points (the previous pose as the guess), refined
  by Levenberg-Marquardt on the inliers;
- **map**: corners not yet in the map are tracked from where they were first seen; each becomes a map point once
  its two rays (first sighting, now) are ``min_parallax_deg`` apart (midpoint triangulation, kept only in front of
  both cameras and reprojecting within ``max_reproj_px``). New corners are detected where tracks have thinned
  (a keyframe). The depth reported for a map point is triangulated again from its first sighting to the current
  frame when those rays are wider apart (sharper); tracking keeps the map as it was made;
- **bundle adjustment**: every ``ba_every`` frames the frame joins a window of ``ba_window`` keyframes, and their
  poses and the map points seen from two or more of them are refined together on the reprojection error
  (``perception.bundle``: scipy's sparse least squares, soft-L1 loss; the two oldest keyframes fixed, so the scale
  does not float);
- **re-initialisation**: when PnP finds too few inliers (a fast yaw turn, low texture, a black or jumping
  frame), the map is dropped and initialisation starts again; the result says so (``status``, ``reinits``), and
  the pose frame changes, so whoever aligns it to the vehicle (``perception.scale``) starts again too.

Frames are processed at ``OdometryConfig.width`` (the flight camera's 320 px by default). Poses are
camera-to-world in OpenCV's camera convention (x right, y down, z forward) in the odometry's own frame and units.
Nothing blocks: each ``process`` call costs one frame's tracking (and a keyframe's triangulation now and then).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..errors import BadInputError

INITIALISING, TRACKING, LOST, FROZEN = "initialising", "tracking", "lost", "frozen"


@dataclass
class OdometryConfig:
    width: int = 320  # processing width (frames are resized to it, keeping their aspect)
    max_features: int = 500  # corners detected at a keyframe
    min_inliers: int = 20  # fewer PnP inliers -> lost (re-initialise)
    feature_quality: float = 0.005
    feature_distance_px: int = 7
    init_parallax_px: float = 10.0  # median corner flow that starts initialisation
    min_parallax_deg: float = 2.0  # a candidate corner becomes a map point once its two rays are this far apart
    init_parallax_deg: float = 2.0  # initialise once the median ray angle of the essential matrix's inliers is this
    init_every: int = 3  # a two-view start is tried on every this-many frames (RANSAC twice: costly)
    init_agree_deg: float = 8.0  # two successive two-view translation directions agree this well to start
    init_max_homography_ratio: float = 0.5  # ... and a homography fits at most this share of the E inliers
    redetect_every: int = 5  # look for new corners at most every this many frames (when tracks run low)
    ransac_px: float = 1.5
    max_reproj_px: float = 2.5
    lk_window: int = 21
    lk_levels: int = 3
    forward_backward_px: float = 1.0  # a track whose backward track misses its start by more is dropped
    max_map_points: int = 1500
    ba_every: int = 6  # frames between bundle-adjustment keyframes (0: no bundle adjustment)
    ba_window: int = 6  # keyframes in the adjusted window (the two oldest fixed: frame and scale)
    ba_iterations: int = 8

    def validate(self) -> "OdometryConfig":
        if not 64 <= self.width <= 2048:
            raise BadInputError(f"odometry width {self.width} must be 64..2048 pixels")
        if self.max_features < 50 or self.min_inliers < 8:
            raise BadInputError("odometry needs max_features >= 50 and min_inliers >= 8")
        return self


@dataclass(frozen=True)
class OdometryResult:
    """What one frame gave. ``R_wc``/``position`` are the camera's pose in the odometry frame (OpenCV camera axes,
    arbitrary units) when ``ok``; ``points_cam`` the tracked map points in this camera's frame (same units),
    ``pixels`` where they are in the frame (processing resolution scaled back to the input's)."""

    t: float
    status: str  # initialising | tracking | lost | frozen
    ok: bool
    R_wc: np.ndarray | None = None
    position: np.ndarray | None = None
    points_cam: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    keyframe: bool = False
    inliers: int = 0
    reinits: int = 0
    epoch: int = 0  # increases at each (re-)initialisation: poses of different epochs are in different frames
    note: str = ""


def pinhole_K(width: int, height: int, hfov_deg: float) -> np.ndarray:
    """Intrinsics of an undistorted camera from its horizontal field of view (principal point at the centre)."""
    if not 20.0 <= hfov_deg <= 160.0:
        raise BadInputError(f"camera field of view {hfov_deg} deg must be between 20 and 160")
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])


def gray_frame(image: np.ndarray, encoding: str = "rgb8", width: int = 320) -> tuple[np.ndarray, float]:
    """A uint8 camera frame -> (grey image ``width`` wide, scale factor processing/input)."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise BadInputError(f"odometry needs a uint8 HxW or HxWxC frame, got "
                            f"{getattr(image, 'dtype', type(image).__name__)} {getattr(image, 'shape', '')}")
    if image.ndim == 3:
        code = {"rgb8": cv2.COLOR_RGB2GRAY, "bgr8": cv2.COLOR_BGR2GRAY, "bgra8": cv2.COLOR_BGRA2GRAY}.get(encoding)
        if code is None:
            raise BadInputError(f"unsupported image encoding {encoding!r}")
        image = cv2.cvtColor(image, code)
    scale = width / image.shape[1]
    if abs(scale - 1.0) > 1e-6:
        image = cv2.resize(image, (width, max(8, round(image.shape[0] * scale))), interpolation=cv2.INTER_AREA)
    return image, scale


class VisualOdometry:
    """Monocular VO (module docstring). ``process(t, frame_image, K)`` once per camera frame."""

    def __init__(self, config: OdometryConfig | None = None):
        self.cfg = (config or OdometryConfig()).validate()
        self.reinits = -1  # the first initialisation is not a re-initialisation
        self.epoch = 0
        self.frames = 0
        self.keyframes = 0
        self._reset()

    # ------------------------------------------------------------------ state
    def _reset(self) -> None:
        self.status = INITIALISING
        self._prev: np.ndarray | None = None
        self._map = np.zeros((0, 3))  # map points (odometry frame)
        self._map_px = np.zeros((0, 2), np.float32)  # where each map point is in the previous frame
        self._map_id = np.zeros(0, np.int64)  # each map point's id, for the bundle adjustment's observations
        self._next_id = 0
        self._window: deque = deque(maxlen=max(self.cfg.ba_window, 3))  # keyframes: (R_cw, t_cw, ids, pixels)
        self._since_ba = 0
        # Each map point's first sighting (pixel, R_cw, t_cw) and the cosine of the angle between the rays it was
        # triangulated from. Poses come from the map as triangulated; the depth reported is the point triangulated
        # again from its first sighting to the current frame when those rays are wider apart (a longer baseline,
        # a sharper depth), which never feeds back into tracking.
        self._m_first = np.zeros((0, 2), np.float32)
        self._m_R = np.zeros((0, 3, 3))
        self._m_t = np.zeros((0, 3))
        self._m_cos = np.zeros(0)
        # Candidate corners, not yet triangulated: where each is in the previous frame, where it was first seen
        # and the pose it was first seen from (each becomes a map point once its rays are far enough apart).
        self._cand_px = np.zeros((0, 2), np.float32)
        self._cand_first = np.zeros((0, 2), np.float32)
        self._cand_R = np.zeros((0, 3, 3))  # R_cw of the first sighting
        self._cand_t = np.zeros((0, 3))  # t_cw of the first sighting
        self._pose: tuple[np.ndarray, np.ndarray] | None = None  # (R_cw, t_cw) of the previous frame
        self._since_detect = 0
        self._init_direction: np.ndarray | None = None
        self._init_tries = -1
        self._Ks: np.ndarray | None = None
        self._last_cos = np.zeros(0)
        self.reinits += 1
        self.epoch += 1

    @staticmethod
    def _scaled_K(K: np.ndarray, scale: float) -> np.ndarray:
        Ks = np.asarray(K, dtype=np.float64).copy()
        Ks[:2] *= scale
        return Ks

    def _detect(self, gray: np.ndarray, avoid: np.ndarray, count: int) -> np.ndarray:
        if count <= 0:
            return np.zeros((0, 2), np.float32)
        mask = np.full(gray.shape, 255, np.uint8)
        for x, y in avoid.astype(int):
            cv2.circle(mask, (int(x), int(y)), self.cfg.feature_distance_px, 0, -1)
        pts = cv2.goodFeaturesToTrack(gray, count, self.cfg.feature_quality, self.cfg.feature_distance_px,
                                      mask=mask, blockSize=5)
        return np.zeros((0, 2), np.float32) if pts is None else pts.reshape(-1, 2).astype(np.float32)

    def _track(self, gray: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pyramidal LK from the previous frame, with a forward-backward check."""
        if not len(pts):
            return pts, np.zeros(0, bool)
        w = self.cfg.lk_window
        kw = dict(winSize=(w, w), maxLevel=self.cfg.lk_levels,
                  criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03))
        p0 = pts.reshape(-1, 1, 2)
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(self._prev, gray, p0, None, **kw)
        ok = st.reshape(-1) == 1
        if self.cfg.forward_backward_px > 0:
            back, st2, _ = cv2.calcOpticalFlowPyrLK(gray, self._prev, nxt, None, **kw)
            ok &= (st2.reshape(-1) == 1) & (np.linalg.norm((back - p0).reshape(-1, 2), axis=1)
                                             < self.cfg.forward_backward_px)
        nxt = nxt.reshape(-1, 2)
        h, wd = gray.shape
        ok &= (nxt[:, 0] >= 0) & (nxt[:, 0] < wd) & (nxt[:, 1] >= 0) & (nxt[:, 1] < h)
        return nxt, ok

    # ------------------------------------------------------------------ one frame
    def process(self, t: float, image: np.ndarray, K: np.ndarray, encoding: str = "rgb8") -> OdometryResult:
        gray, scale = gray_frame(image, encoding, self.cfg.width)
        Ks = self._scaled_K(K, scale)
        self._Ks = Ks
        self.frames += 1
        if self._prev is not None and self._prev.shape != gray.shape:
            self._reset()
            return self._result(t, scale, note="frame size changed: re-initialising")
        if self._prev is not None and np.array_equal(self._prev, gray):
            return OdometryResult(t=t, status=FROZEN, ok=False, reinits=self.reinits, epoch=self.epoch,
                                  note="frame identical to the last one (frozen camera)")
        if float(gray.std()) < 2.0:  # black, white or flat: nothing to track
            if self.status != INITIALISING or len(self._cand_px):
                self._reset()
            return OdometryResult(t=t, status=LOST, ok=False, reinits=self.reinits, epoch=self.epoch,
                                  note="no texture in the frame (black or washed out)")
        if self._prev is None:
            self._first_keyframe(gray)
            return self._result(t, scale, note="waiting for parallax")
        if self.status == INITIALISING:
            return self._initialise(t, gray, Ks, scale)
        return self._track_frame(t, gray, Ks, scale)

    def _first_keyframe(self, gray) -> None:
        new = self._detect(gray, np.zeros((0, 2), np.float32), self.cfg.max_features)
        self._cand_px, self._cand_first = new.copy(), new.copy()
        self._prev = gray

    def _initialise(self, t, gray, Ks, scale) -> OdometryResult:
        nxt, ok = self._track(gray, self._cand_px)
        self._cand_px, self._cand_first = nxt[ok], self._cand_first[ok]
        self._prev = gray
        if len(self._cand_px) < 2 * self.cfg.min_inliers:
            self._first_keyframe(gray)
            return self._result(t, scale, note="too few corners to initialise; new first keyframe")
        flow = np.linalg.norm(self._cand_px - self._cand_first, axis=1)
        if float(np.median(flow)) < self.cfg.init_parallax_px:
            return self._result(t, scale, note="waiting for parallax")
        self._init_tries += 1
        if self._init_tries % self.cfg.init_every:
            return self._result(t, scale, note="waiting for parallax")
        E, mask = cv2.findEssentialMat(self._cand_first, self._cand_px, Ks, cv2.RANSAC, 0.999, self.cfg.ransac_px)
        if E is None or E.shape != (3, 3):
            self._first_keyframe(gray)
            return self._result(t, scale, note="no essential matrix; new first keyframe")
        _, R, tv, mask = cv2.recoverPose(E, self._cand_first, self._cand_px, Ks, mask=mask)
        inl = mask.reshape(-1) > 0
        # Over a ground-dominated view with a short baseline the essential matrix has a twin solution (the
        # planar ambiguity) that is just as consistent and can win: start only when a homography explains
        # clearly fewer corners than the essential matrix does, and two successive solutions agree.
        direction = tv.reshape(3) / max(float(np.linalg.norm(tv)), 1e-12)
        previous, self._init_direction = self._init_direction, direction
        _, hmask = cv2.findHomography(self._cand_first, self._cand_px, cv2.RANSAC, self.cfg.ransac_px)
        h_ratio = (0.0 if hmask is None else float(hmask.sum())) / max(int(inl.sum()), 1)
        if previous is None or float(previous @ direction) < math.cos(math.radians(self.cfg.init_agree_deg)) \
                or h_ratio > self.cfg.init_max_homography_ratio:
            return self._result(t, scale, note="waiting for an unambiguous two-view start")
        n = int(inl.sum())
        pose0 = (np.repeat(np.eye(3)[None], n, 0), np.zeros((n, 3)))
        pose1 = (R, tv.reshape(3))
        pts, good = self._triangulate(Ks, pose0, pose1, self._cand_first[inl], self._cand_px[inl])
        if self._median_parallax_deg(pose1, self._cand_first[inl], self._cand_px[inl], Ks) < \
                self.cfg.init_parallax_deg or good.sum() < 2 * self.cfg.min_inliers:
            # pure rotation or too little baseline: keep waiting (the first keyframe stays while corners last)
            return self._result(t, scale, note="not enough parallax for a map yet")
        self._map, self._map_px = pts[good], self._cand_px[inl][good]
        self._map_id = self._new_ids(len(self._map))
        self._m_first, self._m_R, self._m_t = self._cand_first[inl][good], pose0[0][good], pose0[1][good]
        self._m_cos = self._last_cos[good]
        self._pose = pose1
        keep = np.ones(len(self._cand_px), bool)
        keep[np.flatnonzero(inl)[good]] = False  # promoted to the map
        self._cand_px, self._cand_first = self._cand_px[keep], self._cand_first[keep]
        self._cand_R = np.repeat(np.eye(3)[None], len(self._cand_px), 0)
        self._cand_t = np.zeros((len(self._cand_px), 3))
        self.status = TRACKING
        self.keyframes += 1
        self._replenish(gray, force=True)
        return self._result(t, scale, keyframe=True, inliers=int(good.sum()), note="initialised")

    @staticmethod
    def _median_parallax_deg(pose1, px0, px1, Ks) -> float:
        """Median angle between the rays of matched pixels from the origin camera and ``pose1`` (rotation
        removed): how much depth a two-view map made now would have."""
        Kinv = np.linalg.inv(Ks)
        r0 = np.column_stack([px0, np.ones(len(px0))]) @ Kinv.T
        r1 = (np.column_stack([px1, np.ones(len(px1))]) @ Kinv.T) @ pose1[0]  # into the first camera's axes
        cos = np.einsum("ij,ij->i", r0, r1) / (np.linalg.norm(r0, axis=1) * np.linalg.norm(r1, axis=1))
        return float(np.degrees(np.median(np.arccos(np.clip(cos, -1.0, 1.0)))))

    def _triangulate(self, Ks, first, pose_b, px_a, px_b) -> tuple[np.ndarray, np.ndarray]:
        """Points (odometry frame) seen at ``px_a`` from per-point poses ``first`` = (N R_cw, N t_cw) and at
        ``px_b`` from ``pose_b`` (midpoint of the two rays), and which of them to keep: in front of both cameras,
        reprojecting within ``max_reproj_px`` in both, rays at least ``min_parallax_deg`` apart."""
        n = len(px_a)
        if not n:
            return np.zeros((0, 3)), np.zeros(0, bool)
        Kinv = np.linalg.inv(Ks)
        Ra, ta = first
        Rb, tb = pose_b
        ra = np.column_stack([px_a, np.ones(n)]) @ Kinv.T  # camera-frame rays
        rb = np.column_stack([px_b, np.ones(n)]) @ Kinv.T
        da = np.einsum("nji,nj->ni", Ra, ra)  # world rays (R_wc = R_cw^T)
        db = rb @ Rb  # R_wc rb
        ca = -np.einsum("nji,nj->ni", Ra, ta)
        cb = -Rb.T @ tb
        da /= np.linalg.norm(da, axis=1, keepdims=True)
        db /= np.linalg.norm(db, axis=1, keepdims=True)
        w0 = ca - cb
        b = np.einsum("ij,ij->i", da, db)
        d, e = np.einsum("ij,ij->i", da, w0), np.einsum("ij,ij->i", db, w0)
        denom = 1.0 - b * b
        good = denom > 1e-9
        denom = np.where(good, denom, 1.0)
        sa, sb = (b * e - d) / denom, (e - b * d) / denom  # distances along each ray
        X = 0.5 * ((ca + sa[:, None] * da) + (cb + sb[:, None] * db))
        good &= (sa > 0) & (sb > 0) & (b < math.cos(math.radians(self.cfg.min_parallax_deg)))
        for Xc, px in ((np.einsum("nij,nj->ni", Ra, X) + ta, px_a), (X @ Rb.T + tb, px_b)):
            z = np.where(Xc[:, 2] > 1e-9, Xc[:, 2], 1.0)
            proj = (Xc @ Ks.T)[:, :2] / z[:, None]
            good &= (Xc[:, 2] > 1e-9) & (np.linalg.norm(proj - px, axis=1) < self.cfg.max_reproj_px)
        self._last_cos = b  # the rays' angle per point, for whoever keeps the points
        return X, good

    def _track_frame(self, t, gray, Ks, scale) -> OdometryResult:
        n_map = len(self._map_px)
        nxt, ok = self._track(gray, np.concatenate([self._map_px, self._cand_px]))
        map_ok, cand_ok = ok[:n_map], ok[n_map:]
        self._prev = gray
        obj, img = self._map[map_ok], nxt[:n_map][map_ok]
        self._map_id = self._map_id[map_ok]
        self._keep_map(map_ok)
        self._cand_px, self._cand_first = nxt[n_map:][cand_ok], self._cand_first[cand_ok]
        self._cand_R, self._cand_t = self._cand_R[cand_ok], self._cand_t[cand_ok]
        if len(obj) < self.cfg.min_inliers:
            return self._lose(t, scale, f"{len(obj)} map points tracked")
        R_prev, t_prev = self._pose
        rvec0, _ = cv2.Rodrigues(R_prev)
        good, rvec, tvec, inl = cv2.solvePnPRansac(obj, img.astype(np.float64), Ks, None, rvec=rvec0.copy(),
                                                   tvec=t_prev.reshape(3, 1).copy(), useExtrinsicGuess=True,
                                                   iterationsCount=60, reprojectionError=self.cfg.ransac_px * 1.5,
                                                   confidence=0.99, flags=cv2.SOLVEPNP_ITERATIVE)
        if not good or inl is None or len(inl) < self.cfg.min_inliers:
            return self._lose(t, scale, f"pose from {0 if inl is None else len(inl)} inliers")
        inl = inl.reshape(-1)
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl].astype(np.float64), Ks, None, rvec, tvec)
        R, _ = cv2.Rodrigues(rvec)
        tv = tvec.reshape(3)
        if not (np.isfinite(R).all() and np.isfinite(tv).all()):
            return self._lose(t, scale, "pose not finite")
        self._pose = (R, tv)
        self._map, self._map_px = obj[inl], img[inl]
        self._map_id = self._map_id[inl]
        self._keep_map(inl)
        self._promote(Ks)
        self._bundle_adjust(Ks)
        keyframe = self._replenish(gray)
        return self._result(t, scale, keyframe=keyframe, inliers=len(inl))

    def _new_ids(self, n: int) -> np.ndarray:
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        return ids

    def _bundle_adjust(self, Ks) -> None:
        """Every ``ba_every`` frames: this frame joins the keyframe window, and the window's poses and the map
        points seen from at least two of its keyframes are adjusted together (``perception.bundle``)."""
        if not self.cfg.ba_every:
            return
        self._since_ba += 1
        if self._since_ba < self.cfg.ba_every:
            return
        self._since_ba = 0
        R_cw, t_cw = self._pose
        self._window.append((R_cw.copy(), t_cw.copy(), self._map_id.copy(), self._map_px.astype(np.float64)))
        if len(self._window) < 3:
            return
        from .bundle import adjust

        where = {int(i): j for j, i in enumerate(self._map_id)}
        cams, pts, uvs = [], [], []
        seen: dict[int, int] = {}
        for k, (_, _, ids, px) in enumerate(self._window):
            for i, uv in zip(ids, px):
                j = where.get(int(i))
                if j is not None:
                    cams.append(k)
                    pts.append(j)
                    uvs.append(uv)
                    seen[j] = seen.get(j, 0) + 1
        shared = np.array(sorted(j for j, n in seen.items() if n >= 2), dtype=np.int64)
        if len(shared) < 3 * self.cfg.min_inliers // 2:
            return
        column = -np.ones(len(self._map), np.int64)
        column[shared] = np.arange(len(shared))
        cams, pts, uvs = np.array(cams), column[np.array(pts)], np.array(uvs)
        use = pts >= 0
        R = np.array([w[0] for w in self._window])
        t = np.array([w[1] for w in self._window])
        R2, t2, X = adjust(Ks, R, t, self._map[shared], cams[use], pts[use], uvs[use],
                           max_nfev=self.cfg.ba_iterations)
        self._map[shared] = X
        for k in range(len(self._window)):
            _, _, ids, px = self._window[k]
            self._window[k] = (R2[k], t2[k], ids, px)
        self._pose = (R2[-1], t2[-1])

    def _keep_map(self, keep) -> None:
        self._m_first, self._m_R, self._m_t = self._m_first[keep], self._m_R[keep], self._m_t[keep]
        self._m_cos = self._m_cos[keep]

    def _promote(self, Ks) -> None:
        """Candidates whose rays have opened far enough become map points."""
        if not len(self._cand_px):
            return
        pts, good = self._triangulate(Ks, (self._cand_R, self._cand_t), self._pose, self._cand_first,
                                      self._cand_px)
        if not good.any():
            return
        cap = -self.cfg.max_map_points
        self._map = np.concatenate([self._map, pts[good]])[cap:]
        self._map_px = np.concatenate([self._map_px, self._cand_px[good]])[cap:]
        self._map_id = np.concatenate([self._map_id, self._new_ids(int(good.sum()))])[cap:]
        self._m_first = np.concatenate([self._m_first, self._cand_first[good]])[cap:]
        self._m_R = np.concatenate([self._m_R, self._cand_R[good]])[cap:]
        self._m_t = np.concatenate([self._m_t, self._cand_t[good]])[cap:]
        self._m_cos = np.concatenate([self._m_cos, self._last_cos[good]])[cap:]
        keep = ~good
        self._cand_px, self._cand_first = self._cand_px[keep], self._cand_first[keep]
        self._cand_R, self._cand_t = self._cand_R[keep], self._cand_t[keep]

    def _replenish(self, gray, force: bool = False) -> bool:
        """New corners where tracks have thinned out (a keyframe), at most every ``redetect_every`` frames."""
        self._since_detect += 1
        have = len(self._map_px) + len(self._cand_px)
        if not force and (self._since_detect < self.cfg.redetect_every or have > 0.8 * self.cfg.max_features):
            return False
        new = self._detect(gray, np.concatenate([self._map_px, self._cand_px]), self.cfg.max_features - have)
        R, tv = self._pose
        self._cand_px = np.concatenate([self._cand_px, new])
        self._cand_first = np.concatenate([self._cand_first, new])
        self._cand_R = np.concatenate([self._cand_R, np.repeat(R[None], len(new), 0)])
        self._cand_t = np.concatenate([self._cand_t, np.repeat(tv[None], len(new), 0)])
        self._since_detect = 0
        self.keyframes += 1
        return True

    def _lose(self, t, scale, why: str) -> OdometryResult:
        self._reset()
        return OdometryResult(t=t, status=LOST, ok=False, reinits=self.reinits, epoch=self.epoch,
                              note=f"tracking lost ({why}): re-initialising")

    def _result(self, t, scale, keyframe=False, inliers=0, note="") -> OdometryResult:
        if self.status != TRACKING or self._pose is None:
            return OdometryResult(t=t, status=self.status, ok=False, reinits=self.reinits, epoch=self.epoch,
                                  note=note)
        R_cw, t_cw = self._pose
        R_wc = R_cw.T
        pos = -R_wc @ t_cw
        pts = self._map
        if self._Ks is not None and len(pts):
            X, good = self._triangulate(self._Ks, (self._m_R, self._m_t), self._pose, self._m_first, self._map_px)
            wider = good & (self._last_cos < self._m_cos)
            pts = np.where(wider[:, None], X, pts)
        pts_cam = pts @ R_cw.T + t_cw
        front = pts_cam[:, 2] > 0
        return OdometryResult(t=t, status=TRACKING, ok=True, R_wc=R_wc, position=pos, points_cam=pts_cam[front],
                              pixels=self._map_px[front] / scale, keyframe=keyframe, inliers=inliers,
                              reinits=self.reinits, epoch=self.epoch, note=note)
