"""The mock IRC5: an FTP server like the controller's, running a twin of our RAPID module.

- ``Controller`` mirrors rapid/IbvsServer.mod procedure by procedure: the same files,
  the same checks in the same order (protocol.check_seq / check_target), the same
  state file, PERS variables that survive a program restart. It drives a simulated
  IRB 1200 (cell.robot: FK, IK, axis ranges, speed limits); a move takes the time
  its speed and the joint speed limits imply, divided by ``speedup``.
- ``MockIRC5`` serves ``/hd0a/<SYSTEM>/HOME`` with pyftpdlib on 127.0.0.1 (one
  account, every path kept inside its root) and runs the controller in a thread.
  ``Faults`` injects what a real cell does to a link.
- ``SimLink`` runs the same Controller in-process with no FTP and instant motion.
- ``mock_cell(...)`` starts a mock on an ephemeral port and yields (mock, IRC5Link).
"""

from __future__ import annotations

import contextlib
import logging
import math
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator

import numpy as np
import typer

from . import protocol as P
from .geometry import pose_from_mm_quat, pose_to_mm_quat
from .link import LinkError, RobotState, command_for, preflight, require_done
from .robot import Robot, robot_from_file, with_camera

if TYPE_CHECKING:
    from .irc5 import IRC5Link

# pyftpdlib configures stderr logging of every FTP command unless its logger has a handler.
_FTP_LOG = logging.getLogger("pyftpdlib")
_FTP_LOG.addHandler(logging.NullHandler())
_FTP_LOG.setLevel(logging.WARNING)

DEFAULT_SYSTEM = "IRB1200_SIM"
DEFAULT_USER = "ibvs"
DEFAULT_PASSWORD = "mock-only"
#: The paper's Test 5 start (section 5.2), deg: config/experiments/test5.yaml's initial_joints_deg (a test holds them equal).
Q_TEST5_DEG = (0.0, 40.7, -64.5, 0.0, 108.5, -25.2)


@dataclass(frozen=True)
class Faults:
    """What can go wrong, on purpose. Counters are 1-based; None or 0 is off."""

    drop_after_ftp_commands: int | None = None  # each FTP session is cut at its N-th command
    upload_chunk_delay_s: float = 0.0           # uploads arrive 16 bytes at a time, this far apart
    refuse_rename: bool = False                  # RNFR and the controller's RenameFile both fail
    corrupt_state_at: int | None = None          # the N-th answer is written garbled (heartbeat repairs)
    freeze_state_at: int | None = None           # from the N-th answer on, state.txt is never rewritten
    restart_at: int | None = None                # program restart half-way through the N-th motion


class _Restart(Exception):
    """Internal: the program pointer goes back to main (a restart, or the stop trap's ExitCycle)."""


class Arm:
    """The simulated IRB 1200's true joints (thread-safe); what a simulated camera renders from."""

    def __init__(self, robot: Robot, q0_deg):
        self.robot = with_camera(robot, np.eye(4))  # IK and FK of the flange
        q = np.radians(np.asarray(q0_deg, dtype=float))
        if q.shape != (6,) or not self.robot.within_limits(q):
            raise ValueError(f"initial joints {list(q0_deg)} deg: need 6 angles inside the axis ranges")
        self._q = q
        self._lock = threading.Lock()

    def q_rad(self) -> np.ndarray:
        with self._lock:
            return self._q.copy()

    def set_q(self, q_rad: np.ndarray) -> None:
        with self._lock:
            self._q = np.asarray(q_rad, dtype=float).copy()

    def b_T_f(self) -> np.ndarray:
        return self.robot.fk(self.q_rad())


@dataclass(frozen=True)
class Pers:
    """RAPID PERS variables: they keep their values over a program restart."""

    last_seq: int = 0
    last_status: int = int(P.Status.READY)
    last_reason: str = ""


@dataclass(frozen=True)
class Decision:
    seq: int
    status: P.Status
    reason: str
    q_target_rad: np.ndarray | None = None  # set: move there
    speed_mm_s: float = 0.0
    p_mm: tuple = ()
    quat: tuple = ()


