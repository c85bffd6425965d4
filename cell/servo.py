"""The operator's servo run (`cell servo`): the loop of the paper's Figure 1 in a cell.

One iteration (section 5.2, read per iteration as NOTES.md explains):
grab a frame -> detect the 4 ordered corners -> (first frame only) plan the image
trajectory to the reference features -> depth of each corner -> SMC twist (eq. 11)
-> next camera target ``b_T_c @ se3_exp(V, dt)`` -> flange target
``b_T_c_target @ inv(f_T_c)`` -> send, wait for the acknowledgement and the new
pose -> record the iteration (fsync) -> next frame.

The loop is the same in every world; only its two edges change (a frame source
and a robot link, see docs/architecture.md). ``servo_step`` is the pure core;
``run_servo`` drives it over a source, a detector and a link and writes the run
folder (cell/runlog.py).

Exit codes of `cell servo` (also in the stop document as ``exit_code``):

====  ==================  ==================================================
code  reason              meaning
====  ==================  ==================================================
0     converged           error norm below the threshold for N frames
2     bad_input           config, file or argument (nothing was moved)
3     not_converged       step limit or timeout reached first
4     features_lost       the plate was not found in a frame
5     command_refused     a target was refused (PC-side limits or controller)
6     controller_silent   no acknowledgement in time
7     stale_pose          the controller's state did not advance
8     link_error          the connection to the controller failed
9     camera_error        the frame source failed
10    control_error       the control step failed (a corner's ray misses the target plane)
11    record_error        the run folder could not be written (disk full, removed)
12    internal_error      a fault in this software (the stop document has the exception)
130   interrupted         Ctrl-C or SIGTERM
====  ==================  ==================================================
"""

from __future__ import annotations

import math
import time
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import typer

from .camera import Camera, camera_field
from .config import CONFIG_DIR, ConfigError, Section, load_yaml
from .geometry import inv_T, se3_exp
from .metrics import min_border_px, settling_time
from .planning import TIME_SCALINGS, TRAJECTORIES, make_plan
from .robot import Robot, robot_from_file, with_camera
from .target import Plate, plate_from_section
from .task import ServoTask

EXIT_CODES = {
    "converged": 0, "bad_input": 2, "not_converged": 3, "features_lost": 4, "command_refused": 5,
    "controller_silent": 6, "stale_pose": 7, "link_error": 8, "camera_error": 9, "control_error": 10,
    "record_error": 11, "internal_error": 12, "interrupted": 130,
}
DEFAULT_CONFIG = CONFIG_DIR / "cell.yaml"


# --- configuration ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ServoSettings:
    """How the loop runs: plan, law, depth, convergence and limits."""

    plan_kind: str = "line"
    plan_steps: int = 40  # the plan's duration in iterations (T = steps * dt)
    plan_scaling: str = "linear"
    controller: str = "smc"
    gains: tuple[tuple[str, float], ...] = (("kp", 0.5), ("ks", 0.01))
    dt: float = 1.0  # time units per iteration: 1 = the gains act per iteration (NOTES.md)
    depth_mode: str = "plane"  # plane: from the robot pose and the target plane; fixed: depth_m
    depth_m: float = 0.5
    threshold_px: float = 1.0  # on the 8-vector norm of f - fd
    consecutive: int = 3
    max_iterations: int = 100
    timeout_s: float = 300.0


@dataclass(frozen=True)
class Experiment:
    """A Table 6 experiment: the robot's initial joints and the initial/desired views.

    In the simulated cell the plate is placed in the base frame so that the initial
    joints see the initial corners (planar PnP), and the reference image is rendered
    at the camera pose that sees the desired corners.
    """

    name: str
    q0_deg: np.ndarray
    initial_px: np.ndarray  # (4, 2)
    desired_px: np.ndarray  # (4, 2)
    paper_iterations: int | None = None


@dataclass(frozen=True)
class CellConfig:
    world: str  # "simulated" or "real"
    camera: Camera
    robot: Robot  # with the flange-to-camera transform f_T_c
    plate: Plate
    servo: ServoSettings
    b_T_o: np.ndarray | None  # the target plane (plate pose) in the base frame; sim: from the experiment
    experiment: Experiment | None
    speedup: float = 50.0
    remove_plate_at_frame: int | None = None
    nuisances: dict | None = None
    workspace_override: dict | None = None  # simulated cell: flange workspace box (mm) replacing irc5.yaml's
    source: dict = field(default_factory=dict)  # real: webcam settings
    irc5_path: Path | None = None
    reference_image: Path | None = None
    reference_px: np.ndarray | None = None
    vision_params: Path | None = None
    output_root: Path = Path("runs")
    path: Path | None = None
    text: str = ""


def servo_settings_from_dict(d: dict) -> ServoSettings:
    """Inverse of ``dataclasses.asdict`` (as a run's start document holds the settings)."""
    return ServoSettings(**{**d, "gains": tuple((str(k), float(v)) for k, v in d["gains"])})


CONTROLLER_GAINS = {"smc": ("kp", "ks"), "ibvs": ("lam",), "pd-smc": ("kp", "kd", "eta", "phi")}


def _path(sec: Section, key: str, base: Path, default: Any = ...) -> Path | None:
    value = sec.raw(key, default)
    if value is None:
        return None
    if not isinstance(value, str):
        raise sec.error(key, value, "expected a file path")
    p = Path(value)
    folders = [] if p.is_absolute() else list(dict.fromkeys((base, CONFIG_DIR.resolve())))
    for candidate in (p,) if p.is_absolute() else [d / p for d in folders]:
        if candidate.exists():
            return candidate
    raise sec.error(key, value, "file not found" + (f" (looked in {' and '.join(map(str, folders))})"
                                                    if folders else ""))


