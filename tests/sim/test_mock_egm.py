"""The simulated EGM controller: cell/sim/mock_egm.py's UDP loop with abb_robot_client's own
EGM class as the PC (its encoder and decoder of ABB's egm.proto), and the whole mock IRC5 for
EGM (cell/sim/mock_irc5_egm.py: rapid/IbvsEgm.mod interpreted, sessions started and stopped
over real FTP). Each session lasts about half a second."""

from __future__ import annotations

import ftplib
import io
import threading
import time

import numpy as np
import pytest
from abb_robot_client.egm import EGM

from cell.core.geometry import pose_to_mm_quat
from cell.core.robot import robot_from_file
from cell.link import protocol as P
from cell.link.egm_protocol import EGM_FILE, EGM_TMP, SAMPLE_MS, StartStream, encode_start
from cell.sim.arm import Arm
from cell.sim.egm_arm import Convergence, EgmParams
from cell.sim.mock_egm import EgmSetup, MockEgm
from cell.sim.mock_irc5 import fast_config
from cell.sim.mock_irc5_egm import MockEgmIRC5
from cell.sim.twin import Q_TEST5_DEG

RUN = "0123ABCD"
STEP_MM = np.array([-8.0, 3.0, -4.0])  # the reference's offset from the start, mm


class PC:
    """abb_robot_client's EGM on an ephemeral port, answering every EgmRobot with a reference
    that ramps to ``offset_mm`` from the first pose it hears of (or, silent, answering nothing)."""

    def __init__(self, offset_mm=STEP_MM, silent: bool = False):
        self.egm = EGM(port=0)
        self.port = self.egm.socket.getsockname()[1]
        self.offset_mm, self.silent = np.asarray(offset_mm, dtype=float), silent
        self.states, self.start = [], None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            ok, st = self.egm.receive_from_robot(0.02)
            if not ok:
                continue
            self.states.append(st)
            if self.start is None:
                self.start = st.cartesian
            if not self.silent:
                share = min(1.0, len(self.states) / 50)
                self.egm.send_to_robot_cart(self.start[0] + share * self.offset_mm, self.start[1])

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2)
        self.egm.close()


def wait_for(cond, timeout_s: float, what: str):
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, what
        time.sleep(0.005)


WHERE = [False, pytest.param(True, marks=pytest.mark.slow, id="process")]  # the loop's process: a spawn


@pytest.mark.slow
@pytest.mark.parametrize("process", WHERE)
def test_the_message_round_trip_with_the_librarys_own_client(process):
    arm = Arm(robot_from_file(), Q_TEST5_DEG)
    p0, _ = pose_to_mm_quat(arm.b_T_f())
    with PC() as pc:
        mock = MockEgm(arm, EgmSetup(pc_port=pc.port, process=process))
        try:
            mock.begin(EgmParams(), Convergence(), 60.0, 0.5)
            time.sleep(0.5)
            mock.request_stop()
            # No look at the session until it has ended: the Arm must still come to its last joints
            # (what CRobT and CJointT read, and where the next session starts).
            time.sleep(0.3)
            assert mock.wait_idle(1.0) and mock.ended == "stopped"
        finally:
            mock.close()
    st = pc.states[-1]
    assert st.rapid_running and st.motors_on
    assert np.allclose(st.joint_angles, np.degrees(arm.q_rad()), atol=1e-9)
    p, q = pose_to_mm_quat(arm.b_T_f())
    assert np.allclose(st.cartesian[0], p, atol=1e-6) and np.allclose(np.abs(st.cartesian[1]), np.abs(q), atol=1e-9)
    assert np.allclose(p - p0, STEP_MM, atol=0.05)  # the arm followed the reference
    seq = [s.robot_message.header.seqno for s in pc.states]
    assert seq == list(range(1, len(seq) + 1))  # none lost on 127.0.0.1
    s = mock.stats
    assert s.cycles == len(seq) and s.references >= 0.5 * s.cycles  # a loaded machine answers late
    assert 0.5 / (SAMPLE_MS / 1000) * 0.6 < s.cycles <= 0.5 / (SAMPLE_MS / 1000) + 5
    assert np.median(s.periods_s) == pytest.approx(SAMPLE_MS / 1000, abs=0.002)