class Controller:
    """The Python twin of rapid/IbvsServer.mod (see its procedures of the same names)."""

    def __init__(self, home: Path, cfg: P.LinkConfig, arm: Arm, *, speedup: float = 1.0,
                 faults: Faults = Faults(), clock: Callable[[], float] = time.monotonic):
        self.dir = Path(home) / cfg.folder
        self.cfg, self.arm, self.speedup, self.faults, self.clock = cfg, arm, float(speedup), faults, clock
        self.pers = Pers()
        self.executed: list[int] = []   # seqs that moved the robot (a test's ground truth)
        self.answers = 0
        self.answered = 0
        self.incomplete_seen = 0        # passes that found a file without its END line
        self.restarts = 0
        self.restart_requested = False
        self.main()

    # --- VAR initialisation: PROC main's start --------------------------------------
    def main(self) -> None:
        self.t0 = self.clock()
        self.seq, self.status, self.reason = 0, P.Status.READY, "ready"
        self.rename_ok = True
        self.wait_since: float | None = None
        self.beat_at = -math.inf
        self.dir.mkdir(parents=True, exist_ok=True)
        self.write_state(answer=False)

    def path(self, name: str) -> Path:
        return self.dir / name

    # --- the polling loop --------------------------------------------------------------
    def poll_once(self) -> None:
        """One pass of main's WHILE loop (before its WaitTime)."""
        if self.restart_requested:
            self.restart_requested = False
            raise _Restart()
        if self.path(P.STOP_FILE).exists():
            self.handle_file(P.STOP_FILE, P.STOP_MARK, len(P.STOP_FIELDS), self.handle_stop)
        elif self.path(P.CMD_FILE).exists():
            self.handle_file(P.CMD_FILE, P.CMD_MARK, len(P.CMD_FIELDS), self.handle_cmd)
        elif self.clock() - self.beat_at >= self.cfg.polling.heartbeat_s:
            self.write_state(answer=False)

    def run(self, stop: threading.Event) -> None:
        """Until ``stop`` is set; a restart fault sends the program pointer back to main."""
        while not stop.is_set():
            try:
                self.poll_once()
            except _Restart:
                self.restarts += 1
                self.main()
            except FileNotFoundError:
                pass  # the PC replaced a file between our looks: read it next pass
            stop.wait(self.cfg.polling.controller_poll_s)

    # --- PROC HandleFile: ScanFile then the parse ----------------------------------------
    def handle_file(self, name: str, marker: str, n_values: int, handler) -> None:
        try:
            # Bytes, not read_text: universal newlines would turn CRLF into the LF RAPID needs.
            text = self.path(name).read_bytes().decode("ascii", errors="replace")
        except FileNotFoundError:
            return  # gone between our looks (the PC replaced it): look again next pass
        parsed = P.scan(text, marker, n_values)
        if parsed.kind == "incomplete":
            self.incomplete_seen += 1
            now = self.clock()
            if self.wait_since is None:
                self.wait_since = now  # still being written: look again next pass
                return
            if now - self.wait_since < self.cfg.timeouts.incomplete_timeout_s:
                return
            parsed = P.Parsed("malformed", reason="no end line")
        self.wait_since = None
        self.path(name).unlink(missing_ok=True)  # consumed: the PC may write the next one
        handler(parsed)

    def handle_stop(self, parsed: P.Parsed) -> None:
        seq = 0
        if parsed.kind == "ok":
            kind, _, _ = P.check_seq(parsed.values[0], 0)
            seq = int(parsed.values[0]) if kind == "new" else 0
        self.obey_stop(seq)

    def obey_stop(self, seq: int) -> None:
        self.path(P.CMD_FILE).unlink(missing_ok=True)  # a pending move must not run after a stop
        if seq > self.pers.last_seq:
            self.pers = replace(self.pers, last_seq=seq)
        self.answer(seq, P.Status.STOPPED, "stopped")

    def handle_cmd(self, parsed: P.Parsed) -> None:
        d = self.decide(parsed)
        if d.q_target_rad is not None:
            d = self.do_move(d)
        self.answer(d.seq, d.status, d.reason)

    # --- the checks: PROC CheckCmd ------------------------------------------------------
    def decide(self, parsed: P.Parsed) -> Decision:
        if parsed.kind != "ok":
            return Decision(0, P.Status.MALFORMED, parsed.reason)
        cmd = P.decode_command(parsed.values)
        kind, status, reason = P.check_seq(parsed.values[0], self.pers.last_seq)
        if kind == "refused":
            seq = cmd.seq if 1 <= cmd.seq <= P.SEQ_MAX else 0
            return Decision(seq, status, reason)
        if kind == "resend":  # acknowledged again, never executed twice
            return Decision(cmd.seq, P.Status(self.pers.last_status), self.pers.last_reason)
        cur_p, cur_q = pose_to_mm_quat(self.arm.b_T_f())
        verdict = P.check_target(cmd.p_mm, cmd.quat, cmd.speed_mm_s, cur_p, cur_q, self.cfg.limits)
        if verdict is None:
            q = self.arm.robot.ik_camera(pose_from_mm_quat(cmd.p_mm, cmd.quat), self.arm.q_rad())
            if q is None:
                verdict = (P.Status.UNREACHABLE, "no joint solution inside the axis ranges")
        if verdict is not None:
            self.remember(cmd.seq, verdict[0], verdict[1])
            return Decision(cmd.seq, verdict[0], verdict[1])
        # Accepted: remembered before moving, so a restart mid-move cannot run it again.
        self.remember(cmd.seq, P.Status.MOTION_ERROR, "move interrupted by a restart")
        return Decision(cmd.seq, P.Status.DONE, "done", q, cmd.speed_mm_s, cmd.p_mm, cmd.quat)

    def remember(self, seq: int, status: P.Status, reason: str) -> None:
        self.pers = Pers(seq, int(status), reason)

    # --- PROC DoMove: MoveL with the stop trap polling ------------------------------------
    def move_duration_s(self, d: Decision) -> float:
        """The time MoveL needs: the slowest of TCP speed, orientation speed, joint speeds."""
        cur_p, cur_q = pose_to_mm_quat(self.arm.b_T_f())
        q_now = self.arm.q_rad()
        t = max(P.nominal_move_s(d.p_mm, d.quat, d.speed_mm_s, cur_p, cur_q, self.cfg.motion.orient_speed_deg_s),
                float(np.max(np.abs(d.q_target_rad - q_now) / self.arm.robot.qd_max_rad_s)))
        return t / self.speedup

    def do_move(self, d: Decision) -> Decision:
        if self.path(P.STOP_FILE).exists():  # came while the command was checked: never start
            self.remember(d.seq, P.Status.STOPPED, "stopped by stop command before move")
            return replace(d, status=P.Status.STOPPED, reason="stopped by stop command before move")
        self.executed.append(d.seq)
        q0, q1 = self.arm.q_rad(), d.q_target_rad
        duration = self.move_duration_s(d)
        start = self.clock()
        restart_here = self.faults.restart_at == len(self.executed)
        while True:
            s = 1.0 if duration <= 0 else min(1.0, (self.clock() - start) / duration)
            # Joints are interpolated on the way (MoveL is straight in Cartesian space; the
            # end pose is exact, and nothing reads the path in between but a stop).
            self.arm.set_q(q0 + s * (q1 - q0))
            if s >= 1.0:
                break
            if restart_here and s >= 0.5 or self.restart_requested:
                self.restart_requested = False
                raise _Restart()
            if self.path(P.STOP_FILE).exists():
                # TRAP StopTrap: StopMove, ClearPath, remember STOPPED, ExitCycle. The
                # robot stays where it stopped; main starts over and answers the stop.
                self.remember(d.seq, P.Status.STOPPED, "stopped by stop command during move")
                raise _Restart()
            time.sleep(min(self.cfg.polling.controller_poll_s, max(0.0, duration * (1 - s))))
        self.remember(d.seq, P.Status.DONE, "done")
        return d

    # --- PROC WriteState / CommitState -------------------------------------------------
    def answer(self, seq: int, status: P.Status, reason: str) -> None:
        self.seq, self.status, self.reason = seq, status, reason
        self.answers += 1
        self.write_state(answer=True)
        self.answered = self.answers  # after the write: what a test may wait for

    def state(self) -> P.State:
        p_mm, quat = pose_to_mm_quat(self.arm.b_T_f())
        return P.State(self.seq, int(self.status), self.reason, self.pers.last_seq, tuple(p_mm), tuple(quat),
                       tuple(np.degrees(self.arm.q_rad())), self.clock() - self.t0)

    def write_state(self, *, answer: bool) -> None:
        self.beat_at = self.clock()
        f = self.faults
        if f.freeze_state_at and self.answers >= f.freeze_state_at:
            return
        text = P.encode_state(self.state())
        if answer and f.corrupt_state_at == self.answers:
            text = text.replace("\n", "\n#", 3)  # garbled lines, END still last: malformed
        if self.rename_ok:
            self.path(P.STATE_TMP).write_text(text)
            try:
                self.commit_state()
                return
            except OSError:
                self.rename_ok = False  # from now on write in place; the END line marks completion
        self.path(P.STATE_FILE).write_text(text)

    def commit_state(self) -> None:
        if self.faults.refuse_rename:
            raise PermissionError("RenameFile refused (mock fault)")
        # As RAPID does it: RenameFile will not overwrite, so remove first.
        self.path(P.STATE_FILE).unlink(missing_ok=True)
        self.path(P.STATE_TMP).rename(self.path(P.STATE_FILE))

    # --- SimLink's entry: one command, no files, instant motion -------------------------
    def answer_text(self, text: str) -> P.State:
        d = self.decide(P.scan(text, P.CMD_MARK, len(P.CMD_FIELDS)))
        if d.q_target_rad is not None:
            self.executed.append(d.seq)
            self.arm.set_q(d.q_target_rad)
            self.remember(d.seq, P.Status.DONE, "done")
        self.seq, self.status, self.reason = d.seq, d.status, d.reason
        return self.state()