def load_experiment(name_or_path: str) -> Experiment:
    """A Table 6 experiment (``test5``, ``test6`` or a YAML path) from config/experiments/."""
    from .config import resolve_named

    path = resolve_named(name_or_path, "experiments", "experiment")
    sec = Section(path, load_yaml(path))
    if not sec.has("initial_joints_deg"):
        raise sec.error("initial_joints_deg", None,
                        "the servo cell needs an experiment with the robot's initial joints (test5, test6); "
                        "this looks like a simulation scenario (cell simulate)")
    sec.unknown_keys({"name", "initial_joints_deg", "initial_px", "desired_px", "paper_iterations"})
    pi = sec.raw("paper_iterations", None)
    return Experiment(sec.str("name", path.stem), np.array(sec.vector("initial_joints_deg", 6)),
                      sec.corners_px("initial_px"), sec.corners_px("desired_px"),
                      None if pi is None else sec.int("paper_iterations", lo=1))


def _servo_settings(sec: Section) -> ServoSettings:
    plan = sec.sub("plan", {})
    plan.unknown_keys({"kind", "steps", "scaling"})
    ctl = sec.sub("controller", {})
    kind = ctl.str("kind", "smc", choices=CONTROLLER_GAINS)
    ctl.unknown_keys({"kind", *CONTROLLER_GAINS[kind]})
    defaults = {"kp": 0.5, "ks": 0.01, "lam": 0.5}
    gains = tuple((g, ctl.num(g, defaults.get(g, ...), nonneg=True)) for g in CONTROLLER_GAINS[kind])
    depth = sec.sub("depth", {})
    depth.unknown_keys({"mode", "depth_m"})
    conv = sec.sub("convergence", {})
    conv.unknown_keys({"threshold_px", "consecutive"})
    lim = sec.sub("limits", {})
    lim.unknown_keys({"max_iterations", "timeout_s"})
    return ServoSettings(
        plan_kind=plan.str("kind", "line", choices=TRAJECTORIES), plan_steps=plan.int("steps", 40, lo=1),
        plan_scaling=plan.str("scaling", "linear", choices=TIME_SCALINGS), controller=kind, gains=gains,
        dt=sec.num("iteration_dt", 1.0, positive=True),
        depth_mode=depth.str("mode", "plane", choices=("plane", "fixed")),
        depth_m=depth.num("depth_m", 0.5, positive=True),
        threshold_px=conv.num("threshold_px", 1.0, positive=True), consecutive=conv.int("consecutive", 3, lo=1),
        max_iterations=lim.int("max_iterations", 100, lo=1), timeout_s=lim.num("timeout_s", 300.0, positive=True),
    )


def _workspace_override(ws: Section, box) -> dict | None:
    """``simulation.workspace_mm``: flange box bounds (mm) replacing those of the link's limits
    ``box``, checked against the bounds they leave in place (a min at or above its max would
    refuse every target)."""
    ws.unknown_keys({"x_min", "x_max", "y_min", "y_max", "z_min", "z_max"})
    over = {k: ws.num(k) for k in ws.data}
    if not over:
        return None
    for axis in "xyz":
        lo, hi = (over.get(f"{axis}_{end}", getattr(box, f"{axis}_{end}")) for end in ("min", "max"))
        if lo >= hi:
            if f"{axis}_min" in over:
                raise ws.error(f"{axis}_min", lo, f"must be below {axis}_max ({hi} mm)")
            raise ws.error(f"{axis}_max", hi, f"must be above {axis}_min ({lo} mm)")
    return over


TOP_KEYS = {"world", "camera", "robot", "flange_T_camera", "plate", "simulation", "source", "irc5", "target_plane",
            "reference", "vision", "plan", "controller", "iteration_dt", "depth", "convergence", "limits", "output"}