def test_a_silent_pc_ends_the_session_on_the_comm_timeout_and_the_arm_holds():
    arm = Arm(robot_from_file(), Q_TEST5_DEG)
    with PC(silent=True) as pc:
        mock = MockEgm(arm, EgmSetup(pc_port=pc.port))
        try:
            t0 = time.monotonic()
            mock.begin(EgmParams(), Convergence(), 60.0, 0.15)
            assert mock.wait_idle(1.0)
            took = time.monotonic() - t0
        finally:
            mock.close()
    assert mock.ended == "lost" and mock.stats.references == 0
    assert 0.15 <= took < 0.15 + 0.2
    assert np.allclose(arm.q_rad(), np.radians(Q_TEST5_DEG))  # nothing to follow: it never moved


def test_the_true_pose_at_a_past_time_is_interpolated_from_the_periods():
    arm = Arm(robot_from_file(), Q_TEST5_DEG)
    with PC() as pc:
        mock = MockEgm(arm, EgmSetup(pc_port=pc.port))
        try:
            before = time.monotonic()
            mock.begin(EgmParams(), Convergence(), 60.0, 0.5)
            time.sleep(0.3)
            mock.request_stop()
            mock.wait_idle(1.0)
            n = int(mock.ring.ctrl[0])
            t, q = mock.ring.t[:n], mock.ring.q[:n]
            mid = (t[20] + t[21]) / 2
            assert np.allclose(mock.true_b_T_f(at=mid), arm.robot.fk((q[20] + q[21]) / 2))
            assert np.allclose(mock.true_b_T_f(at=t[30]), arm.robot.fk(q[30]))
            assert np.allclose(mock.true_b_T_f(at=before), arm.robot.fk(q[0]))
            assert np.allclose(mock.true_b_T_f(), arm.b_T_f())
            assert not np.allclose(mock.true_b_T_f(at=t[5]), mock.true_b_T_f())  # it moved meanwhile
        finally:
            mock.close()


# --- the whole mock: rapid/IbvsEgm.mod over FTP ---------------------------------------------
class Files:
    """The PC's side of the file protocol over real FTP (as cell/link commits: tmp, rename)."""

    def __init__(self, mock):
        self.ftp = ftplib.FTP()
        self.ftp.connect("127.0.0.1", mock.port, timeout=5)
        self.ftp.login(mock.user, mock.password)
        self.ftp.cwd(f"/hd0a/{mock.system}/HOME/{mock.cfg.folder}")

    def put(self, name, tmp, text):
        self.ftp.storbinary(f"STOR {tmp}", io.BytesIO(text.encode()))
        self.ftp.rename(tmp, name)

    def state(self):
        buf = io.BytesIO()
        try:
            self.ftp.retrbinary(f"RETR {P.STATE_FILE}", buf.write)
        except ftplib.error_perm:  # between the module's remove and rename
            return None
        lines = buf.getvalue().decode().split("\n")
        return (int(lines[1]), lines[2], int(lines[3]), lines[4]) if lines[-2:] == ["END", ""] else None

    def wait_state(self, cond, timeout_s, what):
        seen = [None]

        def ok():
            seen[0] = self.state() or seen[0]
            return seen[0] is not None and cond(seen[0])

        wait_for(ok, timeout_s, f"{what}; last state {seen[0]}")
        return seen[0]


@pytest.fixture
def egm_cell():
    made = []

    def make(pc, **setup):
        mock = MockEgmIRC5(egm=EgmSetup(pc_port=pc.port, **setup), cfg=fast_config()).start()
        made.append(mock)
        return mock, Files(mock)

    yield make
    for m in made:
        m.stop()


def held(mock, for_s=0.2) -> bool:
    a = mock.true_b_T_f()
    time.sleep(for_s)
    return np.array_equal(a, mock.true_b_T_f())


