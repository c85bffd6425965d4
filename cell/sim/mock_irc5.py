"""The mock IRC5: an FTP server like the controller's, running our RAPID module.

- ``controller="rapid"`` (the default) runs rapid/IbvsServer.mod itself, by the RAPID
  interpreter (cell/sim/mock_rapid.py, cell/sim/rapid/); ``"twin"`` its Python twin
  (cell/sim/twin.py), the fast path, held to the same answers by
  tests/sim/test_rapid_twin.py and tests/sim/test_twin.py.
  A move takes the time its speed times the speed override, its acceleration and the joint
  speed limits imply, divided by ``speedup``.
- ``MockIRC5`` serves ``/hd0a/<SYSTEM>/HOME`` with pyftpdlib on 127.0.0.1 (one
  account, every path kept inside its root), in a thread or as a process of its own
  (cell/sim/mock_ftp_process.py), and runs the controller in a thread.
  ``Faults`` injects what a real cell does to a link.
- ``SimLink`` runs the same Controller in-process with no FTP and instant motion.
- ``mock_cell(...)`` starts a mock on an ephemeral port and yields (mock, IRC5Link).
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cell.core.robot import Robot, robot_from_file
from cell.link import protocol as P
from cell.link.base import LinkError, RobotState, command_for, preflight, require_done
from cell.link.link_config import LinkConfig, Polling, Timeouts, load_link_config
from cell.sim.arm import STARTUP_S
from cell.sim.mock_ftp import Counters, make_server, session_faults
from cell.sim.mock_ftp_process import start_server_process, stop_server_process
from cell.sim.mock_rapid import RapidController
from cell.sim.twin import (
    Q_TEST5_DEG,
    Arm,
    Controller,
    Faults,
)

CONTROLLER_KINDS = ("rapid", "twin")
FTP_MODES = ("thread", "process")  # where the FTP server runs (cell/sim/mock_ftp.py)

if TYPE_CHECKING:
    from cell.link.irc5 import IRC5Link

DEFAULT_SYSTEM = "IRB1200_SIM"
DEFAULT_USER = "ibvs"
DEFAULT_PASSWORD = "mock-only"


class MockIRC5:
    """A mock IRC5 on 127.0.0.1: FTP server + controller thread. Use ``start()`` / ``stop()``."""

    def __init__(
        self,
        *,
        port: int = 0,
        home_dir: str | Path | None = None,
        system: str = DEFAULT_SYSTEM,
        user: str = DEFAULT_USER,
        password: str = DEFAULT_PASSWORD,
        q0_deg=Q_TEST5_DEG,
        speedup: float = 1.0,
        faults: Faults = Faults(),
        cfg: LinkConfig | None = None,
        robot: Robot | None = None,
        controller: str = "rapid",
        speed_override_pct: float = 100.0,
        ftp: str = "thread",
        movel_startup_s: float = STARTUP_S,
    ):
        if not (math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup {speedup} must be a number > 0")
        if not SYSTEM_NAME.match(system):  # it becomes a folder under the FTP root: no '/', no '..'
            raise ValueError(f"system {system!r}: 1-32 letters, digits or '_'")
        if controller not in CONTROLLER_KINDS:
            raise ValueError(f"controller {controller!r}: one of {sorted(CONTROLLER_KINDS)}")
        if ftp not in FTP_MODES:
            raise ValueError(f"ftp {ftp!r}: one of {list(FTP_MODES)}")
        if ftp == "process" and session_faults(faults):
            raise ValueError(f"faults {session_faults(faults)} act on FTP sessions: they need ftp='thread'")
        self.ftp = ftp
        # "rapid": rapid/IbvsServer.mod itself, interpreted; "twin": its Python twin (the fast path).
        self.controller_kind, self.speed_override_pct = controller, float(speed_override_pct)
        self.cfg = cfg if cfg is not None else load_link_config()
        self.system, self.user, self.password = system, user, password
        self.faults, self.speedup = faults, speedup
        # movel_startup_s: MoveL's path planning before the robot moves (s, divided by speedup).
        self.arm = Arm(robot if robot is not None else robot_from_file(), q0_deg, startup_s=movel_startup_s)
        self._own_root = home_dir is None
        self.root = _new_root() if home_dir is None else Path(home_dir)
        self.home_dir = self.root / "hd0a" / system / "HOME"
        self.port = port
        self._counts = Counters(faults)
        self.outages_done = 0
        self.controller: Controller | None = None
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._server = None
        self._proc = None

    # --- lifecycle ---------------------------------------------------------------------
    def start(self) -> MockIRC5:
        self.home_dir.mkdir(parents=True, exist_ok=True)
        if self.ftp == "process":
            self._start_server_process()
        else:
            self._server = make_server(self.root, self.user, self.password, self.port, self._counts)
            self.port = self._server.address[1]
        previous = self.controller
        self.controller = self._make_controller()
        if previous is not None:  # a reboot: PERS and the record of executed seqs survive
            self.controller.pers, self.controller.executed = previous.pers, previous.executed
        self._stop.clear()
        self._threads = [
            threading.Thread(target=self.controller.run, args=(self._stop,), name="mock-irc5-rapid", daemon=True)
        ]
        if self._server is not None:
            self._threads.append(threading.Thread(target=self._serve, name="mock-irc5-ftp", daemon=True))
        for t in self._threads:
            t.start()
        if hasattr(self.controller, "wait_started"):  # the interpreted module starts in its thread
            self.controller.wait_started()
        return self

    def _start_server_process(self) -> None:
        self._proc, self._proc_errors, self.port = start_server_process(self.root, self.port, self.user, self.password)

    def _stop_server_process(self) -> None:
        proc, self._proc = self._proc, None
        if proc is not None:
            stop_server_process(proc, self._proc_errors)

    def _make_controller(self):
        kind = Controller if self.controller_kind == "twin" else RapidController
        return kind(
            self.home_dir,
            self.cfg,
            self.arm,
            speedup=self.speedup,
            faults=self.faults,
            speed_override_pct=self.speed_override_pct,
        )

    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                self._server.ioloop.loop(timeout=0.01, blocking=False)
                outages = self.faults.outages
                if self.outages_done < len(outages) and self.controller.answered >= outages[self.outages_done][0]:
                    self._outage(outages[self.outages_done][1])
        finally:
            self._server.close_all()

    def _outage(self, down_s: float) -> None:
        """Faults.outages: every session cut, nothing listening for ``down_s``, then the same port again."""
        from pyftpdlib.ioloop import IOLoop
        from pyftpdlib.servers import FTPServer

        handler = self._server.handler
        self._server.close_all()
        self.outages_done += 1
        self._stop.wait(down_s)
        while not self._stop.is_set():
            try:
                self._server = FTPServer(("127.0.0.1", self.port), handler, ioloop=IOLoop())
                return
            except OSError:  # the port taken meanwhile (another program's socket): try again, as a
                self._stop.wait(0.05)  # controller coming back would; the outage lasts that much longer

    def _halt(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5)
        self._threads, self._server = [], None
        self._stop_server_process()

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

    def __enter__(self) -> MockIRC5:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- what tests and the simulated camera read -------------------------------------
    def _counted(self, name: str) -> int:
        if self.ftp == "process":
            raise RuntimeError(f"{name}: counted by the FTP server's own process (ftp='process')")
        return getattr(self._counts, name)

    @property
    def drops(self) -> int:
        """FTP sessions the faults cut."""
        return self._counted("drops")

    @property
    def cmd_uploads(self) -> int:
        """Uploads of cmd.txt or its temporary name: a test's count of sends."""
        return self._counted("cmd_uploads")

    def true_b_T_f(self, at: float | None = None) -> np.ndarray:
        """The simulated robot's flange pose in the base frame (m), read in-process: now, or at
        the past time ``at`` of time.monotonic (a frame's exposure time)."""
        return self.arm.b_T_f_at(at)

    def true_q_deg(self) -> np.ndarray:
        return np.degrees(self.arm.q_rad())

    def executed(self) -> list[int]:
        """Sequence numbers that moved the robot, in order."""
        return list(self.controller.executed) if self.controller else []

    def set_speed_override(self, pct: float) -> None:
        """The FlexPendant's speed override, %: moves from now on run at pct of their speed."""
        self.speed_override_pct = pct
        if self.controller is not None:
            self.controller.speed_override_pct = pct

    def restart_controller(self) -> None:
        """Program restart (PP to main): VARs reset, PERS kept, the robot stays where it is."""
        self.controller.restart_requested = True

    def link_config(self, **overrides) -> LinkConfig:
        """This mock's connection settings in a LinkConfig for IRC5Link."""
        fields = {
            "host": "127.0.0.1",
            "port": self.port,
            "user": self.user,
            "password": self.password,
            "system": None,
            **overrides,
        }
        conn = replace(self.cfg.connection, **fields)
        return replace(self.cfg, connection=conn)


