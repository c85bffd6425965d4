"""The core's boundaries and branches against hand values: the ones mutmut found untested
(docs/testing.md lists what is left and why)."""

import numpy as np
import pytest
from scipy.linalg import expm

from cell.base.config import ConfigError, Section
from cell.core.camera import Camera, camera_from_section, is_camera_path
from cell.core.control import IBVS, SGN_DEADBAND_PX, SMC, AdaptiveGain, scale_twist_to_limits, sgn, smc_gain_condition
from cell.core.geometry import (
    pose_block,
    pose_field,
    pose_from_mm_quat,
    pose_from_xyz_rpy,
    pose_to_mm_quat,
    se3_exp,
    se3_log,
)
from cell.core.metrics import compute_metrics
from cell.core.planning import TRAJECTORIES, Plan, bezier_control_points, make_plan, time_scaling
from cell.core.pnp import pose_from_corners
from cell.core.robot import robot_from_file
from cell.core.target import Plate
from cell.core.task import ServoTask

CAM = Camera(800.0, 800.0, 512.0, 512.0, 1024, 1024, "sim")
ROBOT = None


def _robot():
    global ROBOT
    ROBOT = ROBOT or robot_from_file()
    return ROBOT


def test_camera_boundaries_and_lens():
    ok = camera_from_section(
        Section(
            "c.yaml", {"focal_m": 1e-3, "pixel_m": [1e-3, 1e-3], "principal_px": [0.5, 0.5], "size_px": [2, 2]}, "x"
        ),
        "x",
    )
    assert (ok.width_px, ok.height_px, ok.u0_px, ok.v0_px) == (2, 2, 0.5, 0.5)
    assert not CAM.in_view([[1023.5, 500.0]], margin_px=1.0) and CAM.in_view([[1023.0, 500.0]], margin_px=1.0)
    assert Camera(1, 1, 0, 0, 2, 2, dist=[0.1, 0, 0, 0]).dist == (0.1, 0.0, 0.0, 0.0, 0.0)
    lens = Camera(800.0, 800.0, 512.0, 512.0, 1024, 1024, "l", (0.1, 0.01, 0.0, 0.0, 0.0))
    assert lens.distorted and not CAM.distorted
    uv = np.array([[712.0, 612.0], [512.0, 512.0]])  # x, y = 0.25, 0.125: r^2 = 0.078125
    r2 = 0.078125
    k = 1 + 0.1 * r2 + 0.01 * r2 * r2
    d = lens.distort_px(uv)
    assert np.allclose(d, [[512 + 200 * k, 512 + 100 * k], [512, 512]])
    assert np.allclose(lens.undistort_px(d), uv, atol=1e-6)
    assert np.array_equal(CAM.distort_px(uv), uv) and np.array_equal(CAM.undistort_px(uv), uv)
    P = np.array([[0.25, 0.125, 1.0]])
    assert np.allclose(lens.project_image(P), d[:1]) and np.allclose(CAM.project_image(P), [[712, 612]])
    assert is_camera_path("a/b") and is_camera_path("a\\b") and is_camera_path("cam.YAML")
    assert is_camera_path("cam.yml") and is_camera_path("cam.xml") and not is_camera_path("webcam")


def test_pnp_residual_is_the_rms_over_corners():
    plate = Plate(0.1, 0.1)
    c_T_o = pose_from_xyz_rpy([0.02, -0.01, 0.5], np.radians([5, -3, 20]))
    uv = plate.features_px(CAM, c_T_o).reshape(4, 2)
    o_T_c, rms = pose_from_corners(CAM, plate, uv)
    assert np.allclose(np.linalg.inv(o_T_c), c_T_o, atol=1e-9) and rms < 1e-6
    bent = uv + [[3.0, 0], [0, 0], [0, 0], [0, 0]]
    o_T_c, rms = pose_from_corners(CAM, plate, bent)
    resid = plate.features_px(CAM, np.linalg.inv(o_T_c)).reshape(4, 2) - bent
    assert rms == pytest.approx(np.sqrt(np.mean(np.sum(resid**2, axis=1)))) and 0.2 < rms < 3.0


def test_task_lost_keeps_the_sampled_rate():
    plan = make_plan("line", np.zeros(8), np.arange(8.0) * 10, 1.0, scaling="minimum_jerk")
    lost = ServoTask(SMC(1.0, 0.0), plan, CAM, "sampled").lost(0.5, 0.25)
    assert np.allclose(lost.fdot_plan_px_s, (plan.at(0.75)[0] - plan.at(0.5)[0]) / 0.25)
    assert lost.e_px.shape == (8,) and plan.at(2.0)[1].shape == (8,) and plan.control_px is None


