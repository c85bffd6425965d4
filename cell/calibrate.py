"""Calibration of the PD-SMC baseline's gains (NOTES.md): the paper gives none.

A grid search for the gains whose undisturbed settling times (1 px, robot body,
paper profile) come nearest the paper's 12.3 / 14.7 / 10.8 s on Tests 1-3, in the
sense of the summed squared log ratio. The grid keeps both the derivative and the
switching term on (Kd > 0, eta > 0): with either off the law is no longer a PD-SMC
(Kd = eta = 0 is eq. 5's IBVS with lambda = Kp, which settles about as near).
``cell calibrate-pdsmc`` prints the best gains and their settling times;
config/profiles.yaml holds the first of them.
"""

from __future__ import annotations

import itertools
import math

import typer

from .robot import robot_from_file
from .scenario import load_scenario
from .study import PAPER_TABLE4, Case, PDSMCGains, load_profile, run_case

GRID = dict(kp=(0.3, 0.4, 0.5, 0.6, 0.8), kd=(0.02, 0.05), eta=(2.0, 5.0, 10.0), phi=(20.0, 50.0, 100.0))
TESTS = ("test1", "test2", "test3")


def calibrate(grid: dict = GRID) -> list[tuple[float, PDSMCGains, dict]]:
    """Every grid point's (cost, gains, settling per test), best first."""
    robot, prof = robot_from_file(), load_profile("paper")
    scenarios = {t: load_scenario(t) for t in TESTS}
    out = []
    for kp, kd, eta, phi in itertools.product(grid["kp"], grid["kd"], grid["eta"], grid["phi"]):
        gains = PDSMCGains(kp, kd, eta, phi)
        settle, cost = {}, 0.0
        for t in TESTS:
            m = run_case(Case(t, "pd-smc"), scenario=scenarios[t], robot=robot, profile=prof, pdsmc=gains).metrics
            settle[t] = m.settling_1px_s
            target = PAPER_TABLE4[(t, "pd-smc", "line", False)][0]
            cost += math.inf if m.settling_1px_s is None or not m.converged else math.log(m.settling_1px_s / target) ** 2
        out.append((cost, gains, settle))
    out.sort(key=lambda r: r[0])
    return out


def calibrate_pdsmc_cmd(top: int = typer.Option(5, help="How many of the best grid points to print.")) -> None:
    """Search PD-SMC gains that reproduce the paper's PD-SMC settling times (Tests 1-3)."""
    rows = calibrate()
    targets = " / ".join(f"{PAPER_TABLE4[(t, 'pd-smc', 'line', False)][0]}" for t in TESTS)
    typer.echo(f"paper's PD-SMC settling (s), tests 1-3: {targets}")
    for cost, g, settle in rows[:top]:
        s = " / ".join("-" if settle[t] is None else f"{settle[t]:.1f}" for t in TESTS)
        typer.echo(f"kp={g.kp} kd={g.kd} eta={g.eta} phi={g.phi}: settling {s} s (cost {cost:.4f})")
