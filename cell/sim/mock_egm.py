"""The simulated controller's EGM side: UDP on 127.0.0.1 at the sample period, the arm
following the PC's pose references through cell.sim.egm_arm's model.

``MockEgm`` is what the EGM instructions of the RAPID interpreter
(cell/sim/rapid/builtins_egm.py) drive: ``begin`` (EGMRunPose) starts a session of
cell/sim/egm_udp.py's loop, ``request_stop`` (EGMStop) ends it with the arm held, ``running``
says whether it still runs (and brings the Arm, what CRobT and CJointT read, up to date),
``ended`` how it ended ("done", "stopped", "lost"). ``true_b_T_f(at=t)`` is the true flange
pose at a past time t (joints interpolated between periods; before the first period the
first pose, after the last the arm's current one): the simulated camera renders a frame from
the pose at its exposure time. ``stats`` counts the cycles, the references, the periods.

Where the loop runs (``EgmSetup.process``):

- False: a thread of this process. The interpreter's switch interval is lowered
  (``SWITCH_INTERVAL_S``) while a mock runs, so that a thread holding the GIL is asked to
  release it after that long, not CPython's default 5 ms (a whole period). That holds the
  period while the process's other threads mostly wait (tests, a run whose camera and
  detection release the GIL in OpenCV); a thread of pure-Python work beside it makes the
  periods late (``python -m cell.sim.mock_egm --load 1``).
- True: a process of its own (``python -m cell.sim.egm_udp``; about a second to start), the
  pose record in shared memory: its period is then the machine's, not the GIL's.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time

import numpy as np

from cell.core.geometry import pose_to_mm_quat
from cell.sim.egm_arm import Convergence, EgmParams, flange_robot
from cell.sim.egm_udp import EgmSetup, EgmStats, Ring, SessionLoop

SWITCH_INTERVAL_S = 0.0005  # sys.setswitchinterval while a mock's thread loop exists
START_S = 20.0  # the longest a loop process may take to start

__all__ = ["EgmSetup", "EgmStats", "MockEgm", "measure"]


class MockEgm:
    """EGM sessions over the Arm of a mock controller (cell.sim.arm.Arm); the module docstring."""

    def __init__(self, arm, setup: EgmSetup, clock=None):
        # The Arm's clock (time.monotonic: CLOCK_MONOTONIC, perf_counter's clock too on Linux), so
        # that one ``at`` serves the FTP mock's Arm.b_T_f_at and this record alike.
        self.arm, self.setup = arm, setup
        self.robot = flange_robot(arm.robot)
        self.ended: str | None = None
        self._stats = EgmStats()  # a process's sessions, summed
        self._thread: threading.Thread | None = None
        self._halt = threading.Event()
        self._old_switch: float | None = None
        self._proc = self._shm = self._loop = None
        self._pending = False  # a process's session whose end is not yet collected
        if setup.process:
            self._start_process()
        else:
            self.ring = Ring()
            self._loop = SessionLoop(self.robot, setup, self.ring, clock if clock is not None else arm.clock)
            self.port = self._loop.port
            self._old_switch = sys.getswitchinterval()
            sys.setswitchinterval(min(self._old_switch, SWITCH_INTERVAL_S))

    def _start_process(self) -> None:
        """``python -m cell.sim.egm_udp``: a fresh interpreter (no fork of this process's threads,
        no re-import of its main script as multiprocessing's spawn does), in a session of its
        own as the FTP server's process (a Ctrl-C at the terminal is the PC's to handle)."""
        import socket
        import subprocess
        from multiprocessing import shared_memory
        from multiprocessing.connection import Connection

        self._shm = shared_memory.SharedMemory(create=True, size=Ring.nbytes())
        self.ring = Ring(self._shm.buf)
        mine, theirs = socket.socketpair()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "cell.sim.egm_udp", str(theirs.fileno()), self._shm.name],
            pass_fds=[theirs.fileno()],
            start_new_session=True,
        )
        theirs.close()
        self._conn = Connection(mine.detach())
        self._conn.send((self.robot, self.setup))
        if not self._conn.poll(START_S):
            self.close()
            raise RuntimeError(f"the mock's EGM process did not start within {START_S:g} s")
        self.port = self._conn.recv()

    @property
    def stats(self) -> EgmStats:
        return self._loop.stats if self._loop is not None else self._stats

    # --- what the RAPID builtins call ----------------------------------------------------
    def begin(self, params: EgmParams, convergence: Convergence, cond_time_s: float, comm_timeout_s: float) -> None:
        """EGMRunPose: a session starts now (the last one must have ended)."""
        if self.running:
            raise RuntimeError("an EGM session is running already")
        self.ended = None
        self.ring.ctrl[2] = 0
        self.ring.ctrl[1] = 1
        args = (self.arm.q_rad(), params, convergence, float(cond_time_s), float(comm_timeout_s))
        if self._proc is not None:
            self._pending = True
            self._conn.send(("begin", *args))
            return
        self._thread = threading.Thread(target=self._run_thread, args=args, name="mock-egm-udp", daemon=True)
        self._thread.start()

    def _run_thread(self, *args) -> None:
        try:
            self.ended = self._loop.run(*args, halted=self._halt.is_set)
        finally:
            self.ring.ctrl[1] = 0

    def request_stop(self) -> None:
        """EGMStop id, EGM_STOP_HOLD: the session ends, the arm holds."""
        self.ring.ctrl[2] = max(self.ring.ctrl[2], 1)

    @property
    def running(self) -> bool:
        """A session still runs (it also brakes the arm to rest after its end). Each look brings
        the Arm to the loop's latest joints."""
        if self._proc is not None:
            if self._pending and self._conn.poll():
                try:
                    ended, stats = self._conn.recv()
                except (EOFError, OSError):  # the loop's process died: no more references are served
                    ended, stats = "lost", EgmStats()
                self._collect(stats)
                self.ended, self._pending = ended, False
                # The session is over (as the thread's end marks it): its last joints are the Arm's,
                # even when no look came while it ran (a short session on a loaded machine).
                self.ring.ctrl[1] = 0
            alive = self._pending
        else:
            alive = self._thread is not None and self._thread.is_alive()
        q = self.ring.latest()
        if q is not None and (alive or self.ring.ctrl[1] == 0):
            self.arm.set_q(q)
        return alive

    def _collect(self, s: EgmStats) -> None:
        t = self._stats
        for name in ("sessions", "cycles", "references", "missed", "unreachable"):
            setattr(t, name, getattr(t, name) + getattr(s, name))
        t.periods_s.extend(s.periods_s)
        t.ref_gaps_s.extend(s.ref_gaps_s)

    def wait_idle(self, timeout_s: float = 5.0) -> bool:
        end = time.monotonic() + timeout_s
        while self.running and time.monotonic() < end:
            time.sleep(0.002)
        return not self.running

    def close(self) -> None:
        """Ends a session (the arm held) and the loop; safe to call twice."""
        if self.ring is None:
            return
        self.ring.ctrl[2] = 2
        self._halt.set()
        self.wait_idle(2.0)
        if self._proc is not None:
            with contextlib.suppress(OSError):
                self._conn.send(("close",))
            try:
                self._proc.wait(2.0)
            except Exception:  # noqa: BLE001 - a loop that does not end is killed, whatever the reason
                self._proc.kill()
                self._proc.wait()
            self._conn.close()
            self.ring = None  # its views go before the memory does
            self._shm.close()
            with contextlib.suppress(FileNotFoundError):
                self._shm.unlink()
        else:
            self._loop.sock.close()
            self.ring = None
        if self._old_switch is not None:
            sys.setswitchinterval(self._old_switch)
            self._old_switch = None

    # --- what the simulated world reads ---------------------------------------------------
    def true_b_T_f(self, at: float | None = None) -> np.ndarray:
        """The flange pose in the base frame (m) at time ``at`` of the Arm's clock (None: now)."""
        ring = self.ring
        q = (
            None
            if ring is None
            else ring.latest()
            if at is None and ring.ctrl[1]
            else None
            if at is None
            else ring.q_at(at)
        )
        return self.robot.fk(self.arm.q_rad() if q is None else q)


