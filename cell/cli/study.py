"""``cell simulate`` and ``cell calibrate-pdsmc``: the simulation study from the command line (a
case's files: cell/cli/case_outputs.py). The study's modules are imported when a command runs, not
for its --help."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from cell.cli.case_outputs import fmt, metrics_record, peak_camera_speed, write_case_outputs
from cell.cli.common import check_output_dir, check_output_file, fail, write_output

if TYPE_CHECKING:
    from cell.study.cases import Case, CaseResult, RunOptions
    from cell.study.duration import NoPlanDuration


def _run_options(
    dt, gain, interaction, adaptive_gain, stop_sumsquare, stop_px, max_linear=None, max_angular=None
) -> RunOptions:
    """The ViSP/Corke options of ``cell simulate``, checked before any work (exit 2 naming the option)."""
    from cell.core.control import AdaptiveGain
    from cell.core.task import INTERACTIONS
    from cell.study.cases import RunOptions

    for name, value in (
        ("--dt", dt),
        ("--gain", gain),
        ("--stop-sumsquare", stop_sumsquare),
        ("--stop-px", stop_px),
        ("--max-linear", max_linear),
        ("--max-angular", max_angular),
    ):
        if value is not None and not value > 0:  # also NaN
            fail(f"{name} {value}: must be > 0")
    if interaction not in INTERACTIONS:
        fail(f"--interaction {interaction}: must be one of {', '.join(INTERACTIONS)}")
    adaptive = None
    if adaptive_gain is not None:
        try:
            values = [float(v) for v in adaptive_gain.split(",")]
        except ValueError:
            values = []
        if len(values) != 3:
            fail(f"--adaptive-gain {adaptive_gain}: expected L0,LINF,SLOPE, three numbers")
        try:
            adaptive = AdaptiveGain(*values)
        except ValueError as exc:
            fail(f"--adaptive-gain {adaptive_gain}: {exc}")
    return RunOptions(
        dt_s=dt,
        gain=gain,
        interaction=interaction,
        adaptive=adaptive,
        stop_sumsquare=stop_sumsquare,
        stop_px=stop_px,
        max_linear_m_s=max_linear,
        max_angular_rad_s=max_angular,
    )


def simulate_cmd(
    scenario: str = typer.Argument(..., help="A built-in scenario (test1..test4, test3-disturbance) or a YAML path."),
    controller: str = typer.Option("smc", help="smc (eq. 11), pd-smc (baseline) or ibvs (eq. 5)."),
    trajectory: str = typer.Option(
        "line",
        help="line, spline or bezier (eqs. 13-16), or pose (the camera pose "
        "interpolated between the two views, docs/sweep.md).",
    ),
    body: str = typer.Option("robot", help="robot (IRB 1200 carries the camera) or free (free-flying camera)."),
    profile: str = typer.Option("paper", help="paper (section 5.1) or tuned (docs/simulation.md)."),
    disturbance: str | None = typer.Option(
        None, help="Depth disturbance: relative (Z_hat = 1.7 Z) or absolute (Z_hat = Z + 0.7 m), 1-2 s."
    ),
    out: Path | None = typer.Option(None, help="Write log.csv, metrics.json and the figures here."),
    json_path: Path | None = typer.Option(
        None, "--json", help="Write the metrics (a table4 row + steps, iterations, step_wall_ms) here."
    ),
    dt: float | None = typer.Option(None, "--dt", help="Sampling time in s (default: the profile's)."),
    gain: float | None = typer.Option(
        None, help="lambda for ibvs or Kp for smc, 1/s (default: the scenario's or the profile's)."
    ),
    interaction: str = typer.Option(
        "current",
        help="The interaction matrix (eq. 3): at the current features "
        "and depths, at the desired ones, or their mean (ViSP's "
        "CURRENT, DESIRED, MEAN).",
    ),
    adaptive_gain: str | None = typer.Option(
        None, help="L0,LINF,SLOPE: ViSP's adaptive lambda for ibvs, (L0 - LINF) exp(-SLOPE x / (L0 - LINF)) + LINF."
    ),
    stop_sumsquare: float | None = typer.Option(
        None, help="End the run at the first step whose normalized error has e.e below this (ViSP's rule)."
    ),
    stop_px: float | None = typer.Option(
        None, help="End the run at the first step whose error norm is below this many px (Corke's eterm)."
    ),
    max_linear: float | None = typer.Option(
        None,
        help="Free body: the camera's speed cap in m/s (default: "
        "config/free_body.yaml's; the twist is scaled as a whole).",
    ),
    max_angular: float | None = typer.Option(
        None, help="Free body: the camera's rotation speed cap in rad/s (default: config/free_body.yaml's)."
    ),
) -> None:
    """Simulate one case and print its Table 4 metrics.

    Exit codes: 0 the run converged (settled below 1 px or met its stop rule, every feature kept in view); 1 it did not (the summary says why: never settled, a feature left the image, a joint reached its limit), or the tuned profile refused the start (no plan duration within its limits: the message names the limit, --json has it as refused_limit and reason); 2 bad input (the message names the file, the field and the value).
    """
    check_output_dir(out, "--out")
    check_output_file(json_path, "--json")
    options = _run_options(dt, gain, interaction, adaptive_gain, stop_sumsquare, stop_px, max_linear, max_angular)
    res = _run_scenario(scenario, (controller, trajectory, body, disturbance, profile), options, json_path, out)
    ruled = options.stop_sumsquare is not None or options.stop_px is not None
    _print_metrics(res)
    _print_ending(res, ruled)
    _write_results(res, json_path, out)
    if not res.metrics.converged or (ruled and res.metrics.stop_reason != "stop_rule"):
        raise typer.Exit(1)


def _run_scenario(scenario: str, how: tuple, options, json_path: Path | None, out: Path | None) -> CaseResult:
    """Run the scenario (a name or a YAML path) as ``how`` = (controller, trajectory, body,
    disturbance, profile) says; a start the profile refuses is reported and exits 1, bad input 2."""
    from cell.study.cases import Case, run_case
    from cell.study.duration import NoPlanDuration
    from cell.study.scenario import load_scenario

    try:
        scn = load_scenario(scenario)
        case = Case(scn.name, *how)
        return run_case(case, scenario=scn, options=options)
    except NoPlanDuration as exc:  # a result, not bad input: this start is beyond the profile's limits
        _refused(case, exc, json_path, out)
    except ValueError as exc:  # a ConfigError too: the message names file, field and value
        fail(str(exc))


def _write_results(res: CaseResult, json_path: Path | None, out: Path | None) -> None:
    """The metrics to ``--json``, the log, metrics and figures to ``--out`` (each if given)."""
    if json_path is not None:
        write_output(json_path, (json.dumps(metrics_record(res), indent=1) + "\n").encode())
    if out is not None:
        write_case_outputs(res, out)
        typer.echo(
            f"  wrote {out}/ (log.csv, metrics.json, image_trajectory.png, error_norm.png, "
            "velocity_errors.png, cartesian_path.png, image_plane.mp4)"
        )


def _settling(seconds: float | None) -> str:
    return "not settled" if seconds is None else f"{seconds:.1f} s"


def _print_metrics(res: CaseResult) -> None:
    """A case's Table 4 measures, one per line (what a missing one means, said)."""
    m, c = res.metrics, res.case
    typer.echo(
        f"{res.scenario.name}: {c.controller}, {c.trajectory} plan over {res.plan.duration_s:g} s, {c.body} "
        f"body, {c.profile} profile, disturbance {c.disturbance or 'none'}, {res.gains_text()}"
    )
    typer.echo(f"  settling (1 px)            {_settling(m.settling_1px_s)}")
    typer.echo(
        f"  settling (1e-4 normalized) {_settling(m.settling_norm1e_4_s)} (|e| in normalized image "
        "coordinates below 1e-4)"
    )
    typer.echo(f"  distance travelled         {m.distance_mm:.0f} mm (straight line {m.straight_mm:.0f} mm)")
    typer.echo(f"  closest to image border    {m.min_border_px:.1f} px")
    typer.echo(f"  farthest from the plan     {m.peak_tracking_px:.1f} px (|f - f(t)|, 8-vector)")
    cam_peak = peak_camera_speed(res)
    if m.peak_joint_speed_ratio is None and cam_peak is not None:
        typer.echo(
            f"  peak camera speed          {cam_peak:.2f} of its caps ({res.settings.max_linear_m_s:g} m/s, "
            f"{res.settings.max_angular_rad_s:g} rad/s; demanded; "
            f"{'scaled down to 1.00' if cam_peak > 1 else 'never scaled'})"
        )
    elif m.peak_joint_speed_ratio is None:
        typer.echo("  peak joint speed           - (free body)")
    else:
        typer.echo(
            f"  peak joint speed           {m.peak_joint_speed_ratio:.2f} of the limits (demanded; "
            f"{'scaled down to 1.00' if m.peak_joint_speed_ratio > 1 else 'never scaled'})"
        )
        typer.echo(f"  closest to a joint limit   {m.joint_margin_deg:.1f} deg")
    eq24 = res.eq24()
    if eq24 is not None:
        lo, hi = eq24["depth_ratio"]
        typer.echo(
            f"  eq. 24                     Ks {eq24['ks']:g} px/s "
            f"{'satisfies' if eq24['satisfied'] else 'does not satisfy'} Ks > {eq24['ks_required']:.3g} px/s "
            f"(Z_hat/Z in [{lo:.3g}, {hi:.3g}], |f_dot| <= {eq24['fdot_max_px_s']:.3g} px/s)"
        )