def load_cell_config(path: str | Path | None = None, *, scenario: str | None = None) -> CellConfig:
    """The cell of ``path`` (default: the built-in simulated cell, config/cell.yaml), validated,
    the link's file (``irc5``) included, so that no config error waits for a device to open.

    ``scenario`` overrides ``simulation.scenario`` (``cell servo --scenario test6``).
    """
    from .protocol import load_link_config

    path = Path(path) if path is not None else DEFAULT_CONFIG
    data = load_yaml(path)
    sec = Section(path, data)
    sec.unknown_keys(TOP_KEYS)
    base = path.resolve().parent
    world = sec.str("world", "simulated", choices=("simulated", "real"))
    irc5_path = _path(sec, "irc5", base, None if world == "simulated" else ...)
    link = load_link_config(irc5_path)
    camera = camera_field(sec, "camera", "webcam")
    robot = robot_from_file(_path(sec, "robot", base, "robot.yaml"))
    robot = with_camera(robot, sec.pose("flange_T_camera")) if sec.has("flange_T_camera") else robot
    plate = plate_from_section(sec.sub("plate"))
    ref = sec.sub("reference", {})
    ref.unknown_keys({"image", "features_px"})
    out = sec.sub("output", {})
    out.unknown_keys({"root"})
    common = dict(
        world=world, camera=camera, robot=robot, plate=plate, servo=_servo_settings(sec),
        reference_image=_path(ref, "image", base, None),
        reference_px=ref.corners_px("features_px") if ref.has("features_px") else None,
        vision_params=_path(sec, "vision", base, None), output_root=Path(out.str("root", "runs")),
        path=path, text=path.read_text(),
    )
    if world == "simulated":
        sim = sec.sub("simulation", {})
        sim.unknown_keys({"scenario", "speedup", "nuisances", "remove_plate_at_frame", "workspace_mm"})
        workspace = _workspace_override(sim.sub("workspace_mm", {}), link.limits)
        name = scenario or sim.str("scenario", "test5")
        try:
            exp = load_experiment(name)
        except ConfigError as exc:
            if scenario is None:
                raise sim.error("scenario", name, str(exc)) from None
            raise
        rp = sim.raw("remove_plate_at_frame", None)
        nuis = sim.raw("nuisances", None)
        if nuis is not None and not isinstance(nuis, dict):
            raise sim.error("nuisances", nuis, "expected a mapping of nuisance settings")
        return CellConfig(**common, b_T_o=None, experiment=exp, speedup=sim.num("speedup", 50.0, positive=True),
                          remove_plate_at_frame=None if rp is None else sim.int("remove_plate_at_frame", lo=0),
                          nuisances=nuis, workspace_override=workspace, irc5_path=irc5_path)
    if scenario is not None:
        raise ConfigError(path, "world", world, "--scenario applies to the simulated cell only")
    src = sec.sub("source")
    src.unknown_keys({"device", "width_px", "height_px", "fps", "discard_frames"})
    device = src.raw("device")
    if isinstance(device, bool) or not isinstance(device, (int, str)):
        raise src.error("device", device, "expected a device index or a URL")
    source = {"device": device, "width_px": src.int("width_px", camera.width_px, lo=1),
              "height_px": src.int("height_px", camera.height_px, lo=1), "fps": src.num("fps", 30.0, positive=True),
              "discard_frames": src.int("discard_frames", 2, lo=0, hi=30)}
    if (source["width_px"], source["height_px"]) != (camera.width_px, camera.height_px):
        raise src.error("width_px", [source["width_px"], source["height_px"]],
                        f"must match the camera '{camera.name}' ({camera.width_px}x{camera.height_px})")
    if common["reference_image"] is None:
        raise ref.error("image", None, "the real cell needs a reference image (the desired view)")
    return CellConfig(**common, b_T_o=sec.pose("target_plane") if sec.has("target_plane") else None,
                      experiment=None, source=source, irc5_path=irc5_path)


def check_depth_source(cfg: CellConfig) -> None:
    if cfg.servo.depth_mode == "plane" and cfg.world == "real" and cfg.b_T_o is None:
        raise ConfigError(cfg.path, "target_plane", None, "depth.mode 'plane' needs the target plane's pose")


# --- the pure core ---------------------------------------------------------------------------

def depths_from_plane(camera: Camera, uv_px: np.ndarray, b_T_c: np.ndarray, b_T_o: np.ndarray) -> np.ndarray:
    """Depth Z (4,) m of each corner: its viewing ray cut with the known target plane.

    The plane is z = 0 of the plate frame o; the camera pose comes from the robot
    (as the experiments did: "the depth is directly calculated from ... the
    manipulator", section 5.2). Raises ValueError if a ray misses the plane ahead.
    """
    c_T_o = inv_T(b_T_c) @ b_T_o
    n, p0 = c_T_o[:3, 2], c_T_o[:3, 3]
    xy = camera.normalize(uv_px)
    rays = np.column_stack([xy, np.ones(len(xy))])  # z = 1, so the ray parameter is the depth
    denom = rays @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        Z = (n @ p0) / denom
    if not np.all(np.isfinite(Z)) or np.any(Z <= 0):
        raise ValueError(f"a corner's viewing ray does not meet the target plane in front of the camera: Z = {Z}")
    return Z


@dataclass(frozen=True)
class Step:
    """One control step's values (features px, twist m/iter or m/s and rad likewise, poses 4x4 m)."""

    k: int
    f_px: np.ndarray
    f_plan_px: np.ndarray
    fdot_plan_px: np.ndarray
    e_px: np.ndarray  # f - f_plan (the SMC's error, eq. 6)
    e_final_norm_px: float  # |f - fd|, the convergence measure
    Z_m: np.ndarray
    V: np.ndarray
    b_T_c: np.ndarray
    b_T_c_target: np.ndarray
    b_T_f_target: np.ndarray


def make_controller(settings: ServoSettings):
    """The control law of the settings, through the simulator's factory (one place for the names)."""
    from .sim import make_controller as by_name

    g = dict(settings.gains)
    return by_name(settings.controller, g.get("kp", g.get("lam", 0.0)), g.get("ks", 0.0),
                   pdsmc=g if settings.controller == "pd-smc" else None)


def task_for(settings: ServoSettings, camera: Camera, f0_px: np.ndarray, fd_px: np.ndarray) -> ServoTask:
    """The servo task, declared once from the first detection to the reference features."""
    plan = make_plan(settings.plan_kind, f0_px, fd_px, settings.plan_steps * settings.dt,
                     scaling=settings.plan_scaling)
    return ServoTask(make_controller(settings), plan, camera)


