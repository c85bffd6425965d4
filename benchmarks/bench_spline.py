"""Readings of Test 3's cubic spline (eq. 14) against the paper's 7.9 s: the figures of docs/paper.md.

Every row runs the project's own simulator (cell/study/sim.py) on Test 3, robot body, the paper's
Kp 0.3, Ks 0.01, dt 0.1 s and T = 4 s unless the row says otherwise. What varies is the plan's
two free conditions per corner, its time scaling and the feedforward:

- the shipped reading (zero end slopes of y, x linear in t: cell/core/planning.py);
- end slopes chosen so that the plan's image velocity at t = 0 and at T lies in the range of
  eq. 3 (L(f0, Z0), L(fd, Zd)): eq. 13 fixes the four x rates, the two left-null directions of
  L are two conditions on the four y rates, and the least change from a preferred set of slopes
  (none, the chord's, half the chord's) picks the rest;
- the feedforward as the plan's forward difference over dt, and the error taken against the
  plan's next sample f(t + dt), alone and together;
- x timed to start and end at rest (cubic or minimum-jerk scaling), y kept the same cubic of x;
- equal end slopes a fraction of the chord's (the curves between this cubic and the line);
- the straight line itself, and the same plans at finer sampling or on the free camera.

Columns: settling time (the project's: the error to fd stays below 1 px), the peak joint speed
demanded over the run as a fraction of Table 1's limits (before the robot's scaling), the same
on the first step, the camera's path (the paper: spline 1321 mm, line 634 mm), |f - fd| at
t = T, and why a run stopped. A second table runs the two feedforward readings on the paper
profile's other proposed-controller rows of Table 4.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from cell.core.camera import interaction_matrix_px
from cell.core.control import make_controller
from cell.core.geometry import inv_T
from cell.core.planning import Plan, make_plan
from cell.core.robot import robot_from_file
from cell.study.cases import Case, case_metrics, load_profile, run_case, table4_cases
from cell.study.scenario import load_scenario
from cell.study.sim import free_body_limits, simulate

KP, KS = 0.3, 0.01  # the paper's gains for Test 3's spline


class SlopedSpline(Plan):
    """Eq. 14 with chosen end slopes: x = x0 + (xd - x0) s, y the cubic in s with y(0) = y0,
    y(1) = yd, dy/ds = m0 at s = 0 and m1 at s = 1 (px per unit s, (4,) each), s = scaling(t / T)
    (``cubic``: 3 tau^2 - 2 tau^3, besides planning.py's scalings). Zero slopes are the shipped
    spline, the chord's (yd - y0) the straight line. Plan's own at() and sampled_rate() run it, one
    time at a time (what the simulator asks; not Plan.table)."""

    def __init__(self, f0_px, fd_px, duration_s: float, scaling: str, m0_px, m1_px):
        super().__init__("spline", f0_px, fd_px, duration_s, scaling)
        object.__setattr__(self, "m0_px", np.asarray(m0_px, float))  # Plan is frozen
        object.__setattr__(self, "m1_px", np.asarray(m1_px, float))

    def shape(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        x0, y0 = self.f0_px[0::2], self.f0_px[1::2]
        x1, y1 = self.fd_px[0::2], self.fd_px[1::2]
        s2, s3 = s * s, s * s * s
        y = (
            (2 * s3 - 3 * s2 + 1) * y0
            + (s3 - 2 * s2 + s) * self.m0_px
            + (3 * s2 - 2 * s3) * y1
            + (s3 - s2) * self.m1_px
        )
        dy = (6 * s2 - 6 * s) * (y0 - y1) + (3 * s2 - 4 * s + 1) * self.m0_px + (3 * s2 - 2 * s) * self.m1_px
        g, dg = np.empty(8), np.empty(8)
        g[0::2], g[1::2] = x0 + (x1 - x0) * s, y
        dg[0::2], dg[1::2] = x1 - x0, dy
        return g, dg

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        if self.scaling != "cubic":
            return super().at(t_s)
        if t_s >= self.duration_s:  # the textbook cubic time scaling, at rest at both ends
            return self.fd_px, np.zeros(8)
        tau = max(t_s / self.duration_s, 0.0)
        g, dg = self.shape(tau * tau * (3 - 2 * tau))
        return g, dg * 6 * tau * (1 - tau) / self.duration_s


class AimAhead:
    """A plan read one sample ahead: the law's error is taken against f(t + dt) and its
    feedforward is the rate there (what a sampled tracker aims at)."""

    def __init__(self, plan: Plan, dt_s: float):
        self.plan, self.dt_s = plan, dt_s
        self.fd_px, self.duration_s = plan.fd_px, plan.duration_s

    def at(self, t_s: float):
        return self.plan.at(t_s + self.dt_s)

    def sampled_rate(self, t_s: float, dt_s: float) -> np.ndarray:
        return self.plan.sampled_rate(t_s + self.dt_s, dt_s)


def realizable_slopes(scn, f_px: np.ndarray, Z_m: np.ndarray, prefer_px: np.ndarray) -> np.ndarray:
    """End slopes dy/ds (4,) nearest ``prefer_px`` for which the image velocity (eq. 13's x rates,
    these y rates) / T lies in the range of eq. 3 at (f, Z): a velocity some camera twist produces
    (the condition is linear and homogeneous in the rates, so T drops out)."""
    U = np.linalg.svd(interaction_matrix_px(scn.camera, f_px, Z_m), full_matrices=True)[0]
    N = U[:, 6:]  # (8, 2): the image velocities no twist produces are the span of these
    dx = scn.fd_px[0::2] - scn.f0_px[0::2]
    # N^T (dx, m) / T = 0 is two linear conditions on m; the least-norm change from prefer meets them
    rhs = -(N[0::2].T @ dx) - N[1::2].T @ prefer_px
    return prefer_px + np.linalg.pinv(N[1::2].T) @ rhs


def measure(scn, robot, base, plan, *, feedforward="analytic", dt_s=0.1, body="robot", aim_ahead=False) -> dict:
    """One run of ``plan`` with the settings of the shipped spline row, changed as asked."""
    settings = replace(base.settings, feedforward=feedforward, dt_s=dt_s, body=body)
    if body == "free":
        settings = replace(settings, **{**free_body_limits(), "max_linear_m_s": 100.0, "max_angular_rad_s": 100.0})
    log = simulate(
        scn,
        make_controller("smc", KP, KS),
        AimAhead(plan, dt_s) if aim_ahead else plan,
        settings,
        robot if body == "robot" else None,
        base.log.q_rad[0] if body == "robot" else None,
    )
    m = case_metrics(scn, log, robot if body == "robot" else None)
    k_T = int(round(plan.duration_s / dt_s))
    return dict(
        settle=m.settling_1px_s,
        peak=m.peak_joint_speed_ratio,
        first=float(log.speed_ratio[0]),
        dist=m.distance_mm,
        e_T=float(np.linalg.norm(log.f_px[k_T] - scn.fd_px)) if k_T < len(log.t_s) else float("nan"),
        stop=log.stop_reason or "",
    )


def readings(scn, robot, base) -> list[tuple[str, dict]]:
    """(name, figures) of every reading measured."""
    T = base.plan.duration_s
    dy = scn.fd_px[1::2] - scn.f0_px[1::2]
    zero = np.zeros(4)
    Z0, Zd = (scn.plate.depths_m(inv_T(p)) for p in (scn.o_T_c0, scn.o_T_cd))

    def sloped(m0, m1, scaling="linear"):
        return SlopedSpline(scn.f0_px, scn.fd_px, T, scaling, m0, m1)

    def realizable(prefer):
        return sloped(realizable_slopes(scn, scn.f0_px, Z0, prefer), realizable_slopes(scn, scn.fd_px, Zd, prefer))

    shipped, line = base.plan, sloped(dy, dy)
    rows = [
        ("shipped: zero end slopes, linear time", measure(scn, robot, base, shipped)),
        ("1 realizable ends, least-norm slopes", measure(scn, robot, base, realizable(zero))),
        ("1 realizable ends, nearest half chord", measure(scn, robot, base, realizable(0.5 * dy))),
        ("1 realizable ends, nearest the chord", measure(scn, robot, base, realizable(dy))),
        ("2 shipped, forward-difference ff", measure(scn, robot, base, shipped, feedforward="sampled")),
        ("2 shipped, error against f(t+dt)", measure(scn, robot, base, shipped, aim_ahead=True)),
        ("2 shipped, both", measure(scn, robot, base, shipped, feedforward="sampled", aim_ahead=True)),
        ("3 zero-slope path, cubic time", measure(scn, robot, base, sloped(zero, zero, "cubic"))),
        ("3 zero-slope path, minimum jerk", measure(scn, robot, base, sloped(zero, zero, "minimum_jerk"))),
        (
            "3 same, forward-difference ff",
            measure(scn, robot, base, sloped(zero, zero, "minimum_jerk"), feedforward="sampled"),
        ),
    ]
    for a in (0.25, 0.5, 0.6, 0.7, 0.8, 0.9):
        rows.append((f"4 equal end slopes {a:g} x chord", measure(scn, robot, base, sloped(a * dy, a * dy))))
    rows += [
        (
            "4 0.8 x chord, both ff readings",
            measure(scn, robot, base, sloped(0.8 * dy, 0.8 * dy), feedforward="sampled", aim_ahead=True),
        ),
        ("line (eq. 13)", measure(scn, robot, base, line)),
        ("line, error against f(t+dt)", measure(scn, robot, base, line, aim_ahead=True)),
        ("line, minimum jerk", measure(scn, robot, base, sloped(dy, dy, "minimum_jerk"))),
    ]
    for dt in (0.05, 0.02, 0.01):
        rows.append((f"line, dt {dt:g} s", measure(scn, robot, base, line, dt_s=dt)))
    rows += [
        ("shipped, dt 0.01 s", measure(scn, robot, base, shipped, dt_s=0.01)),
        ("4 0.8 x chord, dt 0.01 s", measure(scn, robot, base, sloped(0.8 * dy, 0.8 * dy), dt_s=0.01)),
        ("shipped, free camera, no caps", measure(scn, robot, base, shipped, body="free")),
        ("shipped, free camera, no caps, dt 0.01 s", measure(scn, robot, base, shipped, body="free", dt_s=0.01)),
    ]
    return rows


def other_rows(robot) -> list[tuple[Case, float | None, float | None, float | None]]:
    """The paper profile's proposed-controller rows of Table 4: settling (s) as shipped, with the
    forward-difference feedforward, and with the error against f(t + dt)."""
    sampled = replace(load_profile("paper"), feedforward="sampled")
    out = []
    for case in table4_cases():
        if case.profile != "paper" or case.controller != "smc":
            continue
        a = run_case(case, robot=robot)
        b = run_case(case, robot=robot, profile=sampled)
        log = simulate(
            a.scenario,
            make_controller("smc", a.gains["kp"], a.gains["ks"]),
            AimAhead(a.plan, a.settings.dt_s),
            a.settings,
            robot,
            a.log.q_rad[0],
        )
        c = case_metrics(a.scenario, log, robot).settling_1px_s
        out.append((case, a.metrics.settling_1px_s, b.metrics.settling_1px_s, c))
    return out


def _s(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"


def main() -> None:
    scn, robot = load_scenario("test3"), robot_from_file()
    base = run_case(Case("test3", "smc", "spline"), scenario=scn, robot=robot)
    zero = SlopedSpline(scn.f0_px, scn.fd_px, base.plan.duration_s, "linear", np.zeros(4), np.zeros(4))
    t = np.linspace(0.0, base.plan.duration_s, 41)
    same = max(float(np.max(np.abs(np.subtract(zero.at(x), base.plan.at(x))))) for x in t)
    assert same < 1e-9, f"zero end slopes should be the shipped spline (cell/core/planning.py), off by {same} px"
    Z0 = scn.plate.depths_m(inv_T(scn.o_T_c0))
    L0 = interaction_matrix_px(scn.camera, scn.f0_px, Z0)
    for name, plan in (("shipped spline", base.plan), ("line", make_plan("line", scn.f0_px, scn.fd_px, 4.0))):
        v = plan.at(0.0)[1]
        V = np.linalg.lstsq(L0, v, rcond=None)[0]
        off = np.linalg.norm(L0 @ V - v)
        print(f"{name} at t = 0: {np.linalg.norm(v):.0f} px/s asked, {off:.1f} px/s of it no twist gives", end=" ")
        print(
            f"(eq. 3 at f0, Z0); least-squares twist {np.linalg.norm(V[:3]):.2f} m/s, {np.linalg.norm(V[3:]):.2f} rad/s"
        )
    print("\nTest 3 spline readings: robot body, Kp 0.3, Ks 0.01, dt 0.1 s, T 4 s unless named")
    print("(to settle by 7.9 s / 9.9 s the error at T must be below 3.3 / 6.0 px: 0.97 a step after T;")
    print(" settle -: not below 1 px to the end of the 20 s run, or stopped, as the last column says)")
    print(f"{'reading':44s} {'settle s':>8} {'peak/lim':>8} {'1st/lim':>7} {'path mm':>7} {'|e(T)| px':>9}  stop")
    for name, r in readings(scn, robot, base):
        peak = "-" if r["peak"] is None else f"{r['peak']:.2f}"
        first = "-" if not np.isfinite(r["first"]) else f"{r['first']:.2f}"
        e_T = "-" if not np.isfinite(r["e_T"]) else f"{r['e_T']:.1f}"
        print(f"{name:44s} {_s(r['settle']):>8} {peak:>8} {first:>7} {r['dist']:7.0f} {e_T:>9}  {r['stop']}")
    print("\nOther proposed-controller rows, paper profile: settling s (shipped / forward difference / f(t+dt))")
    for case, a, b, c in other_rows(robot):
        print(f"  {case.test:6s} {case.trajectory:7s} {case.disturbance or '':9s} {_s(a):>5} {_s(b):>5} {_s(c):>5}")


if __name__ == "__main__":
    main()