STOP_WHY = {
    "features_lost": "a feature left the image",
    "joint_limit": "a joint reached its position limit",
    "retreat": "the camera backed away beyond the retreat bound (config/free_body.yaml)",
    "stop_rule": "the stop rule was met",
}


def _print_ending(res: CaseResult, ruled: bool) -> None:
    """How the case ended: its stop, or the rule never met, or never settled; then converged or not."""
    import numpy as np

    m = res.metrics
    if m.stop_reason is not None:
        typer.echo(f"  stopped at t = {res.log.t_s[-1]:g} s: {STOP_WHY.get(m.stop_reason, m.stop_reason)}")
    elif ruled:
        typer.echo(f"  the stop rule was never met in {res.settings.run_s:g} s")
    elif m.settling_1px_s is None:
        typer.echo(f"  never settled below 1 px in {res.settings.run_s:g} s")
    typer.echo(f"  converged                  {fmt(m.converged)} (final error {m.final_error_px:.3g} px)")
    typer.echo(
        f"  {len(res.log.t_s)} steps, {res.log.iterations} iterations (twists computed), "
        f"{np.median(res.log.step_wall_ms) * 1000:.0f} us median per step"
    )


def refusal_record(case: Case, exc: NoPlanDuration) -> dict:
    """What --json holds for a start the tuned profile refused: the case, the limit, the reason, and how
    many dry runs broke each limit (cell/study/duration.py)."""
    return {
        **asdict(case),
        "converged": False,
        "refused": True,
        "refused_limit": exc.limit,
        "reason": str(exc),
        "dry_runs_broke": dict(exc.tally),
    }


