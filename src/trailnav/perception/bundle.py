"""A windowed bundle adjustment for the visual odometry: the last few keyframes' poses and the points they share,
refined together by scipy's sparse least squares on the reprojection error (soft-L1 loss, robust to
stray tracks).

The two oldest keyframes of the window stay fixed: they hold the odometry's frame and its scale, so the
adjustment sharpens the structure and the recent poses without letting the scale float.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix


def rotations(rvecs: np.ndarray) -> np.ndarray:
    """Rodrigues vectors (N x 3) -> rotation matrices (N x 3 x 3), vectorised."""
    theta = np.linalg.norm(rvecs, axis=1)
    small = theta < 1e-12
    k = rvecs / np.where(small, 1.0, theta)[:, None]
    K = np.zeros((len(rvecs), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    R = np.eye(3)[None] + s * K + (1 - c) * (K @ K)
    R[small] = np.eye(3)
    return R


def rvecs_of(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (N x 3 x 3) -> Rodrigues vectors (N x 3)."""
    import cv2

    return np.array([cv2.Rodrigues(r)[0].reshape(3) for r in R])


def adjust(K: np.ndarray, R: np.ndarray, t: np.ndarray, X: np.ndarray, obs_cam: np.ndarray, obs_pt: np.ndarray,
           obs_uv: np.ndarray, fixed: int = 2, max_nfev: int = 8, robust_px: float = 1.5
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Refine poses (R_cw N x 3 x 3, t_cw N x 3; the first ``fixed`` kept) and points X (M x 3) observed at
    ``obs_uv`` (pixels) by camera ``obs_cam`` of point ``obs_pt``. Returns (R, t, X) refined."""
    n_cam, n_pt = len(R), len(X)
    free = n_cam - fixed
    if free < 1 or n_pt < 3 or 2 * len(obs_uv) <= 6 * free + 3 * n_pt:
        return R, t, X
    r0 = rvecs_of(R[fixed:])
    # the unknowns are changes from the start (x = 0 there): the trust region then starts at a step of the
    # problem's own size, not of the points' distance from the origin (which had every early step rejected)
    base = np.concatenate([np.column_stack([r0, t[fixed:]]).ravel(), X.ravel()])
    x0 = np.zeros_like(base)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    R_fix, t_fix = R[:fixed], t[:fixed]

    def unpack(dx):
        x = base + dx
        p = x[:6 * free].reshape(free, 6)
        Rs = np.concatenate([R_fix, rotations(p[:, :3])])
        ts = np.concatenate([t_fix, p[:, 3:]])
        return Rs, ts, x[6 * free:].reshape(n_pt, 3)

    def residual(x):
        Rs, ts, P = unpack(x)
        Xc = np.einsum("nij,nj->ni", Rs[obs_cam], P[obs_pt]) + ts[obs_cam]
        z = np.where(Xc[:, 2] > 1e-6, Xc[:, 2], 1e-6)
        return np.column_stack([fx * Xc[:, 0] / z + cx - obs_uv[:, 0], fy * Xc[:, 1] / z + cy - obs_uv[:, 1]]).ravel()

    # which parameters each residual depends on: its camera's six (when free) and its point's three
    n = len(obs_uv)
    res_rows = np.arange(2 * n)
    obs_of_row = res_rows // 2
    moving = obs_cam[obs_of_row] >= fixed
    r_cam = np.repeat(res_rows[moving], 6)
    c_cam = (6 * (obs_cam[obs_of_row[moving]] - fixed))[:, None] + np.arange(6)
    r_pt = np.repeat(res_rows, 3)
    c_pt = (6 * free + 3 * obs_pt[obs_of_row])[:, None] + np.arange(3)
    rows = np.concatenate([r_cam, r_pt])
    cols = np.concatenate([c_cam.ravel(), c_pt.ravel()])
    A = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(2 * n, len(x0))).tocsr()
    # soft-L1 (a smooth Huber): scipy's "huber" had the trust region reject every early step here. LSMR's inner
    # iterations are capped at 25, which costs nothing in accuracy on validation worlds and bounds the time
    res = least_squares(residual, x0, jac_sparsity=A, loss="soft_l1", f_scale=robust_px, max_nfev=max_nfev,
                        x_scale="jac", method="trf", tr_options={"maxiter": 25})
    if not np.isfinite(res.x).all():
        return R, t, X
    return unpack(res.x)