def servo_step(k: int, f_px: np.ndarray, b_T_f: np.ndarray, *, task: ServoTask, f_T_c: np.ndarray,
               settings: ServoSettings, b_T_o: np.ndarray | None) -> Step:
    """The control part of iteration k: twist (eq. 11) and the next flange target."""
    b_T_c = b_T_f @ f_T_c
    if settings.depth_mode == "plane":
        Z = depths_from_plane(task.camera, f_px.reshape(4, 2), b_T_c, b_T_o)
    else:
        Z = np.full(4, settings.depth_m)
    ts = task.step(f_px, Z, k * settings.dt, settings.dt)
    b_T_c_target = b_T_c @ se3_exp(ts.V, settings.dt)
    return Step(k, f_px, ts.f_plan_px, ts.fdot_plan_px_s, f_px - ts.f_plan_px,
                float(np.linalg.norm(f_px - task.plan.fd_px)), Z, ts.V, b_T_c, b_T_c_target,
                b_T_c_target @ inv_T(f_T_c))


def settle_iteration(errors_px: list[float], threshold_px: float) -> int | None:
    """The iteration from which the error stayed below the threshold to the end (None if it did not end so):
    Table 4's settling time (cell.metrics.settling_time) counted in iterations; a frame without an
    error (None) is not settled."""
    e = np.array([np.nan if x is None else x for x in errors_px], float)
    k = settling_time(np.arange(e.size), e, threshold_px) if e.size else None
    return None if k is None else int(k)


# --- the loop --------------------------------------------------------------------------------

@dataclass(frozen=True)
class Outcome:
    reason: str  # a key of EXIT_CODES
    message: str
    summary: dict

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.reason]


@dataclass(frozen=True)
class World:
    """The two edges of the loop plus what the run must know about them."""

    source: Any  # grab() -> vision.sources.Frame
    link: Any  # read_state(), move(b_T_f), stop()
    detector: Any  # detect(image) -> Detection
    fd_px: np.ndarray  # the reference features (8,)
    b_T_o: np.ndarray | None  # the target plane, for depth_mode 'plane'
    reference_bgr: np.ndarray | None
    meta: dict  # for the start document (world, scenario, mock port, ...)
    # The part of the last grab spent waiting for the camera, (start, end or None = until
    # the grab returned) in perf_counter s, if the source can tell: the simulated camera's
    # rendering (its exposure), a webcam's stale queued frames. It is timed apart from the
    # software's grab. None: the whole grab counts as software time.
    camera_wait: Callable[[], tuple[float, float | None] | None] = lambda: None


def _classify(exc: BaseException) -> str:
    """The stop reason of an exception from a link or a source."""
    from .link import CommandRefused, LinkError, LinkTimeout, StalePose
    from vision.sources import FrameSourceError

    # Most specific first: CommandRefused, LinkTimeout and StalePose are LinkErrors too; the
    # link turns its socket errors into LinkError, so a bare OSError is the run folder's.
    for kind, reason in ((KeyboardInterrupt, "interrupted"), (CommandRefused, "command_refused"),
                         (LinkTimeout, "controller_silent"), (StalePose, "stale_pose"),
                         (FrameSourceError, "camera_error"), (LinkError, "link_error"), (OSError, "record_error")):
        if isinstance(exc, kind):
            return reason
    return "internal_error"  # not the cable's fault: do not send the operator there


def state_record(s) -> dict | None:
    if s is None:
        return None
    return {"seq": s.seq, "status": s.status, "reason": s.reason, "b_T_f": np.asarray(s.b_T_f),
            "q_deg": np.asarray(s.q_deg), "t_s": s.t_s}


def detection_record(d) -> dict:
    return {"corners_px": None if d.corners_px is None else np.asarray(d.corners_px), "reason": d.reason,
            "rectangularity": d.rectangularity, "circularity": d.circularity, "ms": d.ms}


def _ms(t0: float, t1: float) -> float:
    return (t1 - t0) * 1000.0


def summarize(events: list[dict], settings: ServoSettings, reason: str, paper_iterations: int | None) -> dict:
    """The numbers of the one-screen summary (also the stop document's ``summary``)."""
    errs = [e.get("e_final_px") for e in events]
    k_settle = settle_iteration(errs, settings.threshold_px) if reason == "converged" else None
    soft = [e["ms"]["software"] for e in events if e.get("ms", {}).get("software") is not None and e.get("sent")]
    stages = {}
    for stage in ("frame", "grab", "detect", "control", "send", "wait", "record", "link"):
        vals = [e["ms"][stage] for e in events if e.get("ms", {}).get(stage) is not None]
        stages[stage] = round(float(np.median(vals)), 3) if vals else None
    # Wall time from one iteration's start to the next's: everything, recording included.
    cycles = np.diff([e["t_s"] for e in events]) * 1000.0
    borders = [e["min_border_px"] for e in events if e.get("min_border_px") is not None]
    last = next((e for e in reversed(events) if e.get("e_final_px") is not None), None)
    return {
        "iterations_to_converge": k_settle,
        "paper_iterations": paper_iterations,
        "frames": len(events),
        "commands_sent": sum(1 for e in events if e.get("sent")),
        "final_error_px": None if last is None else round(last["e_final_px"], 4),
        "threshold_px": settings.threshold_px,
        "all_features_in_view": bool(borders) and len(borders) == len(events) and min(borders) >= 0,
        "min_border_px": round(min(borders), 2) if borders else None,
        "software_ms_median": round(float(np.median(soft)), 3) if soft else None,
        "software_ms_p95": round(float(np.percentile(soft, 95)), 3) if soft else None,
        "cycle_ms_median": round(float(np.median(cycles)), 3) if len(cycles) else None,
        "stage_ms_median": stages,
    }


