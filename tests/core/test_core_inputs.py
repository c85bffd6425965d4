"""What the control core accepts. Whatever array it is handed it computes in double precision:
OpenCV gives corners as float32, and the servo's numbers must not be rounded to float32 on the
way (that is ~1e-7 relative, 1e-4 px at 500 px). Each expected value is the formula by hand in
Python floats (doubles) on the same float32 numbers. A flat vector is read as pairs or rows."""

import math

import numpy as np

from cell.core.camera import Camera, interaction_matrix, interaction_matrix_px
from cell.core.control import AdaptiveGain, scale_twist_to_limits
from cell.core.geometry import pose_from_mm_quat, se3_exp
from cell.core.metrics import feature_error_norms, joint_margin_deg, path_length_mm, peak_tracking_px
from cell.core.planning import bezier_control_points, make_plan

CAM = Camera(800.0, 800.0, 512.0, 512.0, 1024, 1024, "sim")
F32 = np.array([600.3, 400.7, 610.9, 590.1, 420.7, 580.3, 430.1, 410.9], np.float32)  # corners (8,) px
FD32 = np.array([592.1, 432.3, 592.7, 591.9, 432.9, 592.3, 431.7, 432.1], np.float32)
Z32 = np.array([0.7, 0.71, 0.73, 0.69], np.float32)


def _close(a, b, rtol=1e-13):
    a = np.asarray(a)
    assert a.dtype == np.float64 and np.allclose(a, b, rtol=rtol, atol=0.0), (a, b)


def _f(x):
    return [float(v) for v in np.ravel(x)]


def _near(a, b):
    """A scalar within 1e-13 relative (pytest.approx passed a float32 result here)."""
    assert abs(float(a) - b) <= 1e-13 * abs(b), (a, b)


def test_camera_model_in_double():
    X, Y, Z = _f(np.array([0.1, -0.2, 0.7], np.float32))
    _close(CAM.project(np.array([[X, Y, Z]], np.float32)), [[800 * X / Z + 512, 800 * Y / Z + 512]])
    # No lens: ideal pixels are the detected ones, as doubles (the loop's feature vector).
    for f in (CAM.undistort_px, CAM.distort_px):
        _close(f(F32.reshape(4, 2)), np.reshape(_f(F32), (4, 2)), rtol=0.0)
    # float32(0.7) = 0.69999998807...: a hair inside a 0.7 px margin, so not in view.
    assert not CAM.in_view(np.array([[0.7, 500.0]], np.float32), margin_px=0.7)
    assert CAM.in_view(np.array([[0.7, 500.0]]), margin_px=0.7)


def test_a_camera_without_a_lens_leaves_every_pixel_as_it_is():
    # Bit for bit, and a copy: sent through the lens model with its five zero coefficients instead,
    # (u - cx) / fx * fx + cx comes back an ulp off (1e-13 px) for some of these pixels.
    uv = np.random.default_rng(5).uniform(0.0, 1024.0, size=(64, 2))
    for f in (CAM.undistort_px, CAM.distort_px):
        out = f(uv)
        assert np.array_equal(out, uv) and not np.shares_memory(out, uv)


def _rows(x, y, iz, f):
    """Eq. 3's two rows of one point (f = 1: normalized units)."""
    return [
        [-f * iz, 0.0, f * x * iz, f * x * y, -f * (1 + x * x), f * y],
        [0.0, -f * iz, f * y * iz, f * (1 + y * y), -f * x * y, -f * x],
    ]


def test_interaction_matrices_in_double():
    uv, Z = np.reshape(_f(F32), (4, 2)), _f(Z32)
    want_px = sum((_rows((u - 512) / 800, (v - 512) / 800, 1 / z, 800.0) for (u, v), z in zip(uv, Z)), [])
    _close(interaction_matrix_px(CAM, F32, Z32), want_px)
    xy32 = ((F32 - 512) / 800).astype(np.float32).reshape(4, 2)
    want = sum((_rows(x, y, 1 / z, 1.0) for (x, y), z in zip(np.reshape(_f(xy32), (4, 2)), Z)), [])
    _close(interaction_matrix(xy32, Z32), want)


def test_metrics_in_double():
    P = np.array([[0.1, 0.2, 0.3], [0.15, 0.21, 0.33], [0.17, 0.25, 0.31]], np.float32)
    p = np.reshape(_f(P), (3, 3))
    _near(path_length_mm(P), 1000 * (math.dist(p[0], p[1]) + math.dist(p[1], p[2])))
    f, fd = _f(F32), _f(FD32)
    e_px, e_n = feature_error_norms(CAM, np.stack([F32, FD32]), FD32)
    _close(e_px, [math.dist(f, fd), 0.0])
    _close(e_n, [math.dist(f, fd) / 800, 0.0])
    _near(peak_tracking_px(np.stack([F32, FD32]), np.stack([FD32, FD32])), math.dist(f, fd))


