"""The closed-loop simulator, the Table 4 metrics, and the study's bars (issue 2)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from cell.camera import load_camera
from cell.config import ConfigError
from cell.control import IBVS
from cell.metrics import compute_metrics, min_border_px, path_length_mm, settling_time
from cell.planning import make_plan
from cell.robot import robot_from_file
from cell.scenario import Scenario, load_scenario
from cell.sim import SimSettings, simulate
from cell.geometry import pose_from_xyz_rpy
from cell.study import run_case, table4_cases
from cell.target import Plate

CAM = load_camera("sim")


# --- metrics on hand-checkable cases --------------------------------------------------------

def test_settling_time_is_the_first_time_after_which_the_error_stays_below():
    t = np.arange(6) * 0.1
    assert settling_time(t, np.array([5, 0.5, 2, 0.9, 0.8, 0.1]), 1.0) == pytest.approx(0.3)
    assert settling_time(t, np.array([0.5] * 6), 1.0) == 0.0
    assert settling_time(t, np.array([5, 4, 3, 2, 1.5, 1.2]), 1.0) is None
    assert settling_time(t, np.array([5, 0.1, 0.1, np.nan, 0.1, 0.1]), 1.0) == pytest.approx(0.4)


def test_path_length_and_border_distance():
    assert path_length_mm(np.array([[0, 0, 0], [0.3, 0.4, 0], [0.3, 0.4, 1.2]])) == pytest.approx(1700.0)
    f = np.array([[10, 500, 1000, 20, 300, 300, 600, 600], [-4, 500, 1000, 20, 300, 300, 600, 600]], float)
    assert min_border_px(CAM, f[:1]) == pytest.approx(10.0)
    assert min_border_px(CAM, f) == pytest.approx(-4.0)


def test_compute_metrics_on_a_constructed_run():
    fd = np.array([712, 312, 712, 712, 312, 712, 312, 312], float)
    t = np.arange(4) * 0.5
    f = np.stack([fd + 10, fd + 0.5, fd + 0.2, fd])  # error norm: 28.3, 1.41, 0.57, 0 px
    pos = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.2, 0.1, 0]])
    m = compute_metrics(CAM, t, f, fd, pos, straight_mm=223.6, speed_ratio=np.array([0.2, 0.7, 0.1, np.nan]))
    assert m.settling_1px_s == pytest.approx(1.0)
    assert m.distance_mm == pytest.approx(300.0)
    assert m.min_border_px == pytest.approx(1024 - 722)  # corners 1-2 at u = 722 px in the first sample
    assert m.converged and m.peak_joint_speed_ratio == pytest.approx(0.7)
    # 1e-4 normalized is 0.08 px at f = 800 px: only the last sample is that close.
    assert m.settling_norm1e_4_s == pytest.approx(1.5)


# --- the free-flying camera against analytic cases --------------------------------------------

def _axial_scenario(z0: float, zd: float) -> Scenario:
    return Scenario(name="axial", camera=CAM, plate=Plate(0.1, 0.1), o_T_c0=pose_from_xyz_rpy([0, 0, -z0], [0, 0, 0]),
                    o_T_cd=pose_from_xyz_rpy([0, 0, -zd], [0, 0, 0]), b_T_o=np.eye(4), kp=0.9, ks=0.0)


def test_free_body_pure_translation_gives_a_straight_camera_path():
    scn = load_scenario("test1")  # a pure translation: no rotation at either end
    plan = make_plan("line", scn.f0_px, scn.fd_px, 4.0)
    log = simulate(scn, IBVS(lam=0.9), plan, SimSettings(body="free", run_s=15.0))
    p = log.o_T_c[:, :3, 3]
    d = (p[-1] - p[0]) / np.linalg.norm(p[-1] - p[0])
    off_line = np.linalg.norm((p - p[0]) - np.outer((p - p[0]) @ d, d), axis=1)
    # IBVS with the true depths drives a pure translation along a straight line (to the
    # accuracy of holding the twist over dt); the camera never turns.
    assert off_line.max() < 1e-3 * np.linalg.norm(p[-1] - p[0])
    assert np.allclose(log.o_T_c[:, :3, :3], np.eye(3), atol=1e-9)
    axial = _axial_scenario(0.8, 0.2)
    log = simulate(axial, IBVS(lam=0.9), make_plan("line", axial.f0_px, axial.fd_px, 1.0),
                   SimSettings(body="free", run_s=3.0))
    assert np.allclose(log.o_T_c[:, :2, 3], 0, atol=1e-12)  # along the optical axis, exactly


def test_proportional_law_with_the_true_interaction_matrix_decays_exponentially():
    scn = _axial_scenario(0.205, 0.2)  # a small displacement: the linearisation holds
    scn = Scenario(**{**scn.__dict__, "o_T_c0": pose_from_xyz_rpy([0.002, -0.001, -0.205], np.radians([0.5, -0.3, 1.0]))})
    dt, lam = 0.01, 2.0
    log = simulate(scn, IBVS(lam=lam), make_plan("line", scn.f0_px, scn.fd_px, 1.0), SimSettings(body="free", dt_s=dt, run_s=2.0))
    e = np.linalg.norm(log.f_px - log.fd_px, axis=1)
    k = np.arange(len(e))
    # Discrete form of e(t) = e0 exp(-lambda t) with the twist held over dt: e_k = e0 (1 - lambda dt)^k.
    assert np.allclose(e, e[0] * (1 - lam * dt) ** k, rtol=0.02)
    assert e[-1] < 0.02 * e[0]


def test_lost_features_stop_the_run():
    scn = load_scenario("test4")
    plan = make_plan("line", scn.f0_px, scn.fd_px, 4.0)
    log = simulate(scn, IBVS(lam=-0.5), plan, SimSettings(body="free", run_s=20.0))  # a law that drives away
    assert log.lost and len(log.t_s) < 201
    assert not CAM.in_view(log.f_px[-1].reshape(4, 2))


# --- the study's bars (issue 2) ------------------------------------------------------------------

@pytest.fixture(scope="module")
def table4():
    robot = robot_from_file()
    return {(c.test, c.controller, c.trajectory, c.disturbance, c.profile): run_case(c, robot=robot)
            for c in table4_cases()}


PAPER_SETTLING = {"test1": 5.4, "test2": 6.0, "test3": 5.3, "test4": 5.3}


@pytest.mark.parametrize("test", ["test1", "test2", "test3", "test4"])
def test_paper_profile_reproduces_the_proposed_controller(table4, test):
    m = table4[(test, "smc", "line", None, "paper")].metrics
    assert m.converged and m.min_border_px >= 0
    assert abs(m.settling_1px_s - PAPER_SETTLING[test]) <= 1.5
    if test != "test2":
        assert m.distance_mm <= 1.10 * m.straight_mm


@pytest.mark.parametrize("test", ["test1", "test2", "test3", "test4"])
def test_tuned_profile_beats_the_paper(table4, test):
    r = table4[(test, "smc", "line", None, "tuned")]
    m = r.metrics
    assert m.converged and m.settling_1px_s <= 1.5
    assert m.min_border_px >= 10.0
    assert m.peak_joint_speed_ratio <= 1.0
    if test != "test2":
        assert m.distance_mm <= 1.10 * m.straight_mm
    assert r.plan.duration_s < 4.0 and r.plan.scaling == "minimum_jerk"


def test_table4_rows_have_the_documented_keys(table4):
    row = next(iter(table4.values())).row()
    for key in ("test", "controller", "trajectory", "body", "disturbance", "profile", "settling_1px_s",
                "settling_norm1e-4_s", "distance_mm", "straight_mm", "min_border_px", "converged",
                "peak_joint_speed_ratio"):
        assert key in row
    assert {r.case.profile for r in table4.values()} == {"paper", "tuned"}
    assert {r.case.disturbance for r in table4.values()} == {None, "relative", "absolute"}


def test_deadbeat_gain_has_no_margin_for_an_absolute_depth_error(table4):
    """Z_hat = Z + 0.7 m at 0.2 m is a loop gain of 4.5: Kp dt = 1 over-corrects 3.5 times per step."""
    calm = table4[("test3", "smc", "line", None, "tuned")].metrics
    hit = table4[("test3", "smc", "line", "absolute", "tuned")].metrics
    assert hit.distance_mm > 1.5 * calm.distance_mm or not hit.converged


# --- the command line ---------------------------------------------------------------------------------

def run_cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "cell.cli", *args], capture_output=True, text=True, **kw)


def test_cli_simulate_writes_metrics_log_and_figures(tmp_path):
    out, js = tmp_path / "out", tmp_path / "m.json"
    r = run_cli("simulate", "test1", "--profile", "tuned", "--out", str(out), "--json", str(js))
    assert r.returncode == 0, r.stderr
    m = json.loads(js.read_text())
    assert m["test"] == "test1" and m["profile"] == "tuned" and m["steps"] > 5 and m["step_wall_ms"] > 0
    assert m["settling_1px_s"] <= 1.5
    assert json.loads((out / "metrics.json").read_text()) == m
    for name in ("image_trajectory.png", "velocity_errors.png", "cartesian_path.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header = (out / "log.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t_s" and "vx_m_s" in header and len((out / "log.csv").read_text().splitlines()) == m["steps"] + 1


def test_cli_bad_scenario_file_names_file_field_and_value(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\ninitial_px: [[1, 2], [3, 4], [5, 6]]\ndesired_px: [[712, 312], [712, 712], [312, 712], [312, 312]]\n")
    r = run_cli("simulate", str(bad), "--json", str(tmp_path / "x.json"))
    assert r.returncode == 2
    assert str(bad) in r.stderr and "initial_px" in r.stderr and "[[1, 2]" in r.stderr
    assert not (tmp_path / "x.json").exists()
    typo = tmp_path / "typo.yaml"
    typo.write_text((load_scenario("test1").source and open(load_scenario("test1").source).read()) + "gains_typo: 1\n")
    r = run_cli("simulate", str(typo))
    assert r.returncode == 2 and "gains_typo" in r.stderr
    r = run_cli("simulate", "test1", "--controller", "nope")
    assert r.returncode == 2 and "nope" in r.stderr


def test_scenario_with_explicit_poses(tmp_path):
    p = tmp_path / "poses.yaml"
    p.write_text("initial_pose: {xyz_m: [0.1, 0.0, -0.6], rpy_deg: [0, 0, 20]}\n"
                 "desired_pose: {xyz_m: [0.0, 0.0, -0.2], rpy_deg: [0, 0, 0]}\n")
    s = load_scenario(str(p))
    assert np.allclose(s.fd_px, [712, 312, 712, 712, 312, 712, 312, 312])
    assert s.straight_mm == pytest.approx(np.hypot(100, 400))
    with pytest.raises(ConfigError, match="initial_px"):
        p.write_text("desired_pose: {xyz_m: [0, 0, -0.2], rpy_deg: [0, 0, 0]}\n")
        load_scenario(str(p))
