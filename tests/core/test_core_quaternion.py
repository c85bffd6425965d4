"""The pose <-> (mm, quaternion) conversions against scipy's Rotation, an independent implementation,
including the rotations by nearly half a turn where a naive formula divides by almost zero."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cell.core.geometry import R_from_quat, make_T, pose_from_mm_quat, pose_to_mm_quat, quat_from_R


def scipy_wxyz(R):
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return -q if q[0] < 0 else q


def half_turns():
    axes = np.random.default_rng(3).normal(size=(200, 3))
    angles = np.pi - np.abs(np.random.default_rng(4).normal(scale=1e-6, size=200))
    return Rotation.from_rotvec(axes / np.linalg.norm(axes, axis=1)[:, None] * angles[:, None]).as_matrix()


@pytest.mark.parametrize(
    "rotations", [Rotation.random(2000, random_state=7).as_matrix(), half_turns()], ids=["random", "near-half-turn"]
)
@pytest.mark.slow
def test_quaternions_agree_with_scipy(rotations):
    for R in rotations:
        q = quat_from_R(R)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        # at a half turn q and -q both have w ~ 0: compare the rotations, not the signs
        assert np.allclose(R_from_quat(q), R, atol=1e-12)
        if scipy_wxyz(R)[0] > 1e-6:
            assert np.allclose(q, scipy_wxyz(R), atol=1e-12)


def test_pose_round_trip_and_a_bad_quaternion():
    T = make_T(Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix(), [0.4, -0.1, 0.7])
    p, q = pose_to_mm_quat(T)
    assert np.allclose(pose_from_mm_quat(p, q), T, atol=1e-12) and np.allclose(p, [400, -100, 700])
    assert np.allclose(pose_from_mm_quat(p, 3 * q), T, atol=1e-12)  # normalised first
    with pytest.raises(ValueError, match="not a rotation quaternion"):
        pose_from_mm_quat(p, [0, 0, 0, 0])


def rodrigues(u, angle_rad):
    """R = cos a I + sin a [u]x + (1 - cos a) u u^T: the rotation by a about the unit axis u."""
    u = np.asarray(u, float) / np.linalg.norm(u)
    ux = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.cos(angle_rad) * np.eye(3) + np.sin(angle_rad) * ux + (1 - np.cos(angle_rad)) * np.outer(u, u)


# Each of Shepperd's four pivots is the largest for some of these: the trace at 0.3 rad, R's first,
# second or third diagonal entry about an axis near x, y or z; pi is the half turn where the trace's
# pivot 1 + tr is 0, so a test of "the trace is the largest" that skips an entry divides by zero there.
AXES = ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, -2, 3], [-3, 1, 2], [1, 4, -1])
ANGLES_RAD = (0.3, 2.0, 3.0, np.pi)


def test_each_pivot_gives_the_axis_angle_quaternion_by_hand():
    pivots = set()
    for u in AXES:
        for a in ANGLES_RAD:
            R = rodrigues(u, a)
            pivots.add(int(np.argmax([np.trace(R), *np.diag(R)])))
            want = np.concatenate([[np.cos(a / 2)], np.sin(a / 2) * np.asarray(u) / np.linalg.norm(u)])
            q = quat_from_R(R)
            # to rounding (a few 1e-17); at a half turn w = cos(pi / 2) ~ 6e-17 leaves the sign open
            assert min(np.abs(q - want).max(), np.abs(q + want).max()) < 1e-15, (u, a, q, want)
    assert pivots == {0, 1, 2, 3}


def test_a_rotation_rounded_to_float32_still_gives_a_unit_quaternion():
    # A matrix stored in float32 (or read back from a file) is orthonormal only to ~1e-8, so the four
    # square roots do not make a unit quaternion by themselves: the result is divided by its norm.
    for u in AXES:
        for a in ANGLES_RAD[:3]:
            R = rodrigues(u, a)
            q = quat_from_R(R.astype(np.float32))
            assert abs(np.linalg.norm(q) - 1.0) < 1e-15, (u, a, q)
            assert np.abs(q - quat_from_R(R)).max() < 1e-7  # float32's rounding of R, no more
