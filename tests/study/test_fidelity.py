"""Fidelity to the peers: ViSP's 4-point tutorial and Corke's IBVS from the command line,
each checked against an independent re-implementation here or the peer's published count."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from cell.cli.app import app
from cell.core.control import AdaptiveGain
from cell.study.cases import Case, RunOptions, run_case
from cell.study.scenario import load_scenario


def run_cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "cell.cli", *args], capture_output=True, text=True, **kw)


def _hat(V):
    """The 4x4 twist matrix, for scipy's expm (a second way to the SE(3) exponential)."""
    v, w = V[:3], V[3:]
    return np.array([[0, -w[2], w[1], v[0]], [w[2], 0, -w[0], v[1]], [-w[1], w[0], 0, v[2]], [0, 0, 0, 0]])


def _visp_replica(interaction: str, adaptive=None, lam=0.5, dt=0.04, stop=1e-4) -> int:
    """ViSP's tutorial loop written from its description: normalized point features, L of each
    point written out, np.linalg.pinv, the camera moved by expm; the count includes the step
    that meets e.e < stop."""
    P = np.array([[-0.1, -0.1, 0], [0.1, -0.1, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0]])

    def features(cMo):
        c = P @ cMo[:3, :3].T + cMo[:3, 3]
        return c[:, :2] / c[:, 2:], c[:, 2]

    def L_of(xy, Z):
        rows = []
        for (x, y), z in zip(xy, Z):
            rows += [[-1 / z, 0, x / z, x * y, -(1 + x * x), y], [0, -1 / z, y / z, 1 + y * y, -x * y, -x]]
        return np.array(rows)

    cMo = np.eye(4)
    cMo[:3, :3] = Rotation.from_rotvec(np.radians([10, -10, 50])).as_matrix()
    cMo[:3, 3] = [0.15, -0.1, 1.0]
    cdMo = np.eye(4)
    cdMo[2, 3] = 0.75
    sd, Zd = features(cdMo)
    Ld = L_of(sd, Zd)
    wMo, wMc = cMo, np.eye(4)
    for k in range(1000):
        s, Z = features(np.linalg.inv(wMc) @ wMo)
        e = (s - sd).reshape(-1)
        L = {"current": L_of(s, Z), "desired": Ld, "mean": 0.5 * (L_of(s, Z) + Ld)}[interaction]
        v1 = np.linalg.pinv(L) @ e
        if adaptive is None:
            g = lam
        else:
            l0, linf, slope = adaptive
            g = (l0 - linf) * np.exp(-slope * np.abs(v1).max() / (l0 - linf)) + linf
        if e @ e < stop:
            return k + 1
        wMc = wMc @ expm(_hat(-g * v1) * dt)
    raise AssertionError("the replica never met the stop rule")


@pytest.mark.slow
def test_visp_tutorial_from_the_cli_counts_as_visp(tmp_path):
    js = tmp_path / "v.json"
    r = run_cli(
        "simulate",
        "visp-4pts",
        "--body",
        "free",
        "--controller",
        "ibvs",
        "--dt",
        "0.04",
        "--gain",
        "0.5",
        "--stop-sumsquare",
        "1e-4",
        "--json",
        str(js),
    )
    assert r.returncode == 0, r.stdout + r.stderr
    m = json.loads(js.read_text())
    assert abs(m["iterations"] - 191) <= 2 and m["stop_reason"] == "stop_rule" and m["converged"]
    assert m["iterations"] == _visp_replica("current") == m["steps"]
    assert "the stop rule was met" in r.stdout


@pytest.mark.parametrize(
    "interaction, adaptive", [("current", (4, 0.4, 30)), ("desired", None), ("mean", None), ("mean", (4, 0.4, 30))]
)
@pytest.mark.slow
def test_visp_interaction_choices_and_adaptive_gain_match_a_replica(interaction, adaptive):
    opts = RunOptions(
        dt_s=0.04,
        gain=0.5,
        interaction=interaction,
        stop_sumsquare=1e-4,
        adaptive=None if adaptive is None else AdaptiveGain(*adaptive),
    )
    res = run_case(Case("visp-4pts", "ibvs", body="free"), options=opts)
    assert res.log.iterations == _visp_replica(interaction, adaptive)
    if (interaction, adaptive) == ("current", (4, 0.4, 30)):
        assert abs(res.log.iterations - 91) <= 2


def test_the_visp_scenario_is_the_tutorials_geometry():
    scn = load_scenario("visp-4pts")
    c_T_o = np.linalg.inv(scn.o_T_c0)
    assert np.allclose(c_T_o[:3, 3], [0.15, -0.1, 1.0])
    assert np.allclose(Rotation.from_matrix(c_T_o[:3, :3]).as_rotvec(), np.radians([10, -10, 50]))
    assert np.allclose(scn.o_T_cd[:3, 3], [0, 0, -0.75]) and np.allclose(scn.o_T_cd[:3, :3], np.eye(3))
    assert scn.plate.width_m == scn.plate.height_m == 0.2