def test_damped_joint_rates_at_a_singularity_by_the_textbook_formula():
    r = _robot()
    q = np.radians([10, 30, -20, 40, 0.3, 60])  # joint 5 near 0: the wrist almost singular
    J = r.jacobian_camera(q)
    s = np.linalg.svd(J, compute_uv=False)
    eps = r.dls_damping
    assert s[-1] < eps
    lam2 = (1 - (s[-1] / eps) ** 2) * eps**2
    V_c = np.array([0.05, -0.02, 0.1, 0.1, 0.2, -0.3])
    b_R_c = r.fk_camera(q)[:3, :3]
    V_b = np.concatenate([b_R_c @ V_c[:3], b_R_c @ V_c[3:]])
    qd = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), V_b)  # damped least squares
    assert np.allclose(r.joint_rates(q, V_c), qd, rtol=1e-9, atol=1e-12)
    assert r.within_limits(r.q_min_rad) and r.within_limits(r.q_max_rad)
    assert not r.within_limits(r.q_min_rad, margin_rad=0.01) and not r.within_limits(r.q_max_rad, margin_rad=0.01)
    assert r.within_limits(0.5 * (r.q_min_rad + r.q_max_rad), margin_rad=0.01)
    assert not r.within_limits(r.q_max_rad + [0, 0, 0.1, 0, 0, 0])


def test_metrics_thresholds_and_border_boundaries():
    cam = Camera(800.0, 800.0, 512.0, 512.0, 1024, 1024)
    fd = np.array([600.0, 400, 700, 500, 500, 600, 400, 300])
    t = np.arange(4) * 0.5
    f = np.array([fd + 5, fd + 0.6, fd + 0.2, fd])  # 14, 1.7, 0.57, 0 px
    m = compute_metrics(cam, t, f, fd, np.zeros((4, 3)), 0.0)
    assert m.settling_1px_s == 1.0
    edge = f.copy()
    edge[:, 0] = [0.0, 0.5, 0.5, 0.5]  # a corner on the border, then 0.5 px inside
    m = compute_metrics(cam, t, edge, np.r_[0.5, fd[1:]], np.zeros((4, 3)), 0.0)
    assert m.min_border_px == 0.0 and m.converged


def test_se3_series_branches_against_expm():
    for V in ([100.0, -200.0, 300.0, 0.6e-4, -0.5e-4, 0.4e-4], [1.0, 2.0, 3.0, 0.3, -0.2, 0.4]):
        V = np.array(V)
        hat = np.zeros((4, 4))
        hat[:3, :3] = [[0, -V[5], V[4]], [V[5], 0, -V[3]], [-V[4], V[3], 0]]
        hat[:3, 3] = V[:3]
        T = se3_exp(V, 1.0)
        assert np.allclose(T, expm(hat), rtol=1e-15, atol=1e-14)
        assert np.allclose(se3_log(T), V, rtol=1e-12, atol=1e-12)
        # expm's pose back to the twist to 1e-14 (the series' th^2 / 720 written as th^2 * 720 is off by 1e-11).
        assert np.allclose(se3_log(expm(hat)), V, rtol=1e-14, atol=0.0)
    T = pose_from_xyz_rpy([0.1, 0.2, 0.3], np.radians([10.5, -20.25, 30.125]))
    assert pose_block(T) == {"xyz_m": [0.1, 0.2, 0.3], "rpy_deg": [10.5, -20.25, 30.125]}
    assert pose_block(pose_from_xyz_rpy([1.23456789, 0, 0], [0, 0, 0]))["xyz_m"][0] == 1.234568


def test_quaternion_sign_convention():
    for rpy in ([179.0, 0, 0], [0, 0, 181.0], [90, 45, -170], [-179.5, 10, 20]):
        _, q = pose_to_mm_quat(pose_from_xyz_rpy([0, 0, 0], np.radians(rpy)))
        assert q[0] >= 0 and np.isclose(np.linalg.norm(q), 1.0)
    _, q = pose_to_mm_quat(pose_from_xyz_rpy([0, 0, 0], [0, 0, np.radians(200.0)]))
    assert np.allclose(q, [np.cos(np.radians(-80)), 0, 0, np.sin(np.radians(-80))])