# --- the FTP server ----------------------------------------------------------------------
def _handler_class(mock: "MockIRC5"):
    from pyftpdlib.handlers import DTPHandler, FTPHandler

    faults = mock.faults

    class SlowDTP(DTPHandler):
        """Uploads land on disk 16 bytes at a time, so a reader can see a half-written file."""

        ac_in_buffer_size = 16

        def handle_read(self):
            super().handle_read()
            if self.file_obj is not None and not self.file_obj.closed:
                self.file_obj.flush()
            if not self.transfer_finished and self.connected:
                self.del_channel()
                self.ioloop.call_later(faults.upload_chunk_delay_s, self._resume)

        handle_read_event = handle_read  # the base class binds the name to its own method

        def _resume(self):
            if self.connected and not self._closed:
                self.add_channel(events=self.ioloop.READ)

    class Handler(FTPHandler):
        banner = "mock IRC5 FTP server ready"
        auth_failed_timeout = 0.2  # pyftpdlib's 3 s would slow every login test
        if faults.upload_chunk_delay_s > 0:
            dtp_handler = SlowDTP

        def pre_process_command(self, line, cmd, arg):
            self._n_cmds = getattr(self, "_n_cmds", 0) + 1
            if faults.drop_after_ftp_commands and self._n_cmds >= faults.drop_after_ftp_commands:
                mock.drops += 1
                self.close()
                return
            super().pre_process_command(line, cmd, arg)

        def ftp_RNFR(self, path):
            if faults.refuse_rename:
                self.respond("550 Rename not allowed (mock fault).")
                return
            super().ftp_RNFR(path)

    return Handler