@pytest.mark.parametrize("test, corke", [("test1", 76), ("test2", 74), ("test3", 81), ("test4", 81)])
def test_corke_settings_give_corkes_iteration_counts(test, corke):
    """Corke's toolbox at lambda dt = 0.09, eterm 0.5 px, free camera: 76/74/81/81 iterations."""
    opts = RunOptions(dt_s=0.1, gain=0.9, stop_px=0.5, max_linear_m_s=100.0, max_angular_rad_s=100.0)
    log = run_case(Case(test, "ibvs", body="free"), options=opts).log  # the command line's path
    assert log.stop_reason == "stop_rule" and log.iterations == corke
    err = np.linalg.norm(log.f_px - log.fd_px, axis=1)
    assert err[-1] < 0.5 <= err[-2]  # stopped at the first step below the threshold


def test_adaptive_gain_at_zero_at_infinity_and_its_slope():
    g = AdaptiveGain(4.0, 0.4, 30.0)
    assert g(0.0) == pytest.approx(4.0) and g(1e3) == pytest.approx(0.4)
    h = 1e-7
    assert (g(h) - g(0.0)) / h == pytest.approx(-30.0, rel=1e-4)
    # (4 - 0.4) exp(-30 * 0.1 / 3.6) + 0.4, by hand
    assert g(0.1) == pytest.approx(3.6 * np.exp(-3.0 / 3.6) + 0.4)
    assert AdaptiveGain(0.7, 0.7, 5.0)(3.0) == 0.7
    for bad in ((0, 0.4, 30), (4, -1, 30), (4, 0.4, -1)):
        with pytest.raises(ValueError):
            AdaptiveGain(*bad)


@pytest.mark.parametrize(
    "args, says",
    [
        (["--adaptive-gain", "4,0.4"], "--adaptive-gain 4,0.4"),
        (
            ["--adaptive-gain", "0.4,4,30"],
            "--adaptive-gain 0.4,4,30: adaptive gain needs L0 (the gain at zero error) >= LINF, got 0.4 < 4",
        ),
        (["--interaction", "both"], "--interaction both"),
        (["--dt", "0"], "--dt 0"),
        (["--controller", "smc", "--adaptive-gain", "4,0.4,30"], "adaptive gain is for the ibvs"),
        (["--controller", "pd-smc", "--gain", "2"], "--gain"),
    ],
)
def test_cli_bad_visp_options_are_bad_input(args, says):
    r = CliRunner().invoke(app, ["simulate", "visp-4pts", "--body", "free", "--controller", "ibvs", *args])
    assert r.exit_code == 2 and says in r.stderr and isinstance(r.exception, (SystemExit, type(None)))


# --- the tuned profile ------------------------------------------------------------------


def test_the_tuned_run_outlasts_its_plan_by_the_settling_margin():
    from dataclasses import replace

    from cell.study.cases import load_profile

    prof = replace(load_profile("tuned"), run_s=0.5, speed_use=0.3)  # a slow plan, longer than run_s
    res = run_case(Case("test1", profile="tuned"), profile=prof)
    T = res.plan.duration_s
    assert T > 1.0 and res.log.t_s[-1] == pytest.approx(T + prof.settle_margin_s)
    assert res.metrics.converged and res.metrics.settling_1px_s <= T + 0.5


@pytest.mark.parametrize(
    "change, says",
    [
        (dict(max_duration_s=0.5), "joint 2 moves 75 deg at most 0.9 of its 240 deg/s"),
        (dict(max_duration_s=0.9), "the joints ask 1.07 of Table 1's speed limits (joint 2, 240 deg/s)"),
        (dict(fov_margin_px=400.0, max_duration_s=1.2), "comes within"),
    ],
)
def test_a_refused_tuned_start_names_the_limit(change, says):
    from dataclasses import replace

    from cell.study.cases import load_profile

    with pytest.raises(ValueError) as e:
        run_case(Case("test1", profile="tuned"), profile=replace(load_profile("tuned"), **change))
    assert "no plan duration" in str(e.value) and says in str(e.value)


def test_the_tuned_profile_runs_the_free_body_within_the_camera_limits():
    res = run_case(Case("test3", profile="tuned", body="free"))
    lim = res.settings
    assert lim.max_linear_m_s and lim.max_angular_rad_s  # config/free_body.yaml's caps
    V = res.log.V[np.all(np.isfinite(res.log.V), axis=1)]
    assert np.linalg.norm(V[:, :3], axis=1).max() <= lim.max_linear_m_s * 1.0001
    assert np.nanmax(res.log.twist_ratio) <= 0.9 and res.metrics.converged
    assert res.log.t_s[-1] >= res.plan.duration_s + 2.0


def test_the_free_body_caps_from_the_command_line_scale_the_whole_twist():
    opts = RunOptions(dt_s=0.04, gain=0.5, stop_sumsquare=1e-4, max_linear_m_s=0.05, max_angular_rad_s=0.2)
    res = run_case(Case("visp-4pts", "ibvs", body="free"), options=opts)
    V = res.log.V[np.all(np.isfinite(res.log.V), axis=1)]
    v, w = np.linalg.norm(V[:, :3], axis=1), np.linalg.norm(V[:, 3:], axis=1)
    assert v.max() <= 0.05 * (1 + 1e-9) and w.max() <= 0.2 * (1 + 1e-9)
    k = int(np.nanargmax(res.log.twist_ratio))  # the most scaled step keeps its direction, at a cap
    assert res.log.twist_ratio[k] > 1 and max(v[k] / 0.05, w[k] / 0.2) == pytest.approx(1.0)
    assert res.log.iterations > 192 and res.settings.max_linear_m_s == 0.05
