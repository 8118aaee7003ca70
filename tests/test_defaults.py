"""The dtype- and device-aware defaults (gqjax.defaults)."""

import numpy as np

from gqjax import defaults


def test_lane_count_rules():
    # Accelerators: one lane per grasp for small chunks, then N/32 within
    # [LANES_MIN, LANES_MAX] (2048 at 65536 grasps, the profiled case).
    assert defaults.lane_count(100, "gpu") == 100
    assert defaults.lane_count(defaults.LANES_MIN, "gpu") == defaults.LANES_MIN
    assert defaults.lane_count(4096, "gpu") == defaults.LANES_MIN
    assert defaults.lane_count(65536, "gpu") == 2048
    assert defaults.lane_count(1 << 20, "gpu") == defaults.LANES_MAX
    # CPU: N/16, at least 16, never more lanes than grasps.
    assert defaults.lane_count(5, "cpu") == 5
    assert defaults.lane_count(256, "cpu") == 16
    assert defaults.lane_count(1024, "cpu") == 64
    for n in (1, 7, 300, 5000, 1 << 18):
        for platform in ("cpu", "gpu", "tpu"):
            lanes = defaults.lane_count(n, platform)
            assert 1 <= lanes <= n and isinstance(lanes, int)


def test_tolerances_follow_the_dtype():
    for dt in (np.float32, np.float64):
        eps = np.finfo(dt).eps
        assert defaults.poly_rtol(dt) > eps and defaults.visible_rtol(dt) > eps
    assert defaults.smooth_rtol(np.float32) > defaults.smooth_rtol(np.float64)
