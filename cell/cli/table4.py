"""``cell table4``: every row of Table 4, ours beside the paper's, for the paper and tuned profiles."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from cell.cli.case_outputs import TABLE4_KEYS, fmt, metrics_record, write_case_outputs
from cell.cli.common import check_output_dir, check_output_file, fail, write_output

if TYPE_CHECKING:
    from cell.study.cases import CaseResult

#: What the 80-column table's columns and row names mean, printed under it.
LEGEND = (
    "case: the scenario (Tests 1-4, Table 3); +rel / +abs: with the depth disturbance, relative (Z_hat = 1.7 Z) "
    "or absolute (Z_hat = Z + 0.7 m), 1-2 s.  ctl, plan, prof: controller, image trajectory (eqs. 13-16), "
    "profile.  settle s: time until the error stays below 1 px; dist mm: the camera's path length; [paper's "
    "figure].  line: the straight line from the start to the goal camera position, mm (dist / line is the "
    "detour).  edge: the closest any feature came to the image border, px (out: one left the image).  conv: "
    "converged (NO: it did not, with why)."
)


#: A stop reason in the 80-column table's few letters (the full name is in --csv and --json).
_STOP_WORDS = {"features_lost": "lost"}


def table4_text(results: list[CaseResult]):
    """Table 4 for the terminal: fits 80 columns (the full rows are --csv / --json)."""
    from rich import box
    from rich.table import Table

    from cell.study.cases import paper_figures

    table = Table(
        title="Table 4, robot body (paper's figures in brackets)",
        box=box.SIMPLE_HEAD,
        padding=(0, 1, 0, 0),
        show_edge=False,
        title_justify="left",
    )
    for col, right in (
        ("case", False),
        ("ctl", False),
        ("plan", False),
        ("prof", False),
        ("settle s", True),
        ("dist mm", True),
        ("line", True),
        ("edge", True),
        ("conv", False),
    ):
        table.add_column(col, justify="right" if right else "left", no_wrap=True)
    for res in results:
        c, m, paper = res.case, res.metrics, paper_figures(res.case)
        table.add_row(
            c.test + ("+" + c.disturbance[:3] if c.disturbance else ""),
            c.controller,
            c.trajectory,
            c.profile,
            fmt(m.settling_1px_s) + (f" [{fmt(paper[0])}]" if paper else ""),
            f"{m.distance_mm:.0f}" + (f" [{paper[1] if paper[1] is not None else '-'}]" if paper else ""),
            f"{m.straight_mm:.0f}",
            f"{m.min_border_px:.0f}" if m.min_border_px >= 0 else "out",
            fmt(m.converged) + (f" {_STOP_WORDS.get(m.stop_reason, m.stop_reason)}" if m.stop_reason else ""),
        )
    return table


def table4_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(TABLE4_KEYS), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def table4_cmd(
    json_path: Path | None = typer.Option(
        None, "--json", help='Write {"rows": [...]} here: one row per case, the keys of cell simulate --json.'
    ),
    csv_path: Path | None = typer.Option(
        None,
        "--csv",
        help="Write the rows as CSV here (every Table 4 column, units in the names); - for standard output.",
    ),
    out: Path | None = typer.Option(None, help="Also write each case's log and figures under this folder."),
) -> None:
    """Run every row of Table 4 (paper and tuned profiles) and print ours beside the paper's.

    Columns: settle s (to 1 px), dist mm (camera path), line (straight line, mm), edge (closest to the image border, px; out: a feature left the image), conv (converged); the rest are in --csv and --json.

    Exit codes: 0 the table was computed (a row that does not converge is a result, shown as NO); 2 bad input (config or output path).
    """
    from rich.console import Console

    from cell.base.config import ConfigError
    from cell.study.cases import run_case, table4_cases

    check_output_file(json_path, "--json")
    if csv_path is not None and str(csv_path) != "-":
        check_output_file(csv_path, "--csv")
    check_output_dir(out, "--out")
    rows, results = [], []
    for case in table4_cases():
        try:
            res = run_case(case)
        except ConfigError as exc:
            fail(str(exc))
        except ValueError as exc:  # an unreachable pose, a bad depth: the config's, named in the message
            fail(f"{case.test} ({case.controller}, {case.trajectory}, {case.profile}): {exc}")
        results.append(res)
        rows.append(metrics_record(res))
    if csv_path is not None and str(csv_path) == "-":
        typer.echo(table4_csv(rows), nl=False)
    else:
        console = Console(width=80)
        console.print(table4_text(results))
        console.print(LEGEND, highlight=False, markup=False)
        console.print(
            "Paper: PD-SMC on Test 4 lost the features at t = 0.3 s. Our PD-SMC gains are calibrated "
            "(cell calibrate-pdsmc); the disturbance rows are qualitative (docs/paper.md).",
            highlight=False,
        )
    if csv_path is not None and str(csv_path) != "-":
        write_output(csv_path, table4_csv(rows).encode())
    if json_path is not None:
        write_output(json_path, (json.dumps({"rows": rows}, indent=1) + "\n").encode())
    if out is not None:
        for res in results:
            c = res.case
            write_case_outputs(
                res,
                out / f"{c.test}-{c.controller}-{c.trajectory}-{c.profile}"
                f"{'-' + c.disturbance if c.disturbance else ''}",
            )