class MockIRC5:
    """A mock IRC5 on 127.0.0.1: FTP server + controller thread. Use ``start()`` / ``stop()``."""

    def __init__(self, *, port: int = 0, home_dir: str | Path | None = None, system: str = DEFAULT_SYSTEM,
                 user: str = DEFAULT_USER, password: str = DEFAULT_PASSWORD, q0_deg=Q_TEST5_DEG,
                 speedup: float = 1.0, faults: Faults = Faults(), cfg: P.LinkConfig | None = None,
                 robot: Robot | None = None):
        if speedup <= 0:
            raise ValueError(f"speedup {speedup} must be > 0")
        self.cfg = cfg if cfg is not None else P.load_link_config()
        self.system, self.user, self.password = system, user, password
        self.faults, self.speedup = faults, speedup
        self.arm = Arm(robot if robot is not None else robot_from_file(), q0_deg)
        self._own_root = home_dir is None
        self.root = Path(tempfile.mkdtemp(prefix="mock_irc5_")) if home_dir is None else Path(home_dir)
        self.home_dir = self.root / "hd0a" / system / "HOME"
        self.port = port
        self.drops = 0
        self.controller: Controller | None = None
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._server = None

    # --- lifecycle ---------------------------------------------------------------------
    def start(self) -> "MockIRC5":
        from pyftpdlib.authorizers import DummyAuthorizer
        from pyftpdlib.ioloop import IOLoop
        from pyftpdlib.servers import FTPServer

        self.home_dir.mkdir(parents=True, exist_ok=True)
        auth = DummyAuthorizer()
        auth.add_user(self.user, self.password, str(self.root), perm="elradfmw")
        handler = _handler_class(self)
        handler.authorizer = auth
        handler.passive_ports = None
        self._server = FTPServer(("127.0.0.1", self.port), handler, ioloop=IOLoop())
        self.port = self._server.address[1]
        previous = self.controller
        self.controller = Controller(self.home_dir, self.cfg, self.arm, speedup=self.speedup, faults=self.faults)
        if previous is not None:  # a reboot: PERS and the record of executed seqs survive
            self.controller.pers, self.controller.executed = previous.pers, previous.executed
        self._stop.clear()
        self._threads = [threading.Thread(target=self._serve, name="mock-irc5-ftp", daemon=True),
                         threading.Thread(target=self.controller.run, args=(self._stop,), name="mock-irc5-rapid",
                                          daemon=True)]
        for t in self._threads:
            t.start()
        return self

    def _serve(self) -> None:
        server = self._server
        try:
            while not self._stop.is_set():
                server.ioloop.loop(timeout=0.01, blocking=False)
        finally:
            server.close_all()

    def _halt(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5)
        self._threads = []

    def reboot(self, down_s: float = 0.0) -> None:
        """A controller reboot: every FTP session drops, nothing listens for ``down_s``, then the
        program starts from main on the same port (PERS kept, the robot where it was)."""
        self._halt()
        time.sleep(down_s)
        self.start()

    def stop(self) -> None:
        """Stop the server and the controller; safe to call twice."""
        self._halt()
        if self._own_root:
            shutil.rmtree(self.root, ignore_errors=True)
            self._own_root = False

    def __enter__(self) -> "MockIRC5":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- what tests and the simulated camera read -------------------------------------
    def true_b_T_f(self) -> np.ndarray:
        """The simulated robot's flange pose in the base frame (m), read in-process."""
        return self.arm.b_T_f()

    def true_q_deg(self) -> np.ndarray:
        return np.degrees(self.arm.q_rad())

    def executed(self) -> list[int]:
        """Sequence numbers that moved the robot, in order."""
        return list(self.controller.executed) if self.controller else []

    def restart_controller(self) -> None:
        """Program restart (PP to main): VARs reset, PERS kept, the robot stays where it is."""
        self.controller.restart_requested = True

    def link_config(self, **overrides) -> P.LinkConfig:
        """This mock's connection settings in a LinkConfig for IRC5Link."""
        fields = {"host": "127.0.0.1", "port": self.port, "user": self.user, "password": self.password,
                  "system": None, **overrides}
        conn = replace(self.cfg.connection, **fields)
        return replace(self.cfg, connection=conn)


