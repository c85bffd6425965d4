"""`cell report RUN_DIR`: a run's figures, as the paper's Figures 16-18, and an HTML page.

Reads the run folder only (cell/runlog.py), so it works on an interrupted run too.
Figures (PNG, FIG_W_PX x FIG_H_PX each):

- ``views.png``: initial and final frame with the detected corners (Figure 16 c-f);
- ``image_trajectory.png``: each corner's path on the image plane, recorded and planned (Figures 17a/18a);
- ``camera_pose.png``: camera position (mm) and roll/pitch/yaw (deg) in the base frame per iteration (17b/18b);
- ``velocity_errors.png``: camera twist and the feature errors f - fd per iteration (17c/18c);
- ``cartesian_path.png``: the camera centre's path in the base frame (17d/18d).
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .geometry import rpy_from_T  # noqa: E402
from .runlog import Run, read_run  # noqa: E402

FIG_W_PX, FIG_H_PX, DPI = 960, 600, 100
FIGURES = ("views", "image_trajectory", "camera_pose", "velocity_errors", "cartesian_path")
COLORS = ("tab:red", "tab:green", "tab:blue", "tab:orange")


def _figure(nrows: int = 1, ncols: int = 1, **kw):
    return plt.subplots(nrows, ncols, figsize=(FIG_W_PX / DPI, FIG_H_PX / DPI), dpi=DPI, **kw)


def _save(fig, path: Path) -> None:
    # No bbox_inches="tight": every figure keeps exactly FIG_W_PX x FIG_H_PX.
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _image_size(run: Run) -> tuple[int, int]:
    cam = run.start.get("camera", {})
    return int(cam.get("width_px", 1024)), int(cam.get("height_px", 576))


def fig_views(run: Run, path: Path) -> None:
    fig, axes = _figure(1, 2)
    framed = [e for e in run.events if e.get("frame")]
    for ax, ev, title in zip(axes, (framed[:1], framed[-1:]), ("initial view", "final view")):
        ax.set_axis_off()
        ax.set_title(title)
        if not ev:
            continue
        img = cv2.imread(str(run.frame_path(ev[0])), cv2.IMREAD_COLOR)
        if img is None:
            ax.text(0.5, 0.5, "frame missing", ha="center", transform=ax.transAxes)
            continue
        ax.imshow(img[:, :, ::-1])
        corners = (ev[0].get("detection") or {}).get("corners_px")
        if corners:
            c = np.asarray(corners)
            ax.plot(*np.vstack([c, c[:1]]).T, "-", color="yellow", lw=1)
            for i, (u, v) in enumerate(c):
                ax.plot(u, v, "+", color="red", ms=10)
                ax.annotate(str(i + 1), (u, v), color="red", xytext=(4, -4), textcoords="offset points")
        ax.set_title(f"{title} (frame {ev[0]['k']})")
    fig.subplots_adjust(left=0.01, right=0.99, wspace=0.04)
    _save(fig, path)


def fig_image_trajectory(run: Run, path: Path) -> None:
    W, H = _image_size(run)
    f = run.series("f_px").reshape(-1, 4, 2) if run.events else np.empty((0, 4, 2))
    fp = run.series("f_plan_px").reshape(-1, 4, 2) if run.events else np.empty((0, 4, 2))
    fd = np.asarray(run.start.get("fd_px", np.full(8, np.nan)), float).reshape(4, 2)
    fig, ax = _figure()
    for i in range(4):
        ax.plot(f[:, i, 0], f[:, i, 1], "-", color=COLORS[i], lw=1.5, label=f"corner {i + 1}")
        ax.plot(fp[:, i, 0], fp[:, i, 1], "--", color=COLORS[i], lw=0.8)
        if len(f):
            ax.plot(f[0, i, 0], f[0, i, 1], "o", color=COLORS[i])
        ax.plot(fd[i, 0], fd[i, 1], "x", color=COLORS[i], ms=9)
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)  # image rows grow downwards
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.set_title("image trajectory (solid: measured, dashed: planned, o start, x desired)")
    ax.legend(loc="lower right", fontsize=8)
    _save(fig, path)


def _camera_poses(run: Run) -> np.ndarray:
    return np.array([np.asarray(e["b_T_c"], float) for e in run.events if e.get("b_T_c")]).reshape(-1, 4, 4)


def fig_camera_pose(run: Run, path: Path) -> None:
    T = _camera_poses(run)
    k = np.arange(len(T))
    fig, (a1, a2) = _figure(2, 1, sharex=True)
    for j, name in enumerate("xyz"):
        a1.plot(k, T[:, j, 3] * 1000.0, label=name)
    rpy = np.degrees(np.unwrap(np.array([rpy_from_T(t) for t in T]), axis=0)) if len(T) else np.empty((0, 3))
    for j, name in enumerate(("roll", "pitch", "yaw")):
        a2.plot(k, rpy[:, j] if len(T) else [], label=name)
    a1.set_ylabel("position (mm)")
    a2.set_ylabel("orientation (deg)")
    a2.set_xlabel("iteration")
    a1.set_title("camera pose in the robot base frame")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    _save(fig, path)


def fig_velocity_errors(run: Run, path: Path) -> None:
    V = run.series("V") if run.events else np.empty((0, 6))
    f = run.series("f_px") if run.events else np.empty((0, 8))
    fd = np.asarray(run.start.get("fd_px", np.full(8, np.nan)), float)
    dt = float(run.start.get("servo", {}).get("dt", 1.0))
    unit = "iter" if dt == 1.0 else "s"
    k = np.arange(len(V))
    fig, (a1, a2, a3) = _figure(3, 1, sharex=True)
    for j, name in enumerate(("vx", "vy", "vz")):
        a1.plot(k, V[:, j] * 1000.0 if len(V) else [], label=name)
    for j, name in enumerate(("wx", "wy", "wz")):
        a2.plot(k, np.degrees(V[:, 3 + j]) if len(V) else [], label=name)
    for j in range(8):
        a3.plot(k, (f - fd)[:, j] if len(f) else [], color=COLORS[j // 2], ls="-" if j % 2 == 0 else "--",
                label=f"{'uv'[j % 2]}{j // 2 + 1}")
    a1.set_ylabel(f"v (mm/{unit})")
    a2.set_ylabel(f"w (deg/{unit})")
    a3.set_ylabel("f - fd (px)")
    a3.set_xlabel("iteration")
    a1.set_title("camera velocity (camera frame) and feature errors")
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="upper right", ncol=4 if a is a3 else 3)
    _save(fig, path)


def fig_cartesian_path(run: Run, path: Path) -> None:
    T = _camera_poses(run)
    p = T[:, :3, 3] * 1000.0
    fig = plt.figure(figsize=(FIG_W_PX / DPI, FIG_H_PX / DPI), dpi=DPI)
    ax = fig.add_subplot(projection="3d")
    if len(p):
        ax.plot(p[:, 0], p[:, 1], p[:, 2], "-", color="tab:blue", label="camera centre")
        ax.scatter(*p[0], color="tab:green", label="start")
        ax.scatter(*p[-1], color="tab:red", label="end")
        ax.legend(fontsize=8)
        # One scale on all three axes, so a straight path looks straight.
        mid, half = (p.max(0) + p.min(0)) / 2, max(float(np.ptp(p, axis=0).max()) / 2, 1.0)
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title("camera path in Cartesian space (robot base frame)")
    _save(fig, path)


DRAW = {"views": fig_views, "image_trajectory": fig_image_trajectory, "camera_pose": fig_camera_pose,
        "velocity_errors": fig_velocity_errors, "cartesian_path": fig_cartesian_path}


def summary_rows(run: Run) -> list[tuple[str, str]]:
    """The run's summary as (name, value) rows; an interrupted run says so."""
    rows = [("run", run.path.name), ("world", str(run.start.get("world", "?"))),
            ("scenario", str(run.start.get("scenario") or "-")), ("iterations recorded", str(len(run.events)))]
    if run.stop is None:
        rows.append(("status", "INTERRUPTED (no stop record: the process was killed or lost power)"))
        return rows
    rows.append(("status", f"{run.stop.get('reason')} (exit code {run.stop.get('exit_code')})"))
    if run.stop.get("message"):
        rows.append(("message", str(run.stop["message"])))
    for key, value in (run.stop.get("summary") or {}).items():
        rows.append((key, json.dumps(value) if isinstance(value, (dict, list)) else str(value)))
    return rows


