"""The real cell's pose history (robots/real/pose_history.py): joint states looked up at a frame's capture time."""
import numpy as np

from robots.real.pose_history import PoseHistory


def _history(seconds=0.5):
    h = PoseHistory(seconds)
    for i in range(11):                      # 0, 0.01, ..., 0.1 s: q = (t, -2t), dq = (1, -2)
        t = i * 0.01
        h.add(t, [t, -2 * t], [1.0, -2.0])
    return h


def test_a_time_between_samples_is_interpolated_and_one_on_a_sample_is_that_sample():
    h = _history()
    q, dq = h.at(0.034)
    np.testing.assert_allclose(q, [0.034, -0.068], atol=1e-12)
    np.testing.assert_allclose(dq, [1.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(h.at(0.05)[0], [0.05, -0.1], atol=1e-12)
    np.testing.assert_allclose(h.at(0.0)[0], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(h.at(0.1)[0], [0.1, -0.2], atol=1e-12)


def test_a_time_outside_the_samples_has_no_pose():
    h = _history()
    assert h.at(-0.001) is None and h.at(0.1001) is None
    assert PoseHistory().at(0.0) is None


def test_samples_older_than_the_history_are_dropped_and_a_repeated_time_is_kept_once():
    h = _history(seconds=0.05)
    assert len(h) == 6 and h.at(0.049) is None and h.at(0.05) is not None
    h.add(0.1, [9.0, 9.0], [0.0, 0.0])
    np.testing.assert_allclose(h.at(0.1)[0], [0.1, -0.2])