def test_pose_fields_need_three_numbers():
    for data, field in (
        ({"xyz_m": [0, 0, 0], "tu_deg": [0, 0]}, "p.tu_deg"),
        ({"xyz_m": [0, 0], "tu_deg": [0, 0, 0]}, "p.xyz_m"),
        ({"xyz_m": [0, 0, 0], "rpy_deg": [0, 0]}, "p.rpy_deg"),
        ({"xyz_m": [0, 0], "rpy_deg": [0, 0, 0]}, "p.xyz_m"),
    ):
        with pytest.raises(ConfigError) as e:
            pose_field(Section("s.yaml", {"p": data}), "p")
        assert e.value.field == field and e.value.problem == "expected 3 numbers, got 2"


def test_adaptive_gain_bounds_and_ibvs_with_it():
    assert AdaptiveGain(0.5, 0.4, 0.0)(10.0) == pytest.approx(0.5)  # slope 0: a constant L0
    for bad in ((0.0, 0.4, 30), (-1, 0.4, 30), (4, 0.0, 30), (4, -1, 30), (4, 0.4, -0.5)):
        with pytest.raises(ValueError, match=r"adaptive gain needs L0 > 0, LINF > 0, SLOPE >= 0, got "):
            AdaptiveGain(*bad)
    with pytest.raises(ValueError, match=r"needs L0 \(the gain at zero error\) >= LINF, got 0.4 < 4$"):
        AdaptiveGain(0.4, 4.0, 30.0)  # lambda would fall below zero as x grows, without bound
    assert AdaptiveGain(0.4, 0.4, 30.0)(1e3) == 0.4  # equal: a constant, not refused
    g = AdaptiveGain(4.0, 0.4, 30.0)
    assert g(0.0) == 4.0 and g(0.05) == pytest.approx(3.6 * np.exp(-1.5 / 3.6) + 0.4)
    J = np.eye(8, 6) * 100.0
    e = np.array([5.0, -2, 1, 0, 3, 0, 0, 0])
    v = np.linalg.pinv(J) @ e  # (0.05, -0.02, 0.01, 0, 0.03, 0): largest 0.05
    assert np.allclose(IBVS(0.5, g).twist(e, np.zeros(8), None, J, 0.1), -g(0.05) * v)
    assert np.allclose(IBVS(0.5).twist(e, np.zeros(8), None, J, 0.1), -0.5 * v)


def test_smc_sign_term_is_zero_on_a_settled_feature():
    J = np.eye(8, 6) * 100.0
    f = np.array([1.0, 0, 0, 0, 0, 0, 0, 0])
    V = SMC(2.0, 3.0).twist(f, np.zeros(8), np.zeros(8), J, 0.1)
    assert np.allclose(V, np.linalg.pinv(J) @ (-2.0 * f - 3.0 * np.sign(f))) and np.all(np.isfinite(V))
    with pytest.raises(ValueError, match=r"depth ratio bounds must satisfy 0 < min <= max, got \(1.2, 1.1\)"):
        smc_gain_condition(1.0, 0.0, 1.0, (1.2, 1.1))


def test_twist_limits_scale_the_whole_twist():
    V = np.array([0.3, 0.4, 0.0, 0.0, 0.0, 6.0])  # |v| 0.5 m/s, |w| 6 rad/s
    out, ratio = scale_twist_to_limits(V, 1.0, 3.0)
    assert ratio == pytest.approx(2.0) and np.allclose(out, V / 2.0)
    out, ratio = scale_twist_to_limits(V, 0.25, None)
    assert ratio == pytest.approx(2.0) and np.allclose(out, V / 2.0)
    out, ratio = scale_twist_to_limits(V, None, 12.0)
    assert ratio == pytest.approx(0.5) and np.array_equal(out, V)
    out, ratio = scale_twist_to_limits(V, None, None)
    assert ratio == 0.0 and np.array_equal(out, V)
    B = np.stack([V, V / 4.0])
    out, ratio = scale_twist_to_limits(B, 1.0, 3.0)
    assert np.allclose(ratio, [2.0, 0.5]) and np.allclose(out, [V / 2.0, V / 4.0])