def _refused(case: Case, exc: NoPlanDuration, json_path: Path | None, out: Path | None) -> None:
    typer.echo(f"refused: {exc}")
    data = (json.dumps(refusal_record(case, exc), indent=1) + "\n").encode()
    if json_path is not None:
        write_output(json_path, data)
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            fail(f"cannot create {out}: {err}")
        write_output(out / "metrics.json", data)
    raise typer.Exit(1)


def calibrate_pdsmc_cmd(top: int = typer.Option(5, help="How many of the best grid points to print.")) -> None:
    """Search PD-SMC gains that reproduce the paper's PD-SMC settling times (Tests 1-3)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from cell.study.cases import PAPER_TABLE4
    from cell.study.pdsmc_grid import TESTS, calibrate

    # On standard error, and gone when done: the results on standard output stay clean.
    with Progress(
        "grid points",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        task = bar.add_task("calibrate", total=None)
        rows = calibrate(progress=lambda done, total: bar.update(task, completed=done, total=total))
    targets = " / ".join(f"{PAPER_TABLE4[(t, 'pd-smc', 'line', False)][0]}" for t in TESTS)
    typer.echo(f"paper's PD-SMC settling (s), tests 1-3: {targets}")
    for cost, g, settle in rows[:top]:
        s = " / ".join("-" if settle[t] is None else f"{settle[t]:.1f}" for t in TESTS)
        typer.echo(f"kp={g.kp} kd={g.kd} eta={g.eta} phi={g.phi}: settling {s} s (cost {cost:.4f})")
