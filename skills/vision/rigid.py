"""Rigid 3D registration: weighted Kabsch inside a seeded, vectorised RANSAC.

``ransac_rigid(A, B)`` finds T with B ≈ T·A. All hypotheses are fitted in one batched SVD and scored in one array
operation (one GEMM), so a full run on 4000 points takes ~1.5 ms on one thread. A failed fit returns T = identity with
``success=False`` and a reason: callers must not move on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from robots.errors import CompservoError

# A sample is degenerate when its second singular value is this small relative to the first (for exact data the
# ratio is (s2/s1)^2 of the point spread, so 1e-3 rejects triangles thinner than ~3% of their length): the
# rotation about the sample's long axis is then undetermined.
_DEGENERATE_RATIO = 1e-3

# OpenBLAS threads a GEMM above ~2.6e5 multiply-adds; on a small (2-core, shared) machine waking those threads was
# measured at ~16 ms for a 0.1 ms product. The scoring GEMM is therefore issued in column chunks below that size.
_GEMM_CHUNK_MACS = 200_000


@dataclass(frozen=True)
class RigidFit:
    T: np.ndarray            # (4, 4) float64, B ≈ T·A; identity when success is False
    success: bool
    reason: str              # "" on success, otherwise why the fit must not be used
    n_points: int            # finite correspondences considered
    n_inliers: int
    inlier_ratio: float
    rmse: float              # of the inliers under T (metres); nan when there are none
    iterations: int = 0      # hypotheses drawn
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool), repr=False)  # (len(A),) bool


def _as_points(X: np.ndarray, label: str) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3:
        raise CompservoError(f"rigid fit: {label} must be an (N, 3) array, got {X.shape}")
    return X


def _rotation_from_svd(U: np.ndarray, Vt: np.ndarray) -> np.ndarray:
    """Proper rotations R = V D Uᵀ maximising trace(R H) for H = U S Vᵀ (batched over leading axes)."""
    V = np.swapaxes(Vt, -1, -2).copy()
    Ut = np.swapaxes(U, -1, -2)
    # Flip the weakest axis when V Uᵀ would be a reflection (noisy or planar data), which keeps det(R) = +1.
    d = np.sign(np.linalg.det(V @ Ut))
    V[..., :, 2] *= np.where(d == 0, 1.0, d)[..., None]
    return V @ Ut


def _kabsch_masked(Ac: np.ndarray, Bc: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of the Kabsch fit over the columns of (3, n) centred points where the 0/1 weights ``w`` are 1.

    Weighting instead of selecting columns keeps every step a contiguous matrix product (the refit hot path).
    """
    m = w.sum()
    ca, cb = (Ac @ w) / m, (Bc @ w) / m
    H = (Ac * w) @ Bc.T - m * np.outer(ca, cb)
    U, _, Vt = np.linalg.svd(H)
    R = _rotation_from_svd(U, Vt)
    return R, cb - R @ ca