def fast_config(cfg: P.LinkConfig | None = None, *, pc_poll_s: float = 0.001, controller_poll_s: float = 0.002,
                heartbeat_s: float = 0.05, ack_timeout_s: float = 1.0, resends: int = 2,
                stale_after_s: float = 0.3, incomplete_timeout_s: float = 0.3) -> P.LinkConfig:
    """The shipped config with short periods, for tests and hardware-free runs."""
    cfg = cfg if cfg is not None else P.load_link_config()
    return replace(cfg, polling=P.Polling(pc_poll_s, controller_poll_s, heartbeat_s),
                   timeouts=P.Timeouts(ack_timeout_s, resends, stale_after_s, incomplete_timeout_s))


# --- SimLink: the emulation in-process, no FTP --------------------------------------------
class SimLink:
    """A RobotLink over the controller emulation directly: same checks, instant motion."""

    def __init__(self, q0_deg=Q_TEST5_DEG, cfg: P.LinkConfig | None = None, robot: Robot | None = None):
        self.cfg = cfg if cfg is not None else P.load_link_config()
        self.arm = Arm(robot if robot is not None else robot_from_file(), q0_deg)
        self._dir = tempfile.TemporaryDirectory(prefix="simlink_")
        self.controller = Controller(Path(self._dir.name), self.cfg, self.arm)
        self._seq = 0
        self._closed = False

    def _check_open(self) -> None:
        if self._closed:
            raise LinkError("SimLink is closed")

    def read_state(self) -> RobotState:
        self._check_open()
        return RobotState.from_protocol(self.controller.state())

    def move(self, b_T_f_target: np.ndarray, on_sent: Callable[[], None] | None = None) -> RobotState:
        self._check_open()
        cmd = command_for(self._seq + 1, b_T_f_target, self.cfg.motion.speed_mm_s)
        preflight(cmd, self.read_state(), self.cfg.limits)
        self._seq += 1
        if on_sent is not None:
            on_sent()
        return require_done(RobotState.from_protocol(self.controller.answer_text(P.encode_command(cmd))))

    def stop(self) -> None:
        """Obeyed at once (motion is instant here); a no-op after close()."""
        if not self._closed:
            self._seq += 1
            self.controller.obey_stop(self._seq)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._dir.cleanup()

    def true_b_T_f(self) -> np.ndarray:
        return self.arm.b_T_f()

    def __enter__(self) -> "SimLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@contextlib.contextmanager