@pytest.mark.slow
@pytest.mark.parametrize("process", WHERE)
def test_a_session_started_by_egm_txt_follows_the_pc_and_a_stop_ends_it(egm_cell, process):
    with PC() as pc:
        mock, files = egm_cell(pc, process=process)
        p0, _ = pose_to_mm_quat(mock.true_b_T_f())
        files.put(EGM_FILE, EGM_TMP, encode_start(StartStream(RUN, 1, 10.0)))
        files.wait_state(lambda s: s[:3] == (1, RUN, P.Status.STREAMING), 1.0, "no STREAMING answer")
        wait_for(
            lambda: np.allclose(pose_to_mm_quat(mock.true_b_T_f())[0] - p0, STEP_MM, atol=0.1),
            1.5,
            "the arm did not reach the reference",
        )
        periods = int(mock.egm.ring.ctrl[0])  # recorded so far (the loop counts them live)
        files.put(P.STOP_FILE, "stop.tmp", P.encode_stop(P.StopRequest(RUN, 2)))
        st = files.wait_state(lambda s: s[0] == 2, 1.0, "the stop was not answered")
    assert st[2] == P.Status.STOPPED and mock.session_end == "stopped"
    # The trap looks every STOP_TRAP_S (0.1 s, ITimer's least): the session ended within that
    # and the FTP round trip, and the arm has stood still since.
    assert int(mock.egm.ring.ctrl[0]) - periods <= 0.3 / (SAMPLE_MS / 1000)
    assert held(mock) and not mock.streaming
    assert mock.controller.stopped is None


def test_a_silent_pc_ends_the_session_as_stream_lost_and_nothing_moves_after(egm_cell):
    with PC(silent=True) as pc:
        mock, files = egm_cell(pc, comm_timeout_s=0.2)
        q0 = mock.true_q_deg()
        t0 = time.monotonic()
        files.put(EGM_FILE, EGM_TMP, encode_start(StartStream(RUN, 1, 10.0)))
        st = files.wait_state(lambda s: s[0] == 1 and s[2] != P.Status.STREAMING, 1.5, "no end of session")
        took = time.monotonic() - t0
    assert st[2] == P.Status.STREAM_LOST and "0.200 s" in st[3] and mock.session_end == "lost"
    assert took < 0.2 + 0.5
    assert held(mock) and np.allclose(mock.true_q_deg(), q0)


def test_a_session_ends_done_after_its_longest_duration(egm_cell):
    with PC() as pc:
        mock, files = egm_cell(pc)
        files.put(EGM_FILE, EGM_TMP, encode_start(StartStream(RUN, 1, 0.3)))
        st = files.wait_state(lambda s: s[0] == 1 and s[2] != P.Status.STREAMING, 1.5, "no end of session")
        # Ended by the trap at max_s (EGMStop) or by CondTime (converged that long), whichever came first.
        assert st[2] == P.Status.DONE and mock.session_end in ("stopped", "done")
        # A resend of the same start is answered again, never run twice.
        sessions = mock.egm_stats.sessions
        files.put(EGM_FILE, EGM_TMP, encode_start(StartStream(RUN, 1, 0.3)))
        files.wait_state(lambda s: s[0] == 1 and s[2] == P.Status.DONE, 1.0, "the resend was not answered")
        time.sleep(0.05)
        assert mock.egm_stats.sessions == sessions


def test_a_bad_start_is_refused_and_nothing_streams(egm_cell):
    with PC() as pc:
        mock, files = egm_cell(pc)
        files.put(EGM_FILE, EGM_TMP, encode_start(StartStream(RUN, 1, 0.0)))
        st = files.wait_state(lambda s: s[0] == 1, 1.0, "no answer")
        assert st[2] == P.Status.BAD_VALUE and "max_s" in st[3]
        files.put(EGM_FILE, EGM_TMP, "IBVS-EGM 1\n" + RUN + "\n2\nEND\n")
        st = files.wait_state(lambda s: s[2] == P.Status.MALFORMED, 1.0, "no answer to a short file")
        assert mock.egm_stats.sessions == 0 and pc.states == []