def kabsch(A: np.ndarray, B: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Least-squares rigid transform T (4x4, det R = +1) with B ≈ T·A, optionally weighted per point."""
    A, B = _as_points(A, "A"), _as_points(B, "B")
    if A.shape != B.shape:
        raise CompservoError(f"kabsch: A has {A.shape[0]} points but B has {B.shape[0]}")
    if A.shape[0] < 3:
        raise CompservoError(f"kabsch needs at least 3 point pairs, got {A.shape[0]}")
    if weights is None:
        w = np.full(A.shape[0], 1.0 / A.shape[0])
    else:
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if w.shape[0] != A.shape[0] or np.any(~np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise CompservoError("kabsch: weights must be N finite non-negative values with a positive sum")
        w = w / w.sum()
    ca, cb = w @ A, w @ B
    H = (A - ca).T @ ((B - cb) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    R = _rotation_from_svd(U, Vt)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cb - R @ ca
    return T


def ransac_iterations(confidence: float, outlier_ratio: float, sample_size: int) -> int:
    """Draws needed to see one all-inlier sample with probability ``confidence``: log(1-p) / log(1-(1-e)^s)."""
    good = (1.0 - outlier_ratio) ** sample_size
    if good >= 1.0:
        return 1
    return max(1, math.ceil(math.log(1.0 - confidence) / math.log(1.0 - good)))


def _failed(reason: str, n: int, n_in: int, rmse: float, iters: int, inliers: np.ndarray) -> RigidFit:
    return RigidFit(np.eye(4), False, reason, n, n_in, n_in / n if n else 0.0, rmse, iters, inliers)


def _gated(T: np.ndarray, mask: np.ndarray, r2: np.ndarray, idx_finite: np.ndarray, inliers_all: np.ndarray,
           threshold: float, min_inlier_ratio: float, min_inliers: int, iters: int) -> RigidFit:
    """The final fit with its inlier statistics, or a failure when too few points agree with it."""
    n = idx_finite.size
    n_in = int(np.count_nonzero(mask))
    rmse = float(np.sqrt(np.mean(r2[mask]))) if n_in else float("nan")
    inliers_all[idx_finite[mask]] = True
    ratio = n_in / n
    if ratio < min_inlier_ratio:
        return _failed(f"inlier ratio {ratio:.2f} ({n_in}/{n} within {threshold * 1000:.1f} mm) is below "
                       f"min_inlier_ratio {min_inlier_ratio:.2f}", n, n_in, rmse, iters, inliers_all)
    if n_in < min_inliers:
        return _failed(f"only {n_in} inliers within {threshold * 1000:.1f} mm", n, n_in, rmse, iters, inliers_all)
    return RigidFit(T, True, "", n, n_in, ratio, rmse, iters, inliers_all)


def _sample_indices(rng: np.random.Generator, n: int, iters: int, k: int) -> np.ndarray:
    """(iters, k) indices, distinct within each row (rows with repeats are redrawn; rare for n >> k)."""
    idx = rng.integers(0, n, size=(iters, k))
    for _ in range(100):
        s = np.sort(idx, axis=1)
        dup = np.any(s[:, 1:] == s[:, :-1], axis=1)
        if not dup.any():
            break
        idx[dup] = rng.integers(0, n, size=(int(dup.sum()), k))
    return idx


def ransac_rigid(A: np.ndarray, B: np.ndarray, *, threshold: float = 0.002, confidence: float = 0.99,
                 outlier_ratio: float = 0.5, sample_size: int = 3, max_iterations: int = 500,
                 min_points: int = 32, min_inlier_ratio: float = 0.3, seed: int | np.random.Generator = 0
                 ) -> RigidFit:
    """Robust T with B ≈ T·A: RANSAC over minimal Kabsch fits, then two inlier refits.

    ``threshold`` is the inlier distance in metres. The number of hypotheses follows from ``confidence`` and the
    assumed ``outlier_ratio`` (35 for the defaults, capped by ``max_iterations``). Fewer than ``min_points`` finite
    pairs, or an inlier ratio below ``min_inlier_ratio``, give ``success=False`` and T = identity.
    """
    A, B = _as_points(A, "A"), _as_points(B, "B")
    if A.shape != B.shape:
        raise CompservoError(f"ransac_rigid: A has {A.shape[0]} points but B has {B.shape[0]}")
    if not threshold > 0:
        raise CompservoError(f"ransac_rigid: threshold must be > 0 metres, got {threshold}")
    if not 0 < confidence < 1 or not 0 <= outlier_ratio < 1:
        raise CompservoError(f"ransac_rigid: need 0 < confidence < 1 and 0 <= outlier_ratio < 1, got "
                             f"{confidence} and {outlier_ratio}")
    if sample_size < 3:
        raise CompservoError(f"ransac_rigid: sample_size must be >= 3, got {sample_size}")
    if max_iterations < 1:
        raise CompservoError(f"ransac_rigid: max_iterations must be >= 1, got {max_iterations}")

    n_all = A.shape[0]
    inliers_all = np.zeros(n_all, dtype=bool)
    # Points as contiguous (3, n) columns: every reduction below then runs along contiguous memory.
    At, Bt = np.ascontiguousarray(A.T), np.ascontiguousarray(B.T)
    # A column sum is non-finite iff the column holds a nan or inf: one cheap reduction instead of a full mask.
    finite = np.isfinite(At.sum(axis=0) + Bt.sum(axis=0))
    idx_finite = np.flatnonzero(finite)
    n = idx_finite.size
    if n < max(min_points, sample_size):
        return _failed(f"only {n} valid correspondences, need at least {max(min_points, sample_size)}",
                       n, 0, float("nan"), 0, inliers_all)
    if n < n_all:
        At, Bt = np.ascontiguousarray(At[:, idx_finite]), np.ascontiguousarray(Bt[:, idx_finite])

    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    iters = min(max_iterations, ransac_iterations(confidence, outlier_ratio, sample_size))
    idx = _sample_indices(rng, n, iters, sample_size)

    # Minimal fits, all at once: (iters, k, 3) samples -> (iters, 3, 3) covariances -> one batched SVD.
    a, b = At.T[idx], Bt.T[idx]
    ca, cb = a.mean(axis=1), b.mean(axis=1)
    H = np.swapaxes(a - ca[:, None], 1, 2) @ (b - cb[:, None])
    U, sv, Vt = np.linalg.svd(H)
    ok = sv[:, 1] > _DEGENERATE_RATIO * sv[:, 0]
    if not ok.any():
        return _failed("every RANSAC sample was degenerate (points nearly collinear)", n, 0, float("nan"), iters,
                       inliers_all)
    R = _rotation_from_svd(U[ok], Vt[ok])
    t = cb[ok] - np.einsum("hij,hj->hi", R, ca[ok])

    # Score every hypothesis on every point with one (chunked) GEMM: on centred points (a, b), with t' = R·mA + t − mB,
    #   ‖R a + t' − b‖² = ‖a‖² + ‖b‖² + ‖t'‖² + 2 a·(Rᵀt') − 2 bᵀR a − 2 b·t',
    # i.e. per-point features [vec(b aᵀ), a, b] times per-hypothesis weights [−2 vec(R), 2 Rᵀt', −2 t'].
    # Centring keeps the terms small, so the cancellation costs nothing at float64 precision.
    mA, mB = At.mean(axis=1), Bt.mean(axis=1)
    Ac, Bc = At - mA[:, None], Bt - mB[:, None]
    tc = t + R @ mA - mB
    # Rows: vec(b aᵀ) (9), a (3), b (3), ‖a‖² + ‖b‖², 1; weights end with 1 and ‖t'‖², so one GEMM gives all d².
    feats = np.empty((17, n))
    np.multiply(Bc[:, None, :], Ac[None, :, :], out=feats[:9].reshape(3, 3, n))
    feats[9:12], feats[12:15] = Ac, Bc
    feats[15] = np.einsum("in,in->n", Ac, Ac) + np.einsum("in,in->n", Bc, Bc)
    feats[16] = 1.0
    h = R.shape[0]
    wts = np.concatenate([-2.0 * R.reshape(h, 9), 2.0 * np.einsum("hij,hi->hj", R, tc), -2.0 * tc, np.ones((h, 1)),
                          np.einsum("hi,hi->h", tc, tc)[:, None]], axis=1)
    d2 = np.empty((h, n))  # (hypotheses, n) squared residuals
    step = max(16, _GEMM_CHUNK_MACS // (h * feats.shape[0]))
    for i in range(0, n, step):
        np.matmul(wts, feats[:, i:i + step], out=d2[:, i:i + step])
    thr2 = threshold * threshold
    inl = d2 < thr2
    count = np.count_nonzero(inl, axis=1)
    # Ties on the inlier count go to the smaller truncated squared error (MSAC); only tied rows are costed.
    top = np.flatnonzero(count == count.max())
    if top.size > 1:
        cost = np.minimum(np.maximum(d2[top], 0.0), thr2).sum(axis=1)
        best = int(top[np.argmin(cost)])
    else:
        best = int(top[0])
    mask = inl[best]
    r2 = np.maximum(d2[best], 0.0)  # the expansion can round a zero residual to -1e-19

    Rb, tcb = R[best], tc[best]
    # Refit on the inliers, re-select them under the refined transform, refit once more.
    for _ in range(2):
        if np.count_nonzero(mask) < 3:
            break
        Rb, tcb = _kabsch_masked(Ac, Bc, mask.astype(np.float64))
        res = Rb @ Ac + tcb[:, None] - Bc
        r2 = np.einsum("in,in->n", res, res)
        mask = r2 < thr2
    T = np.eye(4)
    T[:3, :3] = Rb
    T[:3, 3] = tcb + mB - Rb @ mA  # back from centred coordinates: b = R a + (t' + mB − R mA)

    return _gated(T, mask, r2, idx_finite, inliers_all, threshold, min_inlier_ratio, sample_size, iters)


def _yaw_fit(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> tuple[float, np.ndarray]:
    """Least-squares yaw θ and translation t with b ≈ Rz(θ) a + t, over rows weighted by 0/1 ``w``."""
    m = w.sum()
    ca, cb = (w @ a) / m, (w @ b) / m
    ac, bc = a - ca, b - cb
    s = w @ (ac[:, 0] * bc[:, 1] - ac[:, 1] * bc[:, 0])
    c = w @ (ac[:, 0] * bc[:, 0] + ac[:, 1] * bc[:, 1])
    th = float(np.arctan2(s, c))
    R = _rz(th)
    return th, cb - R @ ca


def _rz(th: float) -> np.ndarray:
    c, s = np.cos(th), np.sin(th)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ransac_yaw(A: np.ndarray, B: np.ndarray, *, threshold: float = 0.002, confidence: float = 0.99,
               outlier_ratio: float = 0.5, sample_size: int = 2, max_iterations: int = 500, min_points: int = 32,
               min_inlier_ratio: float = 0.3, seed: int | np.random.Generator = 0,
               fixed_yaw: float | None = None) -> RigidFit:
    """Robust 4-DoF fit B ≈ Rz(θ)·A + t (yaw about z and a translation) for gravity-aligned point sets.

    The servo's yaw-only mode keeps the tool pointing down, so only x, y, z and yaw are estimated: with two
    fewer unknowns a minimal sample is two points, and tilt noise cannot leak into the translation. With
    `fixed_yaw` θ is given and only t is fitted (a minimal sample is one point).
    Same gates and failure semantics as `ransac_rigid`.
    """
    A, B = _as_points(A, "A"), _as_points(B, "B")
    if A.shape != B.shape:
        raise CompservoError(f"ransac_yaw: A has {A.shape[0]} points but B has {B.shape[0]}")
    if not threshold > 0:
        raise CompservoError(f"ransac_yaw: threshold must be > 0 metres, got {threshold}")
    if sample_size < 2:
        raise CompservoError(f"ransac_yaw: sample_size must be >= 2, got {sample_size}")
    n_all = A.shape[0]
    inliers_all = np.zeros(n_all, dtype=bool)
    idx_finite = np.flatnonzero(np.isfinite(A).all(axis=1) & np.isfinite(B).all(axis=1))
    n = idx_finite.size
    if n < max(min_points, sample_size):
        return _failed(f"only {n} valid correspondences, need at least {max(min_points, sample_size)}",
                       n, 0, float("nan"), 0, inliers_all)
    a, b = A[idx_finite], B[idx_finite]
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if fixed_yaw is not None:
        sample_size = 1
    iters = min(max_iterations, ransac_iterations(confidence, outlier_ratio, sample_size))
    idx = _sample_indices(rng, n, iters, sample_size)

    # Minimal fits for all hypotheses at once (closed-form 2D Procrustes on x, y; mean offset in z).
    sa, sb = a[idx], b[idx]                                   # (h, k, 3)
    ca, cb = sa.mean(axis=1), sb.mean(axis=1)
    if fixed_yaw is None:
        ac, bc = sa - ca[:, None], sb - cb[:, None]
        s = np.einsum("hk,hk->h", ac[..., 0], bc[..., 1]) - np.einsum("hk,hk->h", ac[..., 1], bc[..., 0])
        c = np.einsum("hk,hk->h", ac[..., 0], bc[..., 0]) + np.einsum("hk,hk->h", ac[..., 1], bc[..., 1])
        spread = np.einsum("hkd,hkd->h", ac[..., :2], ac[..., :2])
        ok = spread > (threshold * threshold)                   # two samples too close say nothing about yaw
        if not ok.any():
            return _failed("every RANSAC sample was degenerate (points too close together)", n, 0, float("nan"),
                           iters, inliers_all)
        th = np.arctan2(s[ok], c[ok])
    else:
        ok = np.ones(len(idx), dtype=bool)
        th = np.full(len(idx), float(fixed_yaw))
    cos, sin = np.cos(th)[:, None], np.sin(th)[:, None]
    tx = cb[ok, 0] - (np.cos(th) * ca[ok, 0] - np.sin(th) * ca[ok, 1])
    ty = cb[ok, 1] - (np.sin(th) * ca[ok, 0] + np.cos(th) * ca[ok, 1])
    tz = cb[ok, 2] - ca[ok, 2]
    # Residuals of every hypothesis on every point: (h, n), elementwise only (no BLAS, see _kabsch_masked).
    rx = cos * a[:, 0] - sin * a[:, 1] + tx[:, None] - b[:, 0]
    ry = sin * a[:, 0] + cos * a[:, 1] + ty[:, None] - b[:, 1]
    rz = a[:, 2] + tz[:, None] - b[:, 2]
    d2 = rx * rx + ry * ry + rz * rz
    thr2 = threshold * threshold
    inl = d2 < thr2
    count = np.count_nonzero(inl, axis=1)
    top = np.flatnonzero(count == count.max())
    best = int(top[np.argmin(np.minimum(d2[top], thr2).sum(axis=1))]) if top.size > 1 else int(top[0])
    mask = inl[best]
    r2 = d2[best]
    theta, t = float(th[best]), np.array([tx[best], ty[best], tz[best]])
    for _ in range(2):          # refit on the inliers, re-select, refit once more
        if np.count_nonzero(mask) < sample_size:
            break
        if fixed_yaw is None:
            theta, t = _yaw_fit(a, b, mask.astype(np.float64))
        else:
            t = np.mean(b[mask] - a[mask] @ _rz(theta).T, axis=0)
        res = a @ _rz(theta).T + t - b
        r2 = np.einsum("nd,nd->n", res, res)
        mask = r2 < thr2
    T = np.eye(4)
    T[:3, :3] = _rz(theta)
    T[:3, 3] = t
    return _gated(T, mask, r2, idx_finite, inliers_all, threshold, min_inlier_ratio, sample_size, iters)