def mock_cell(q0_deg=Q_TEST5_DEG, speedup: float = 1.0, faults: Faults = Faults(),
              cfg: P.LinkConfig | None = None, **link_overrides) -> Iterator[tuple[MockIRC5, "IRC5Link"]]:
    """``with mock_cell(q0_deg=..., speedup=...) as (mock, link):`` a mock IRC5 on an
    ephemeral port and a connected IRC5Link to it; both are closed on exit."""
    from .irc5 import IRC5Link

    mock = MockIRC5(q0_deg=q0_deg, speedup=speedup, faults=faults, cfg=cfg)
    try:
        link = IRC5Link(mock.start().link_config(**link_overrides))
        try:
            yield mock, link
        finally:
            link.close()
    finally:
        mock.stop()


# --- the command -----------------------------------------------------------------------------
def mock_irc5_cmd(
    port: int = typer.Option(2121, help="FTP port on 127.0.0.1 (0: any free port, printed)."),
    speedup: float = typer.Option(1.0, help="A move takes 1/K of the time its speed and the joint speed limits imply."),
    system: str = typer.Option(DEFAULT_SYSTEM, help="System name: the FTP root serves /hd0a/SYSTEM/HOME."),
    user: str = typer.Option(DEFAULT_USER, help="The only FTP account accepted."),
    password: str = typer.Option(DEFAULT_PASSWORD, help="Its password (a mock's; never a real controller's)."),
    q0: str = typer.Option(",".join(f"{v:g}" for v in Q_TEST5_DEG),
                           help="Initial joint angles, 6 comma-separated deg (default: Test 5 of Table 6)."),
    config: Path | None = typer.Option(None, help="The link file (default config/irc5.yaml): folder, polling, limits."),
) -> None:
    """Run a mock IRC5 (FTP on 127.0.0.1 + the RAPID module's emulation) until Ctrl-C."""
    from .cli import fail

    try:
        q0_deg = [float(v) for v in q0.split(",")]
    except ValueError:
        fail(f"--q0: {q0!r} is not 6 comma-separated angles in deg")
    if not 0 <= port <= 65535:
        fail(f"--port: {port} not in 0..65535")
    if speedup <= 0:
        fail(f"--speedup: {speedup} must be > 0")
    cfg = P.load_link_config(config)
    try:
        mock = MockIRC5(port=port, system=system, user=user, password=password, q0_deg=q0_deg,
                        speedup=speedup, cfg=cfg)
    except ValueError as exc:
        fail(f"--q0: {exc}")
    try:
        mock.start()
    except OSError as exc:
        mock.stop()
        fail(f"--port {port}: cannot listen on 127.0.0.1: {exc}", code=1)
    print(f"mock IRC5 on ftp://127.0.0.1:{mock.port} user {user!r}, system folder /hd0a/{system}/HOME,"
          f" protocol folder HOME:/{cfg.folder}, speedup {speedup:g}. Ctrl-C to stop.", flush=True)
    def _terminate(*_):
        raise KeyboardInterrupt  # SIGTERM too ends with the temporary root removed

    import signal

    signal.signal(signal.SIGTERM, _terminate)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        mock.stop()