class _Stop(Exception):
    """Internal: the loop ends for ``reason`` (a key of EXIT_CODES)."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


def _observe(world: World, writer, k: int, clock) -> tuple[dict, Any]:
    """Grab, detect, record the frame: the event's first part and the detection."""
    t0 = clock()
    frame = world.source.grab()
    t1 = clock()
    wait = world.camera_wait()
    frame_ms = _ms(wait[0], wait[1] or t1) if wait is not None and t0 <= wait[0] <= t1 else 0.0
    det = world.detector.detect(frame.image)
    t2 = clock()
    rel = writer.write_frame(k, frame.image)
    ms = {"frame": frame_ms, "grab": _ms(t0, t1) - frame_ms, "detect": _ms(t1, t2), "record": _ms(t2, clock())}
    return {"frame": rel, "frame_index": frame.index, "frame_t_s": frame.t_s, "detection": detection_record(det),
            "ms": ms}, det


def _send(world: World, target: np.ndarray, ms: dict, clock, on_sent: Callable[[], None]):
    """Send the flange target and wait for its acknowledgement; fills the link timings.
    ``on_sent`` runs once the command is out."""
    sent_at: list[float | None] = [None]

    def sent() -> None:
        sent_at[0] = clock()
        on_sent()

    t0 = clock()
    ack = world.link.move(target, on_sent=sent)
    ms["link"] = _ms(t0, clock())
    ms["send"] = _ms(t0, sent_at[0])
    ms["wait"] = ms["link"] - ms["send"]
    return ack


def _step_record(step: Step) -> dict:
    return {"f_px": step.f_px, "f_plan_px": step.f_plan_px, "fdot_plan_px": step.fdot_plan_px, "e_px": step.e_px,
            "e_norm_px": float(np.linalg.norm(step.e_px)), "e_final_px": step.e_final_norm_px, "Z_m": step.Z_m,
            "V": step.V, "b_T_c": step.b_T_c, "b_T_c_target": step.b_T_c_target, "b_T_f_target": step.b_T_f_target}


def run_servo(cfg: CellConfig, world: World, writer, on_iteration: Callable[[dict], None] = lambda e: None,
              clock: Callable[[], float] = time.perf_counter) -> Outcome:
    """Drive the loop until convergence or a stop; every iteration is on disk before the next command.

    On any stop (features lost, refused or unacknowledged command, stale pose, camera
    failure, Ctrl-C) no further command is sent and the controller is told to stop.
    """
    s = cfg.servo
    events: list[dict] = []
    task: ServoTask | None = None
    streak = 0
    t_start = clock()

    def finish(ev: dict) -> None:
        ev.setdefault("ms", {})["iteration"] = _ms(t_start + ev["t_s"], clock())  # wall time up to its line
        writer.append(ev)  # on disk before anything else happens
        events.append(ev)
        on_iteration(ev)

    def iteration(k: int, state, interrupted: "_DeferredSigint"):
        nonlocal task, streak
        ev: dict[str, Any] = {"k": k, "t_s": clock() - t_start, "state": "tracking", "sent": False,
                              "pose": state_record(state)}
        obs, det = _observe(world, writer, k, clock)
        ev.update(obs)
        ms = ev["ms"]
        if det.corners_px is None:
            ev["state"] = "features_lost"
            finish(ev)
            raise _Stop("features_lost", f"frame {k}: plate not found ({det.reason})")
        f = np.asarray(det.corners_px, float).reshape(8)
        ev["min_border_px"] = min_border_px(cfg.camera, f)  # Table 4's measure, per frame
        if task is None:  # planned once, from the first detection (section 3)
            task = task_for(s, cfg.camera, f, world.fd_px)
        t0 = clock()
        try:
            step = servo_step(k, f, np.asarray(state.b_T_f), task=task, f_T_c=cfg.robot.f_T_c, settings=s,
                              b_T_o=world.b_T_o)
        except ValueError as exc:
            ev.update(state="control_error", error={"kind": type(exc).__name__, "message": str(exc)})
            finish(ev)
            raise _Stop("control_error", f"iteration {k}: {exc}") from None
        ms["control"] = _ms(t0, clock())
        ev.update(_step_record(step))
        streak = streak + 1 if step.e_final_norm_px < s.threshold_px else 0
        if streak >= s.consecutive:
            ev["state"] = "converged"
            ms["software"] = ms["grab"] + ms["detect"] + ms["control"]
            finish(ev)
            raise _Stop("converged", f"|f - fd| < {s.threshold_px} px for {s.consecutive} frames")
        ev["state"] = "tracking" if k < s.plan_steps else "holding"
        if interrupted.requested:  # Ctrl-C while this frame was processed: do not send
            ev["state"] = "interrupted"
            finish(ev)
            raise KeyboardInterrupt
        try:
            ack = _send(world, step.b_T_f_target, ms, clock, on_sent=writer.begin_frames)
        except BaseException as exc:  # the failed iteration is recorded, then the run stops
            ev.update(state=_classify(exc), error={"kind": type(exc).__name__, "message": str(exc)})
            finish(ev)
            raise
        ev.update(sent=True, ack=state_record(ack))
        ms["software"] = ms["grab"] + ms["detect"] + ms["control"] + ms["send"]
        finish(ev)
        return ack

    reason, message = "not_converged", f"no convergence within {s.max_iterations} iterations"
    with _DeferredSigint() as interrupted:
        try:
            state = world.link.read_state()
            for k in range(s.max_iterations):
                if interrupted.requested:
                    raise KeyboardInterrupt
                if clock() - t_start > s.timeout_s:
                    message = f"timeout after {s.timeout_s} s"
                    break
                state = iteration(k, state, interrupted)
        except _Stop as stop:
            reason, message = stop.reason, str(stop)
        except KeyboardInterrupt:
            reason, message = "interrupted", "interrupted by the operator (Ctrl-C); no command sent after it"
        except Exception as exc:  # noqa: BLE001 - link and camera failures end the run, recorded
            reason, message = _classify(exc), f"{type(exc).__name__}: {exc}"
    stop_error = _tell_stop(world.link)
    summary = summarize(events, s, reason, cfg.experiment.paper_iterations if cfg.experiment else None)
    if stop_error:
        summary["stop_command"] = stop_error
    return Outcome(reason, message, summary)


