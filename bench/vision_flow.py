"""Speed/accuracy figures for skills/vision (not a test): DIS presets against the oracle, correspondences, RANSAC.

Run:  python bench/vision_flow.py   (one OpenCV thread, as quoted in skills/vision/flow.py)
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

# The rendered pair is built by the test helper of tests/vision.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "vision"))

from vision_scene import object_epe, render_pair  # noqa: E402

from skills.vision.correspondence import correspondences  # noqa: E402
from skills.vision.flow import DISFlow  # noqa: E402
from skills.vision.rigid import ransac_rigid  # noqa: E402

MOTIONS = {  # (camera shift in metres, yaw in degrees) between demo and live, camera 0.3 m above the table
    "5 mm + 2 deg": ((0.004, -0.003, 0.0), 2.0),
    "2 cm + 8 deg": ((0.015, 0.01, 0.01), 8.0),
    "15 deg yaw": ((0.0, 0.0, 0.0), 15.0),
    "4 cm shift": ((0.04, 0.0, 0.0), 0.0),
}


def _median_ms(fn, repeats: int = 20) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def main() -> None:
    cv2.setNumThreads(1)
    cache = Path(tempfile.mkdtemp(prefix="vision_bench_"))
    print("DIS on a rendered 256x256 pair, median end-point error on the box vs the oracle (px), one thread")
    for label, (shift, yaw) in MOTIONS.items():
        pair = render_pair(cache, shift, yaw)
        cells = []
        for preset in ("ultrafast", "fast", "medium"):
            dis = DISFlow(preset)
            ms = _median_ms(lambda: dis.flow(pair.demo_rgb, pair.live_rgb))
            e = object_epe(pair, dis.flow(pair.demo_rgb, pair.live_rgb))
            cells.append(f"{preset} {np.median(e):6.3f} px (p90 {np.percentile(e, 90):6.3f}) {ms:5.2f} ms")
        print(f"  {label:14s} | " + " | ".join(cells))

    pair = render_pair(cache)
    K = pair.K
    flow = DISFlow().flow(pair.demo_rgb, pair.live_rgb)
    ms_corr = _median_ms(lambda: correspondences(pair.demo_depth, pair.box_mask, K, flow, pair.live_depth, K))
    c = correspondences(pair.demo_depth, pair.box_mask, K, flow, pair.live_depth, K)
    ms_fit = _median_ms(lambda: ransac_rigid(c.demo_points, c.live_points))
    fit = ransac_rigid(c.demo_points, c.live_points)
    T_true = np.linalg.solve(pair.T_world_cam_live, pair.T_world_cam_demo)
    d = np.linalg.inv(T_true) @ fit.T
    ang = np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1)))
    print(f"correspondences on the box: {len(c)} points, {ms_corr:.2f} ms; counts {c.counts}")
    print(f"ransac_rigid on them: {ms_fit:.2f} ms, inliers {fit.inlier_ratio:.2f}, rmse {fit.rmse * 1000:.2f} mm, "
          f"error vs truth {np.linalg.norm(d[:3, 3]) * 1000:.2f} mm / {ang:.3f} deg")

    rng = np.random.default_rng(0)
    A = rng.uniform([-0.05, -0.05, 0.25], [0.05, 0.05, 0.32], (4000, 3))
    B = A + rng.normal(0, 5e-4, A.shape) + 0.01
    bad = rng.random(4000) < 0.4
    B[bad] = rng.uniform(B.min(0), B.max(0), (int(bad.sum()), 3))
    print(f"ransac_rigid, 4000 points, 40% outliers: {_median_ms(lambda: ransac_rigid(A, B), 100):.2f} ms median")


if __name__ == "__main__":
    main()
