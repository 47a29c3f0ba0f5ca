"""Minimum-jerk target profiles."""

from __future__ import annotations

import numpy as np

from locoman.wbc.controller import pose, rpy_matrix
from locoman.wbc.interpolation import MinJerkPose, MinJerkVector, min_jerk


def test_min_jerk_starts_and_ends_at_rest():
    assert min_jerk(0.0) == (0.0, 0.0)
    assert min_jerk(1.0) == (1.0, 0.0)
    assert abs(min_jerk(0.5)[0] - 0.5) < 1e-12
    assert min_jerk(0.5)[1] == max(min_jerk(s / 100)[1] for s in range(101))


def test_vector_profile_reaches_goal_and_velocity_matches_finite_difference():
    traj = MinJerkVector([0, 0, 0], [1, -2, 0.5], t0=1.0, duration=2.0)
    assert np.allclose(traj.sample(0.5)[0], [0, 0, 0])
    assert np.allclose(traj.sample(3.5)[0], [1, -2, 0.5])
    h = 1e-6
    fd = (traj.sample(1.7 + h)[0] - traj.sample(1.7 - h)[0]) / (2 * h)
    assert np.allclose(traj.sample(1.7)[1], fd, atol=1e-6)


def test_pose_profile_interpolates_orientation_on_the_geodesic():
    start, goal = pose([0, 0, 0]), pose([1, 0, 0], rpy_matrix(0, 0, np.pi / 2))
    mid = MinJerkPose(start, goal, 0.0, 1.0).sample(0.5)
    assert np.allclose(mid[:3, :3], rpy_matrix(0, 0, np.pi / 4))
    assert np.allclose(mid[:3, 3], [0.5, 0, 0])


def test_pose_position_is_the_vectors_profile_to_the_last_bit():
    """A pose's translation is its position profile's value exactly (episodes replay bit for bit)."""
    start, goal = pose([0.1, -0.3, 0.9]), pose([0.47, 0.21, 1.13], rpy_matrix(0.2, -0.4, 1.1))
    for duration in (0.0, 0.7):
        traj = MinJerkPose(start, goal, 2.0, duration)
        for t in (1.5, 2.0, 2.123, 2.35, 2.69, 2.7, 3.0, 3.0):
            assert np.array_equal(traj.sample(t)[:3, 3], traj.position.sample(t)[0])