class _DeferredSigint:
    """Ctrl-C (or SIGTERM) during the loop sets a flag checked at safe points (before a
    grab and before a send), so an iteration is never cut in half and its line is always
    whole; a second one interrupts at once. Only the main thread gets signals."""

    def __init__(self):
        self.requested = False
        self._previous = None

    def _handler(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = (signal.signal(signal.SIGINT, self._handler),
                              signal.signal(signal.SIGTERM, self._handler))
        return self

    def __exit__(self, *exc):
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous[0])
            signal.signal(signal.SIGTERM, self._previous[1])
            self._previous = None


def _tell_stop(link) -> str | None:
    """Tell the controller to stop; a failure here is recorded, never raised over the real reason."""
    try:
        link.stop()
        return None
    except BaseException as exc:  # noqa: BLE001 - the controller may be the thing that failed
        return f"stop command failed: {type(exc).__name__}: {exc}"


# --- the terminal ----------------------------------------------------------------------------

# Both fit an 80-column terminal (and a pipe, which rich treats as 80 wide) with the longest
# state, for any motion within the link's step limits (50 mm, 15 deg).
PROGRESS_HEADER = (f"{'':11} {'v mm / iteration':^20} {'w deg / iteration':^17} {'ms':>5}\n"
                   f"{'it':>3} {'|e| px':>7} {'x':>6} {'y':>6} {'z':>6} {'x':>5} {'y':>5} {'z':>5} "
                   f"{'iter':>4} {'sw':>4} state")


def progress_line(ev: dict, dt: float = 1.0) -> str:
    """One iteration on the terminal: iteration, error norm |f - fd| px, the camera's motion
    over the iteration (V dt, camera frame), the iteration's wall time and its software time
    (ms), state."""
    V = ev.get("V")
    err = ev.get("e_final_px")
    ms = ev.get("ms", {})
    cyc = ms.get("iteration", float("nan"))
    twist = " " * 38 if V is None else (" ".join(f"{x * dt * 1000:+6.2f}" for x in V[:3]) + " "
                                        + " ".join(f"{math.degrees(x * dt):+5.2f}" for x in V[3:]))
    err_s = "      -" if err is None else f"{err:7.2f}"
    sw = ms.get("software")
    return f"{ev['k']:3d} {err_s} {twist} {cyc:4.0f} {'   -' if sw is None else f'{sw:4.1f}'} {ev['state']}"


def summary_table(outcome: Outcome, run_dir: Path):
    from rich.table import Table

    t = Table(title=f"cell servo: {outcome.reason} (exit {outcome.exit_code})", show_header=False)
    t.add_column(style="bold")
    t.add_column()
    s = outcome.summary
    rows = [("message", outcome.message),
            ("iterations to converge", f"{s['iterations_to_converge']}" + (
                f"  (paper: {s['paper_iterations']})" if s.get("paper_iterations") else "")),
            ("frames / commands sent", f"{s['frames']} / {s['commands_sent']}"),
            ("final error", f"{s['final_error_px']} px (threshold {s['threshold_px']} px)"),
            ("all features in view", f"{s['all_features_in_view']} (closest to border {s['min_border_px']} px)"),
            ("software ms / iteration", f"median {s['software_ms_median']}, p95 {s['software_ms_p95']} "
                                        "(grab + detect + control + send)"),
            ("cycle ms / iteration", f"median {s['cycle_ms_median']} (wall time: with the camera, "
                                     "motion, acknowledgement and recording)"),
            ("stage medians ms", ", ".join(f"{k} {v}" for k, v in s["stage_ms_median"].items())),
            ("run folder", str(run_dir))]
    if s.get("stop_command"):
        rows.insert(1, ("stop command", s["stop_command"]))
    for r in rows:
        t.add_row(*r)
    return t


# --- the worlds: the loop's two edges --------------------------------------------------------

def experiment_geometry(cfg: CellConfig) -> tuple[np.ndarray, np.ndarray, float]:
    """(b_T_o, c_T_o at the desired view, PnP misfit px) of the simulated cell's experiment.

    The plate is put where the experiment's initial joints see its initial corners,
    and the desired view is the camera pose that sees its desired corners (Table 6).
    """
    from .scenario import pose_from_corners

    exp = cfg.experiment
    b_T_c0 = cfg.robot.fk_camera(np.radians(exp.q0_deg))
    o_T_c0, rms0 = pose_from_corners(cfg.camera, cfg.plate, exp.initial_px)
    o_T_cd, rms_d = pose_from_corners(cfg.camera, cfg.plate, exp.desired_px)
    return b_T_c0 @ inv_T(o_T_c0), inv_T(o_T_cd), max(rms0, rms_d)