SYSTEM_NAME = re.compile(r"^[A-Za-z0-9_]{1,32}$")


def _roots_dir() -> Path:
    return Path(tempfile.gettempdir()) / f"mock_irc5-{os.getuid()}"


def mock_roots() -> list[Path]:
    """The temporary roots of mocks started on this machine (``<pid>-<random>`` each)."""
    where = _roots_dir()
    return sorted(where.iterdir()) if where.is_dir() else []


def _new_root() -> Path:
    """A fresh temporary FTP root in one known place, named after this process. A killed
    process cannot remove its own, so each new mock first removes those of dead processes."""
    where = _roots_dir()
    where.mkdir(mode=0o700, exist_ok=True)
    for old in mock_roots():
        pid = old.name.split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(old, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f"{os.getpid()}-", dir=where))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process
    return True


def fast_config(
    cfg: LinkConfig | None = None,
    *,
    pc_poll_s: float = 0.001,
    controller_poll_s: float = 0.002,
    heartbeat_s: float = 0.05,
    ack_timeout_s: float = 1.0,
    resends: int = 2,
    stale_after_s: float = 0.3,
    incomplete_timeout_s: float = 0.3,
    reconnect_window_s: float = 1.0,
    hold_s: float = 1.0,
) -> LinkConfig:
    """The shipped config with short periods, for tests and hardware-free runs."""
    cfg = cfg if cfg is not None else load_link_config()
    return replace(
        cfg,
        polling=Polling(pc_poll_s, controller_poll_s, heartbeat_s),
        timeouts=Timeouts(ack_timeout_s, resends, stale_after_s, incomplete_timeout_s, hold_s),
        connection=replace(cfg.connection, reconnect_window_s=reconnect_window_s),
    )