def test_plans_by_hand_at_their_edges():
    assert time_scaling("minimum_jerk", 1.5) == (1.0, 0.0) and time_scaling("linear", 1.5) == (1.0, 1.0)
    assert time_scaling("minimum_jerk", -1.0) == (0.0, 0.0)
    with pytest.raises(ValueError, match=r"unknown time scaling 'cubic' \(known: \('linear', 'minimum_jerk'\)\)"):
        time_scaling("cubic", 0.5)
    f0 = np.zeros(8)
    fd = np.tile([10.0, 4.0], 4)
    P = bezier_control_points(f0, fd, ((0.5, 0.2), (0.25, -0.5)))
    assert np.allclose(P[1].reshape(4, 2), [[5 - 0.8, 2 + 2]] * 4)  # f0 + 0.5 d + 0.2 perp, perp = (-4, 10)
    assert np.allclose(P[2].reshape(4, 2), [[2.5 + 2, 1 - 5]] * 4) and np.allclose(P[3], fd)
    with pytest.raises(ValueError) as e:
        Plan("zigzag", f0, fd, 1.0).shape(np.array([0.5]))
    assert str(e.value) == f"unknown trajectory 'zigzag' (known: {TRAJECTORIES})" and "'spline'" in str(e.value)
    with pytest.raises(ValueError) as e:
        make_plan("zigzag", f0, fd, 1.0)
    assert str(e.value) == f"unknown trajectory 'zigzag' (known: {', '.join(TRAJECTORIES)})" and "line, spline" in str(
        e.value
    )
    with pytest.raises(ValueError, match=r"unknown time scaling 'cubic' \(known: linear, minimum_jerk\)"):
        make_plan("line", f0, fd, 1.0, scaling="cubic")
    plan = make_plan("line", np.zeros((4, 2)), fd.reshape(4, 2), 1.0)
    assert plan.f0_px.shape == (8,) and plan.fd_px.shape == (8,) and plan.control_px is None


def test_plan_tables_hold_fd_and_rates_row_by_row():
    f0, fd = np.full(8, 0.1), np.full(8, 0.3)  # 0.1 + (0.3 - 0.1) is not 0.3 in floating point
    for kind in ("line", "spline"):
        plan = make_plan(kind, f0, fd, 2.0)
        g, dg = plan.table([0.0, 0.5, 1.0, 2.0, 3.0])
        assert g.shape == dg.shape == (5, 8)
        for k, t in enumerate([0.0, 0.5, 1.0]):
            assert np.allclose(g[k], plan.at(t)[0]) and np.allclose(dg[k], plan.at(t)[1])
        assert np.array_equal(g[3], fd) and np.array_equal(g[4], fd) and np.array_equal(dg[3:], np.zeros((2, 8)))


def test_the_pose_plan_runs_between_the_two_views():
    from cell.study.scenario import load_scenario

    scn = load_scenario("test3")
    plan = make_plan("pose", scn.f0_px, scn.fd_px, 2.0, camera=scn.camera, plate=scn.plate)
    assert np.allclose(plan.at(0.0)[0], scn.f0_px, atol=1.0) and np.array_equal(plan.at(2.0)[0], scn.fd_px)
    g, _ = plan.table([0.0, 1.0, 1.9])
    assert g.shape == (3, 8) and np.allclose(g[0], scn.f0_px, atol=1.0) and np.allclose(g[1], plan.at(1.0)[0])
    mid = g[1].reshape(4, 2)
    _, rms = pose_from_corners(scn.camera, scn.plate, mid)  # the plate seen from a pose on the way
    assert rms < 1e-6 and not np.allclose(mid, g[0].reshape(4, 2), atol=5.0)
    for kw in ({}, {"camera": scn.camera}, {"plate": scn.plate}):
        with pytest.raises(ValueError, match=r"^the pose plan needs the camera and the plate's size$"):
            make_plan("pose", scn.f0_px, scn.fd_px, 2.0, **kw)


def test_a_barrel_lens_draws_far_points_on_its_fold_radius():
    from cell.core.lens import distort_normalized, monotonic_radius

    lens = Camera(800.0, 800.0, 512.0, 512.0, 1024, 1024, "b", (-0.5, 0.0, 0.0, 0.0, 0.0))
    r_max = monotonic_radius(lens.dist)
    assert np.isfinite(r_max)
    P = np.array([[3.0, 0.0, 1.0], [0.0, 0.1, 1.0]])  # far out along x; near the axis
    uv = lens.project_image(P)
    want = distort_normalized(np.array([[r_max, 0.0], [0.0, 0.1]]), lens.dist) * 800.0 + 512.0
    assert np.allclose(uv, want)


def test_twist_limits_measure_v_and_w_apart():
    V = np.array([0.0, 0.0, 0.0, 4.0, 0.0, 0.0])  # a pure turn about x
    out, ratio = scale_twist_to_limits(V, 1.0, None)
    assert ratio == 0.0 and np.array_equal(out, V)
    out, ratio = scale_twist_to_limits(V, None, 2.0)
    assert ratio == pytest.approx(2.0) and np.allclose(out, V / 2.0)