def _detector(cfg: CellConfig, reference_bgr: np.ndarray):
    from vision.pipeline import Detector, ReferenceImageError, load_params

    try:
        return Detector.from_reference(reference_bgr, load_params(cfg.vision_params))
    except ReferenceImageError as exc:
        where = str(cfg.reference_image) if cfg.reference_image else "rendered reference view"
        raise ConfigError(cfg.path, "reference.image", where, str(exc)) from None


def _reference_features(cfg: CellConfig, detector) -> np.ndarray:
    if cfg.reference_px is not None:
        return cfg.reference_px.reshape(8).copy()
    return np.asarray(detector.reference_corners_px, float).reshape(8)


def _nuisances(cfg: CellConfig):
    from dataclasses import fields

    from vision.render import Nuisances

    if not cfg.nuisances:
        return None
    allowed = {f.name for f in fields(Nuisances)} - {"distractors"}
    sec = Section(cfg.path, cfg.nuisances, "simulation.nuisances")
    sec.unknown_keys(allowed)
    return Nuisances(**{k: (sec.int(k) if k == "jpeg_quality" else sec.num(k, nonneg=True)) for k in cfg.nuisances})


def link_settings(cfg: CellConfig, workspace_override: dict | None = None, timeouts: dict | None = None):
    """The link's settings (config/irc5.yaml or the cell's ``irc5``), with the simulated cell's overrides."""
    from .protocol import load_link_config

    lc = load_link_config(cfg.irc5_path)
    if workspace_override:
        lc = replace(lc, limits=replace(lc.limits, **workspace_override))
    if timeouts:
        lc = replace(lc, timeouts=replace(lc.timeouts, **timeouts))
    return lc


def simulated_world(cfg: CellConfig, stack: ExitStack, faults=None, timeouts: dict | None = None) -> World:
    """The built-in cell: mock IRC5 in-process (real FTP on 127.0.0.1), rendered frames, real vision.

    ``faults`` (mock_irc5.Faults) and ``timeouts`` (protocol.Timeouts fields) are for fault drills.
    """
    from vision.render import render_plate
    from vision.sources import SimulatedCamera

    from .mock_irc5 import Faults, mock_cell

    b_T_o, c_T_o_d, misfit = experiment_geometry(cfg)
    reference = render_plate(cfg.camera, cfg.plate, c_T_o_d)
    detector = _detector(cfg, reference)
    mock, link = stack.enter_context(mock_cell(
        q0_deg=tuple(cfg.experiment.q0_deg), speedup=cfg.speedup, faults=faults or Faults(),
        cfg=link_settings(cfg, cfg.workspace_override, timeouts)))
    f_T_c = cfg.robot.f_T_c
    frames = iter(range(1 << 62))
    gone = cfg.remove_plate_at_frame
    exposure = [None]

    def c_T_o() -> np.ndarray:
        # The camera renders from the arm's true pose, not from what the link reported.
        exposure[0] = time.perf_counter()
        if gone is not None and next(frames) >= gone:
            return np.array([[1.0, 0, 0, 5.0], [0, 1.0, 0, 0], [0, 0, 1.0, 1.0], [0, 0, 0, 1.0]])  # out of view
        return inv_T(mock.true_b_T_f() @ f_T_c) @ b_T_o

    source = stack.enter_context(SimulatedCamera(cfg.camera, cfg.plate, c_T_o, nuisances=_nuisances(cfg)))
    return World(source, link, detector, _reference_features(cfg, detector), b_T_o, reference,
                 {"world": "simulated", "scenario": cfg.experiment.name, "mock_port": mock.port,
                  "speedup": cfg.speedup, "pnp_misfit_px": misfit, "c_T_o_desired": c_T_o_d,
                  "experiment": {"q0_deg": cfg.experiment.q0_deg, "initial_px": cfg.experiment.initial_px,
                                 "desired_px": cfg.experiment.desired_px,
                                 "paper_iterations": cfg.experiment.paper_iterations}},
                 camera_wait=lambda: None if exposure[0] is None else (exposure[0], None))


class FreshFrames:
    """A camera's frames taken after the robot stopped: a webcam driver queues a few
    frames, exposed while the arm was still moving; ``discard`` of them are dropped
    before each grab. Dropping them is waiting for the camera, timed apart
    (``camera_wait``); the grab of the fresh frame counts as software time."""

    def __init__(self, source, discard: int):
        self.source, self.discard = source, int(discard)
        self._wait: tuple[float, float] | None = None

    def grab(self):
        t0 = time.perf_counter()
        for _ in range(self.discard):
            self.source.grab()
        self._wait = (t0, time.perf_counter())
        return self.source.grab()

    def camera_wait(self) -> tuple[float, float] | None:
        return self._wait


def real_world(cfg: CellConfig, stack: ExitStack) -> World:
    """The real cell: webcam + IRC5 over FTP."""
    import cv2

    from vision.sources import WebcamSource

    from .irc5 import IRC5Link

    check_depth_source(cfg)
    reference = cv2.imread(str(cfg.reference_image), cv2.IMREAD_COLOR)
    if reference is None:
        raise ConfigError(cfg.path, "reference.image", str(cfg.reference_image), "not a readable image")
    detector = _detector(cfg, reference)  # a reference without a plate fails here, before anything moves
    src = cfg.source
    webcam = stack.enter_context(WebcamSource(src["device"], src["width_px"], src["height_px"], src["fps"]))
    source = FreshFrames(webcam, src["discard_frames"])
    link = stack.enter_context(IRC5Link(link_settings(cfg)))
    return World(source, link, detector, _reference_features(cfg, detector), cfg.b_T_o, reference,
                 {"world": "real", "scenario": None}, camera_wait=source.camera_wait)