# --- SimLink: the emulation in-process, no FTP --------------------------------------------
class SimLink:
    """A RobotLink over the controller emulation directly: same checks, instant motion."""

    def __init__(self, q0_deg=Q_TEST5_DEG, cfg: LinkConfig | None = None, robot: Robot | None = None):
        self.cfg = cfg if cfg is not None else load_link_config()
        self.arm = Arm(robot if robot is not None else robot_from_file(), q0_deg)
        self._dir = tempfile.TemporaryDirectory(prefix="simlink_")
        self.controller = Controller(Path(self._dir.name), self.cfg, self.arm)
        self.run = P.new_run_id()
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
        cmd = preflight(
            command_for(self.run, self._seq + 1, b_T_f_target, self.cfg.motion.speed_mm_s),
            self.read_state(),
            self.cfg.limits,
        )
        self._seq += 1
        if on_sent is not None:
            on_sent()
        return require_done(RobotState.from_protocol(self.controller.answer_text(P.encode_command(cmd))))

    def stop(self) -> None:
        """Obeyed at once (motion is instant here); a no-op after close()."""
        if not self._closed:
            self._seq += 1
            self.controller.obey_stop(self.run, self._seq)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._dir.cleanup()

    def true_b_T_f(self, at: float | None = None) -> np.ndarray:
        return self.arm.b_T_f_at(at)

    def __enter__(self) -> SimLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@contextlib.contextmanager
def mock_cell(
    q0_deg=Q_TEST5_DEG,
    speedup: float = 1.0,
    faults: Faults = Faults(),
    cfg: LinkConfig | None = None,
    controller: str = "rapid",
    ftp: str = "thread",
    movel_startup_s: float = STARTUP_S,
    **link_overrides,
) -> Iterator[tuple[MockIRC5, IRC5Link]]:
    """``with mock_cell(q0_deg=..., speedup=...) as (mock, link):`` a mock IRC5 on an
    ephemeral port and a connected IRC5Link to it; both are closed on exit."""
    from cell.link.irc5 import IRC5Link

    mock = MockIRC5(
        q0_deg=q0_deg,
        speedup=speedup,
        faults=faults,
        cfg=cfg,
        controller=controller,
        ftp=ftp,
        movel_startup_s=movel_startup_s,
    )
    try:
        link = IRC5Link(mock.start().link_config(**link_overrides))
        try:
            yield mock, link
        finally:
            link.close()
    finally:
        mock.stop()
