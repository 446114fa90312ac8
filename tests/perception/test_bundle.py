"""The windowed bundle adjustment: perturbed poses and points go back to reprojecting on their observations,
the fixed keyframes stay where they are, and Rodrigues vectors round-trip."""

import numpy as np

from trailnav.perception.bundle import adjust, rotations, rvecs_of

K = np.array([[277.0, 0, 160], [0, 277.0, 90], [0, 0, 1]])


def _project(R, t, X):
    Xc = X @ R.T + t
    return (Xc @ K.T)[:, :2] / Xc[:, 2:3]


def test_rodrigues_round_trip():
    rng = np.random.default_rng(0)
    r = rng.normal(scale=0.5, size=(20, 3))
    assert np.allclose(rvecs_of(rotations(r)), r, atol=1e-9)
    assert np.allclose(rotations(np.zeros((1, 3)))[0], np.eye(3))


def test_adjust_reduces_reprojection_error_and_keeps_the_fixed_frames():
    rng = np.random.default_rng(1)
    X = np.column_stack([rng.uniform(-3, 3, 150), rng.uniform(-1.5, 1.5, 150), rng.uniform(4, 12, 150)])
    n_cam = 6
    R = rotations(np.column_stack([np.zeros(n_cam), rng.normal(scale=0.02, size=n_cam), np.zeros(n_cam)]))
    t = np.column_stack([np.zeros(n_cam), np.zeros(n_cam), -0.3 * np.arange(n_cam)])  # walking forward
    cams = np.repeat(np.arange(n_cam), len(X))
    pts = np.tile(np.arange(len(X)), n_cam)
    uv = np.concatenate([_project(R[k], t[k], X) for k in range(n_cam)]) + rng.normal(scale=0.3, size=(len(cams), 2))
    Rn = R.copy()
    tn = t.copy()
    tn[2:] += rng.normal(scale=0.02, size=(n_cam - 2, 3))
    Xn = X + rng.normal(scale=0.05, size=X.shape)

    def err(Rs, ts, P):
        return np.sqrt(np.mean([np.sum((_project(Rs[k], ts[k], P[pts[cams == k]]) - uv[cams == k]) ** 2, axis=1).mean()
                                for k in range(n_cam)]))

    before = err(Rn, tn, Xn)
    R2, t2, X2 = adjust(K, Rn, tn, Xn, cams, pts, uv, max_nfev=20)
    assert err(R2, t2, X2) < 0.5 * before
    assert np.allclose(R2[:2], Rn[:2]) and np.allclose(t2[:2], tn[:2])  # the frame and the scale held
    assert np.abs(t2[2:] - t[2:]).max() < 0.03


def test_adjust_leaves_an_underdetermined_problem_alone():
    R = np.repeat(np.eye(3)[None], 3, 0)
    t = np.zeros((3, 3))
    X = np.array([[0.0, 0, 5], [1, 0, 5], [0, 1, 5]])
    out = adjust(K, R, t, X, np.array([0, 1]), np.array([0, 1]), np.zeros((2, 2)))
    assert out[0] is R and out[2] is X
