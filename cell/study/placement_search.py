"""A grid search for the plate pose of config/placement.yaml (docs/simulation.md, "Where the plate is").

The paper does not say where the plate lies in the robot's base frame. The pose is searched on a
grid around the shipped one: the plate's position (x out from the base, y to its side, z its
height; m) and its fixed-axis roll (its tilt from face up: 180 deg is face up) and yaw (its turn
about the vertical; deg), its pitch held at the shipped value. Each grid point is scored by the
CASES, SMC, paper profile, robot body: Tests 1-3 along the line and Test 3's cubic spline:

- feasible: every case can start (the IRB 1200 reaches its initial camera pose), its first step
  asks every joint for at most its Table 1 speed (``SimLog.speed_ratio[0] <= 1``), and no case
  stops early (``stop_reason`` None);
- cost: the sum of Tests 1-3's line 1 px settling times (s, to the microsecond: they come in steps of the
  0.1 s sampling time, and a sum's last bits must not break a tie); a point that is not feasible,
  or a case that never settles, costs infinity;
- ties on cost (the settling times come in 0.1 s steps) go to the larger margin to the speed
  limits: the smaller largest first-step ratio of the three.

config/placement_search.json records the whole grid; tests/study/test_placement.py holds the record
to the code and the simulator, and rewrites it (``.venv/bin/python tests/study/test_placement.py``).
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from cell.base.files import atomic_write
from cell.core.geometry import pose_from_xyz_rpy
from cell.core.robot import robot_from_file
from cell.study.cases import Case, load_profile, run_case
from cell.study.scenario import load_scenario
from cell.study.sim import initial_joints

TESTS = ("test1", "test2", "test3")  # the cost: their SMC line settling times
#: The cases a point must run to the end, each starting within the joint speed limits (name:
#: experiment, trajectory; SMC, paper profile, robot body): the cost's, and Test 3's cubic spline,
#: the plan that asks the joints most (docs/simulation.md) and the first to fail where the plate
#: is turned badly.
CASES = {
    "test1": ("test1", "line"),
    "test2": ("test2", "line"),
    "test3": ("test3", "line"),
    "test3-spline": ("test3", "spline"),
}
#: The grid: the shipped pose and a step either side on each axis (25 mm; 2.5 deg of tilt,
#: 10 deg of turn). Axes in the order of config/placement.yaml's xyz_m and rpy_deg.
GRID = dict(
    x_m=(0.222, 0.247, 0.272),
    y_m=(-0.251, -0.226, -0.201),
    z_m=(-0.378, -0.353, -0.328),
    roll_deg=(171.0, 173.5, 176.0),
    yaw_deg=(208.3, 218.3, 228.3),
)
#: The plate's pitch (deg), the one angle held: the shipped pose's.
PITCH_DEG = 2.3
#: A first step asking a joint for more than this fraction of its speed limit is infeasible.
FIRST_STEP_LIMIT = 1.0


def plate_pose(point: dict) -> np.ndarray:
    """b_T_o of a grid point ({x_m, y_m, z_m, roll_deg, yaw_deg}), as config/placement.yaml reads it."""
    rpy = np.radians([point["roll_deg"], PITCH_DEG, point["yaw_deg"]])
    return pose_from_xyz_rpy([point["x_m"], point["y_m"], point["z_m"]], rpy)


def score(figures: dict) -> tuple[float, float]:
    """A grid point's ranking key from its figures (per case of CASES: settling_1px_s,
    first_step_ratio, stop_reason): (cost, largest first-step ratio), the cost infinite if it is not
    feasible."""
    ratios = [figures["first_step_ratio"][c] for c in CASES]
    worst = math.inf if None in ratios else max(ratios)
    settle = [figures["settling_1px_s"][t] for t in TESTS]
    feasible = worst <= FIRST_STEP_LIMIT and all(figures["stop_reason"][c] is None for c in CASES)
    return (round(math.fsum(settle), 6) if feasible and None not in settle else math.inf), worst


def evaluate(point: dict, scenarios: dict | None = None, robot=None, profile=None) -> dict:
    """Run the CASES with the plate at ``point``; its figures per case. A case whose initial camera
    pose the arm cannot reach has stop_reason "unreachable" and no other figure."""
    robot, profile = robot or robot_from_file(), profile or load_profile("paper")
    scenarios = scenarios or {t: load_scenario(t) for t in TESTS}
    b_T_o = plate_pose(point)
    fig = {k: {} for k in ("settling_1px_s", "first_step_ratio", "stop_reason")}
    for name, (t, trajectory) in CASES.items():
        scn = replace(scenarios[t], b_T_o=b_T_o)
        try:
            q0 = initial_joints(robot, b_T_o @ scn.o_T_c0, t)
        except ValueError:
            fig["settling_1px_s"][name], fig["first_step_ratio"][name] = None, None
            fig["stop_reason"][name] = "unreachable"
            continue
        case = Case(t, "smc", trajectory, "robot")
        res = run_case(case, scenario=scn, robot=robot, profile=profile, q0_rad=q0)
        first = float(res.log.speed_ratio[0])
        fig["settling_1px_s"][name] = res.metrics.settling_1px_s
        fig["first_step_ratio"][name] = first if math.isfinite(first) else None
        fig["stop_reason"][name] = res.metrics.stop_reason
    return fig


def search(grid: dict = GRID, progress=lambda done, total: None) -> list[dict]:
    """Every point of ``grid`` (axis -> values) scored, best first (see :func:`score_points`)."""
    return score_points([dict(zip(grid, values)) for values in itertools.product(*grid.values())], progress)


def score_points(points: list[dict], progress=lambda done, total: None) -> list[dict]:
    """Each point's row ({point, figures..., cost}), best first; ``progress(done, total)`` after
    each point."""
    robot, profile = robot_from_file(), load_profile("paper")
    scenarios = {t: load_scenario(t) for t in TESTS}
    rows = []
    for point in points:
        fig = evaluate(point, scenarios, robot, profile)
        cost, _ = score(fig)
        rows.append({"point": point, **fig, "cost": cost if math.isfinite(cost) else None})
        progress(len(rows), len(points))
    rows.sort(key=score)
    return rows


def write_record(path: Path, rows: list[dict], grid: dict = GRID) -> None:
    """The search as config/placement_search.json writes it: the grid, then a point a line (diffs
    read row by row), best first."""
    head = json.dumps(
        {"grid": {k: list(v) for k, v in grid.items()}, "pitch_deg": PITCH_DEG, "tests": list(TESTS), "cases": CASES}
    )
    body = ",\n".join(" " + json.dumps(r) for r in rows)
    atomic_write(path, f'{head[:-1]}, "rows": [\n{body}\n]}}\n'.encode())