def write_html(run: Run, out: Path, names: list[str]) -> Path:
    rows = "\n".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in summary_rows(run))
    figs = "\n".join(f'<figure><img src="{n}.png" width="{FIG_W_PX}" height="{FIG_H_PX}" alt="{n}">'
                     f"<figcaption>{n.replace('_', ' ')}</figcaption></figure>" for n in names)
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>servo run {html.escape(run.path.name)}</title>
<style>body{{font-family:sans-serif;margin:2em}} th{{text-align:left;padding-right:1em}}
figure{{margin:1em 0}}</style></head>
<body><h1>Servo run {html.escape(run.path.name)}</h1>
<table>
{rows}
</table>
{figs}
</body></html>
"""
    path = out / "index.html"
    path.write_text(page)
    return path


def make_report(run_dir: str | Path, out_dir: str | Path | None = None) -> Path:
    """Draw every figure of a run folder and the page showing them; returns the page."""
    run = read_run(run_dir)
    out = Path(out_dir) if out_dir is not None else run.path / "report"
    out.mkdir(parents=True, exist_ok=True)
    for name in FIGURES:
        DRAW[name](run, out / f"{name}.png")
    return write_html(run, out, list(FIGURES))


def report_cmd(run_dir: Path, out: Path | None = None) -> None:
    """Figures (as the paper's Figures 16-18) and an HTML page for a run folder (default: RUN_DIR/report)."""
    import typer

    from .cli import fail
    from .runlog import RunFolderError

    try:
        page = make_report(run_dir, out)
    except RunFolderError as exc:
        fail(str(exc))
    typer.echo(f"report: {page}")