def test_twists_and_poses_in_double():
    v = _f(np.array([0.1, 0.2, 0.3], np.float32))
    _close(se3_exp(np.array(v + [0, 0, 0], np.float32), 0.1)[:3, 3], [0.1 * c for c in v])
    th = 0.1 * _f(np.float32(0.7))[0]  # about x for 0.1 s: Rx(th)
    R = [[1, 0, 0], [0, math.cos(th), -math.sin(th)], [0, math.sin(th), math.cos(th)]]
    _close(se3_exp(np.array([0, 0, 0, 0.7, 0, 0], np.float32), 0.1)[:3, :3], R)
    p32, q32 = np.array([100.1, 200.2, 300.3], np.float32), np.array([0.9, 0.1, 0.2, 0.3], np.float32)
    n = math.sqrt(sum(c * c for c in _f(q32)))
    w, x, y, z = (c / n for c in _f(q32))  # the unit quaternion's rotation matrix
    R = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    T = pose_from_mm_quat(p32, q32)
    _close(T[:3, 3], [c / 1000 for c in _f(p32)])
    _close(T[:3, :3], R, rtol=1e-12)
    # Scaled to |v| <= 0.1 m/s: V / (|v| / 0.1); within the limits: V itself, as doubles.
    V32 = np.array([0.1, 0.2, 0.3, 0.01, 0.02, 0.03], np.float32)
    ratio = math.sqrt(sum(c * c for c in v)) / 0.1
    Vs, r = scale_twist_to_limits(V32, 0.1)
    _near(r, ratio)
    _close(Vs, [c / ratio for c in _f(V32)])
    _close(scale_twist_to_limits(V32, 1.0)[0], _f(V32), rtol=0.0)


def test_the_adaptive_gain_in_double():
    gain = AdaptiveGain(4.0, 0.4, 30.0)  # lambda(x) = 3.6 exp(-30 x / 3.6) + 0.4
    x32 = np.array([0.0123, 0.2, 1.7], np.float32)
    want = [3.6 * math.exp(-30.0 * x / 3.6) + 0.4 for x in _f(x32)]
    _close(gain(x32), want)
    _near(gain(x32[1]), want[1])


def test_plans_in_double():
    f0, fd = np.array(_f(F32)), np.array(_f(FD32))
    line = make_plan("line", F32, FD32, 3.0)
    _close(line.f0_px, f0, rtol=0.0)  # the plan keeps its ends as doubles
    _close(line.fd_px, fd, rtol=0.0)
    _close(line.at(1.0)[0], f0 + (fd - f0) / 3)  # eq. 13 a third of the way
    g, dg = make_plan("line", f0, fd, 3.0).table(np.array([1.0, 2.0], np.float32))
    _close(g, [f0 + (fd - f0) / 3, f0 + 2 * (fd - f0) / 3])
    _close(dg, [(fd - f0) / 3, (fd - f0) / 3])
    s = _f(np.float32(0.3))[0]  # eq. 14 at sigma 0.3: x linear, y = s^2 (3 - 2 s)
    spline = make_plan("spline", f0, fd, 3.0)
    _close(spline.shape(np.array([0.3], np.float32))[0], [f0 + (fd - f0) * np.tile([s, s * s * (3 - 2 * s)], 4)])
    P = bezier_control_points(F32, FD32)
    d = (fd - f0).reshape(4, 2)
    perp = np.column_stack([-d[:, 1], d[:, 0]])
    _close(P[1], (f0.reshape(4, 2) + d / 3 + 0.15 * perp).reshape(8))


def test_flat_vectors_are_read_as_pairs_and_rows():
    # A feature vector (8,) is four (u, v) pairs; a flat joint history is rows of six.
    uv = np.reshape(_f(F32), (4, 2))
    _close(CAM.normalize(F32), (uv - 512.0) / 800.0)
    _close(CAM.border_distance_px(F32), [min(u, v, 1024 - u, 1024 - v) for u, v in uv])
    q_min, q_max = np.radians([-10.0] * 6), np.radians([20.0] * 6)
    q = np.radians([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 19.5])  # two rows; the last joint 0.5 deg from its max
    _near(joint_margin_deg(q, q_min, q_max), 0.5)
    f = np.stack([F32, FD32]).astype(float)
    _near(peak_tracking_px(f, np.concatenate([FD32, FD32])), math.dist(_f(F32), _f(FD32)))


def test_shapes_the_docstrings_promise():
    f0, fd = np.array(_f(F32)), np.array(_f(FD32))
    line = make_plan("line", f0, fd, 2.0)
    g, dg = line.shape(np.array([0.25, 0.5, 1.0]))  # (S, 8) each for sigma (S,): eq. 13's constant rate too
    assert g.shape == dg.shape == (3, 8) and np.array_equal(dg, np.tile(fd - f0, (3, 1)))
    assert line.path is None and line.control_px is None  # only a pose plan has a path
    V = np.array([[0.1, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.2, 0.0, 0.0, 0.0, 0.3]])
    Vs, ratio = scale_twist_to_limits(V)  # no limit: each row's ratio is 0
    assert np.array_equal(Vs, V) and ratio.shape == (2,) and not ratio.any()