def measure(seconds: float = 2.0, load_threads: int = 0, process: bool = False) -> EgmStats:
    """A session of ``seconds`` against abb_robot_client's EGM client as the PC (in this
    process, as the cell runs it), with ``load_threads`` threads of pure-Python work beside it:
    what the period and the answers look like on this machine."""
    from abb_robot_client.egm import EGM

    from cell.core.robot import robot_from_file
    from cell.sim.arm import Arm

    pc = EGM(port=0)
    arm = Arm(robot_from_file(), (0.0, 40.7, -64.5, 0.0, 108.5, -25.2))  # the paper's Test 5 start
    mock = MockEgm(arm, EgmSetup(pc_port=pc.socket.getsockname()[1], process=process))
    start = pose_to_mm_quat(arm.b_T_f())
    done = threading.Event()

    def answer():
        n = 0
        while not done.is_set():
            ok, _ = pc.receive_from_robot(0.05)
            if ok:
                n += 1
                pc.send_to_robot_cart(start[0] - [min(0.05 * n, 20.0), 0.0, 0.0], start[1])

    def burn():
        while not done.is_set():
            sum(i * i for i in range(5000))

    threads = [threading.Thread(target=answer, daemon=True)] + [
        threading.Thread(target=burn, daemon=True) for _ in range(load_threads)
    ]
    for t in threads:
        t.start()
    try:
        mock.begin(EgmParams(), Convergence(), 3600.0, 1.0)
        time.sleep(seconds)
        mock.request_stop()
        mock.wait_idle(2.0)
    finally:
        done.set()
        mock.close()
        pc.close()
    return mock.stats


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="The mock EGM's period and answers on this machine.")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--load", type=int, default=0, help="threads of pure-Python work beside the loop")
    ap.add_argument("--process", action="store_true", help="the loop in a process of its own")
    a = ap.parse_args()
    s = measure(a.seconds, a.load, a.process)
    per = np.asarray(s.periods_s or [float("nan")]) * 1000.0
    print(
        f"{'process' if a.process else 'thread'}, load threads {a.load}: {s.cycles} cycles, "
        f"{s.references} references, {s.missed} missed "
        f"({100.0 * (1 - s.missed / max(1, s.cycles)):.1f} % answered); period ms p50 {np.median(per):.2f} "
        f"p99 {s.p99_ms():.2f} max {per.max():.2f}; reference gap p99 {s.p99_ms('ref_gaps_s'):.2f} ms"
    )