def start_document(cfg: CellConfig, world: World) -> dict:
    from dataclasses import asdict

    return {
        **world.meta, "config_file": str(cfg.path),
        "camera": asdict(cfg.camera), "plate": asdict(cfg.plate),  # replay rebuilds Camera(**camera)
        "f_T_c": cfg.robot.f_T_c, "b_T_o": world.b_T_o, "fd_px": world.fd_px,
        "reference_source": "config" if cfg.reference_px is not None else "image",
        "servo": asdict(cfg.servo), "exit_codes": EXIT_CODES,
    }


def _vision_text(cfg: CellConfig) -> dict[str, str]:
    path = cfg.vision_params or (CONFIG_DIR / "vision.yaml")
    return {"vision.yaml": Path(path).read_text()} if Path(path).is_file() else {}


def open_run(cfg: CellConfig, world: World, root: Path | None = None):
    from .runlog import RunWriter, new_run_dir

    name = cfg.experiment.name if cfg.experiment else "real"
    path = new_run_dir(root or cfg.output_root, name)
    return RunWriter(path, start_document(cfg, world), cfg.text, world.reference_bgr, _vision_text(cfg))


def stop_document(outcome: Outcome) -> dict:
    return {"reason": outcome.reason, "exit_code": outcome.exit_code, "message": outcome.message,
            "summary": outcome.summary}


# --- the command -----------------------------------------------------------------------------

def build_world(cfg: CellConfig, stack: ExitStack) -> World:
    return simulated_world(cfg, stack) if cfg.world == "simulated" else real_world(cfg, stack)


def servo(cfg: CellConfig, *, out_root: Path | None = None, console=None, world_factory=build_world) -> tuple[Outcome, Path]:
    """One servo run, start to finish: world up, run folder, loop, stop document, world down."""
    from rich.console import Console

    console = console or Console()
    with ExitStack() as stack:
        world = world_factory(cfg, stack)  # nothing is written before the world is up
        writer = open_run(cfg, world, out_root)
        # soft_wrap: a long path stays one line (copyable) even where rich would break it at 80 columns
        console.print(f"run folder: {writer.path}", soft_wrap=True, highlight=False)
        console.print(PROGRESS_HEADER, highlight=False)
        with _DeferredSigint():  # a Ctrl-C as the run ends must not cost its stop document
            outcome = run_servo(cfg, world, writer, on_iteration=lambda ev: console.print(
                progress_line(ev, cfg.servo.dt), highlight=False, soft_wrap=True))
            try:
                writer.close(stop_document(outcome))
            except OSError as exc:  # the folder is gone or the disk full: the run's outcome still stands
                outcome = Outcome("record_error", f"{outcome.message}; the stop document could not be written "
                                  f"({type(exc).__name__}: {exc})", outcome.summary)
    console.print(summary_table(outcome, writer.path))
    return outcome, writer.path


def servo_cmd(
    config: Path | None = typer.Option(None, help="The cell (config/cell.example.yaml shows the real one); "
                                        "default: the built-in simulated cell, config/cell.yaml."),
    scenario: str | None = typer.Option(None, help="The simulated cell's experiment (Table 6): test5, test6 "
                                          "(config/experiments/) or a YAML path."),
    out: Path | None = typer.Option(None, help="Folder under which the run folder is written (default: the "
                                     "config's output.root, runs/)."),
    plan: str | None = typer.Option(None, help="line, spline or bezier: replaces the config's image trajectory "
                                      "(eqs. 13-16)."),
    max_iterations: int | None = typer.Option(None, help="Replaces the config's limits.max_iterations."),
) -> None:
    """Servo to the reference view (the paper's Figure 1 loop); with no --config, the built-in simulated cell.

    Prints each iteration, a summary and the run folder (docs/servo.md).

    Exit codes: 0 converged, 2 bad input, 3 not converged (step limit or timeout), 4 features lost, 5 command refused, 6 controller silent, 7 stale pose, 8 link error, 9 camera error, 10 control error, 11 record error, 12 internal error, 130 interrupted (Ctrl-C or SIGTERM).
    """
    from .cli import fail
    from .link import LinkError
    from vision.sources import FrameSourceError

    try:
        cfg = load_cell_config(config, scenario=scenario)
        if plan is not None:
            if plan not in TRAJECTORIES:
                raise ConfigError("command line", "--plan", plan, f"must be one of {list(TRAJECTORIES)}")
            cfg = replace(cfg, servo=replace(cfg.servo, plan_kind=plan))
        if max_iterations is not None:
            if max_iterations < 1:
                raise ConfigError("command line", "--max-iterations", max_iterations, "must be >= 1")
            cfg = replace(cfg, servo=replace(cfg.servo, max_iterations=max_iterations))
        outcome, _ = servo(cfg, out_root=out)
    except ConfigError as exc:
        fail(str(exc))
    except (LinkError, FrameSourceError) as exc:  # before the first frame: nothing moved
        fail(f"cannot start the cell: {type(exc).__name__}: {exc}", code=EXIT_CODES[_classify(exc)])
    except OSError as exc:  # e.g. the output folder cannot be written
        fail(f"{type(exc).__name__}: {exc}")
    except KeyboardInterrupt:
        fail("interrupted before the run started", code=EXIT_CODES["interrupted"])
    raise typer.Exit(outcome.exit_code)