def test_edges_of_the_gain_the_rounding_and_the_vector_time_scaling():
    assert AdaptiveGain(0.7, 0.7, 5.0)(0.0) == 0.7  # L0 = LINF: a constant, even at x = 0
    assert AdaptiveGain(1.4, 0.4, 2.0)(0.5) == pytest.approx(np.exp(-1.0) + 0.4)  # L0 - LINF = 1
    assert pose_block(pose_from_xyz_rpy([0, 0, 0], np.radians([10.123456, 0, 0])))["rpy_deg"][0] == 10.1235
    sigma, dsigma = time_scaling("minimum_jerk", np.array([-1.0, 0.5, 1.5]))
    assert np.allclose(sigma, [0.0, 0.5, 1.0]) and np.allclose(dsigma, [0.0, 1.875, 0.0])
    plan = make_plan("line", np.full(8, 0.7), np.full(8, 0.1), 1.0)  # 0.7 + (0.1 - 0.7) is not 0.1
    assert np.array_equal(plan.table([1.0, 2.0])[0], np.full((2, 8), 0.1))


def test_ik_never_answers_outside_the_joint_limits():
    # The camera pose of joint 1 at +-175 deg, 5 deg beyond Table 1's +-170: from that very q as the
    # seed, or from 10 deg inside, Newton's steps are clipped at the limit, so there is no answer
    # there (None), never the q beyond it.
    robot = _robot()
    for deg in (175.0, -175.0):
        q_true = np.radians([deg, 20, 20, 10, 50, 10])
        b_T_c = robot.fk_camera(q_true)
        for seed in (q_true, q_true - np.radians([np.sign(deg) * 10, 0, 0, 0, 0, 0])):
            q = robot.ik_camera(b_T_c, seed, max_iter=30)
            assert q is None or robot.within_limits(q)


def test_the_sign_deadband_and_the_smallest_quaternion_are_inclusive_edges():
    assert np.array_equal(sgn(np.array([SGN_DEADBAND_PX, -SGN_DEADBAND_PX, 2e-9, -2e-9])), [0, 0, 1, -1])
    assert np.array_equal(pose_from_mm_quat([0, 0, 0], [1e-9, 0, 0, 0]), np.eye(4))  # norm 1e-9: still a rotation
    with pytest.raises(ValueError, match="not a rotation quaternion"):
        pose_from_mm_quat([0, 0, 0], [9e-10, 0, 0, 0])


def test_ik_corrects_a_small_rotation_about_each_camera_axis():
    # The goal 1e-5 rad about the camera's x, y or z axis from the seed's own pose: IK's answer is
    # within its 1e-7 tolerance in rotation too (a test on part of the rotation error would stop at
    # the seed, 1e-5 rad off), with the camera centre where it was.
    robot = _robot()
    q0 = np.radians([0, 20, 20, 0, 50, 0])
    for axis in np.eye(3):
        turn = np.eye(4)
        turn[:3, :3] = expm(np.cross(np.eye(3), 1e-5 * axis))
        goal = robot.fk_camera(q0) @ turn
        q = robot.ik_camera(goal, q0)
        assert q is not None
        err = se3_log(np.linalg.inv(robot.fk_camera(q)) @ goal)
        assert np.linalg.norm(err[3:]) < 1e-7 and np.linalg.norm(err[:3]) < 1e-7


@pytest.mark.parametrize(
    "q_deg",
    [
        [-125.9, 121.5, 3.4, -87.6, -95.6, -81.6],  # shoulder far back, wrist turned under
        [-135.0, -27.7, -82.6, 229.1, -46.4, -179.5],  # joint 4 past +180, joint 6 near its end
        [40.6, -60.2, -108.8, 81.1, -68.0, 284.6],  # forearm folded, joint 6 past +270
    ],
)
@pytest.mark.slow
def test_ik_from_the_default_seeds_reaches_poses_far_from_the_first_seed(q_deg):
    # Camera poses of configurations inside Table 1's ranges, far from 'elbow up, wrist down': one of
    # ik_camera_any's default seeds leads Newton to a solution (any of the arm's solutions will do).
    robot = _robot()
    q_true = np.radians(q_deg)
    assert robot.within_limits(q_true)
    goal = robot.fk_camera(q_true)
    q = robot.ik_camera_any(goal)
    assert q is not None and robot.within_limits(q)
    assert np.allclose(robot.fk_camera(q), goal, atol=1e-6)
