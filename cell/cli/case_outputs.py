"""The files one simulated case leaves (``cell simulate --out``, ``cell table4 --out``): its per-step
log, its metrics record and the paper's figures; and the Table 4 columns both commands print."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import TYPE_CHECKING

from cell.cli.common import fail, write_output

if TYPE_CHECKING:
    from cell.study.cases import CaseResult

TABLE4_KEYS = (
    "test",
    "controller",
    "trajectory",
    "body",
    "disturbance",
    "profile",
    "settling_1px_s",
    "settling_norm1e-4_s",
    "distance_mm",
    "straight_mm",
    "min_border_px",
    "converged",
    "peak_joint_speed_ratio",
)


def log_csv(res: CaseResult) -> str:
    """The per-step record as CSV: one row per step, units in the column names."""
    import numpy as np

    from cell.core.geometry import rpy_from_T

    log = res.log
    cols = (
        ["t_s"]
        + [f"f{i}_px" for i in range(8)]
        + [f"fplan{i}_px" for i in range(8)]
        + [f"e{i}_px" for i in range(8)]
        + ["vx_m_s", "vy_m_s", "vz_m_s", "wx_rad_s", "wy_rad_s", "wz_rad_s"]
        + [f"q{i + 1}_rad" for i in range(6)]
        + [f"qd{i + 1}_rad_s" for i in range(6)]
        + ["speed_ratio"]
        + ["cam_x_m", "cam_y_m", "cam_z_m", "cam_roll_rad", "cam_pitch_rad", "cam_yaw_rad"]
        + [f"Z{i + 1}_m" for i in range(4)]
        + [f"Zhat{i + 1}_m" for i in range(4)]
    )
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for k in range(len(log.t_s)):
        pose = log.o_T_c[k]
        row = np.concatenate(
            [
                [log.t_s[k]],
                log.f_px[k],
                log.f_plan_px[k],
                log.e_px[k],
                log.V[k],
                log.q_rad[k],
                log.qd_rad_s[k],
                [log.speed_ratio[k]],
                pose[:3, 3],
                rpy_from_T(pose),
                log.Z_m[k],
                log.Z_hat_m[k],
            ]
        )
        w.writerow(["" if not np.isfinite(v) else f"{v:.9g}" for v in row])
    return buf.getvalue()


def peak_camera_speed(res: CaseResult) -> float | None:
    """Free body: the largest max(|v| / v_max, |w| / w_max) the controller demanded (None: no caps)."""
    import numpy as np

    r = res.log.twist_ratio
    return float(np.nanmax(r)) if np.any(np.isfinite(r)) else None


def metrics_record(res: CaseResult) -> dict:
    """A table4 row (TABLE4_KEYS first), then steps, iterations, the first step's demanded joint speed
    (of the limits; None for the free body), step_wall_ms and the run's other facts."""
    import numpy as np

    from cell.base.files import jsonable

    full = res.row()
    row = {k: full[k] for k in TABLE4_KEYS}
    first = res.log.speed_ratio[0] if len(res.log.speed_ratio) else float("nan")
    row.update(
        steps=int(len(res.log.t_s)),
        iterations=res.log.iterations,
        first_step_joint_speed_ratio=float(first) if np.isfinite(first) else None,
        peak_camera_speed_ratio=peak_camera_speed(res),
        step_wall_ms=float(np.median(res.log.step_wall_ms)),
        **{
            k: full[k]
            for k in (
                "stop_reason",
                "peak_tracking_px",
                "joint_margin_deg",
                "final_error_px",
                "plan_duration_s",
                "gains",
                "eq24",
            )
        },
    )
    return jsonable(row)


def write_case_outputs(res: CaseResult, out: Path) -> list[Path]:
    """The log, the metrics and the paper's figures for one case, each file committed atomically."""
    import numpy as np

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        fail(f"cannot create {out}: {exc}")
    log, scn = res.log, res.scenario
    size = (scn.camera.width_px, scn.camera.height_px)
    written = []
    write_output(out / "log.csv", log_csv(res).encode())
    write_output(out / "metrics.json", (json.dumps(metrics_record(res), indent=1) + "\n").encode())
    written += [out / "log.csv", out / "metrics.json"]
    c = res.case
    label = f"{c.test}, {c.controller}, {c.trajectory}, {c.body} body, {c.profile} profile"
    from cell.run import plots  # matplotlib only for the commands that draw
    from cell.run.video import plan_path_px, write_plane_video

    # The whole plan (also past a run that stopped early), sampled at the simulator's step.
    plan_px = plan_path_px(res.plan, int(np.ceil(res.plan.duration_s / res.settings.dt_s)), res.settings.dt_s)
    e_norm = np.linalg.norm(log.f_px - log.fd_px, axis=1)
    figs = {  # each PNG committed whole by plots.save, the MP4 by write_mp4
        "image_trajectory.png": lambda p: plots.image_trajectory(
            p, log.f_px, plan_px, log.fd_px, size, title=f"image trajectory ({label})"
        ),
        "error_norm.png": lambda p: plots.error_norm(
            p, log.t_s, e_norm, 1.0, res.metrics.settling_1px_s, x_label="t (s)", title=f"error norm ({label})"
        ),
        "velocity_errors.png": lambda p: plots.velocity_errors(
            p, log.t_s, log.V, log.f_px - log.fd_px, title=f"camera velocity and feature errors ({label})"
        ),
        "cartesian_path.png": lambda p: plots.cartesian_path(
            p,
            log.o_T_c[:, :3, 3] * 1000.0,
            title=f"camera path, plate frame ({label})",
            goal_mm=scn.o_T_cd[:3, 3] * 1000.0,
            plate_mm=scn.plate.corners_o() * 1000.0,
        ),
        "image_plane.mp4": lambda p: write_plane_video(
            p, log.t_s, log.f_px, log.fd_px, size, plan_px=plan_px, f_plan_px=log.f_plan_px
        ),
    }
    for name, draw in figs.items():
        try:
            draw(out / name)
        except OSError as exc:
            fail(f"cannot write {out / name}: {exc}")
        written.append(out / name)
    return written


def fmt(v, nd=1) -> str:
    """A table cell: "-" for a value not reached, yes/NO for a flag, else ``nd`` decimals."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    return f"{v:.{nd}f}"
