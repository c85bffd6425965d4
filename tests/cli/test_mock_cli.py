"""`cell mock-irc5` as an operator meets it: its first line names the account a client logs in with
(user, password and where that password came from), and Ctrl-C ends it with a goodbye and exit 0."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest

from helpers.cli import CELL


def _mock(*options: str) -> subprocess.Popen:
    """`cell mock-irc5 --port 0 OPTIONS` in a process of its own, its banner line readable at once."""
    return subprocess.Popen(
        [*CELL, "mock-irc5", "--port", "0", *options],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


@pytest.mark.slow
def test_the_mock_names_its_account_and_says_goodbye_on_ctrl_c():
    proc = _mock("--controller", "twin")
    try:
        banner = proc.stdout.readline()
        proc.send_signal(signal.SIGINT)
        rest, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert "user 'ibvs' password 'mock-only' (the mock's default;" in banner, banner + err
    assert "IRC5_FTP_PASSWORD" in banner
    assert proc.returncode == 0 and "Goodbye." in rest and "Traceback" not in err, err


@pytest.mark.slow
def test_the_egm_mock_streams_to_a_pc_link_and_stops_when_told():
    """`cell mock-irc5 --egm-pc-port P` as a robot programmer would bench their PC against it: the
    PC's EgmLink (FTP session, UDP on P) moves the arm 10 mm and stops it; Ctrl-C, goodbye."""
    from dataclasses import replace

    import numpy as np

    from cell.link.egm import EgmLink, EgmSettings
    from cell.link.egm_stream import Responder
    from cell.link.link_config import load_link_config

    cfg = load_link_config()
    responder = Responder(0, cfg.limits)  # the PC's UDP port first: the controller is told it
    proc = _mock("--egm-pc-port", str(responder.port), "--egm-comm-timeout", "0.5")
    try:
        banner = proc.stdout.readline()
        assert f"IbvsEgm.mod, its EGM stream to udp://127.0.0.1:{responder.port}" in banner, banner
        ftp_port = int(banner.split("ftp://127.0.0.1:", 1)[1].split()[0])
        conn = replace(cfg.connection, host="127.0.0.1", port=ftp_port, user="ibvs", password="mock-only", system=None)
        with EgmLink(replace(cfg, connection=conn), EgmSettings(port=responder.port), responder=responder) as link:
            link.begin()
            start = link.read_state().b_T_f
            goal = start.copy()
            goal[:3, 3] += [0.010, 0.0, 0.0]  # 10 mm along the base's x, over 0.1 s
            link.move(goal, relative_to=start, over_s=0.1)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline and np.linalg.norm(link.read_state().b_T_f[:3, 3] - goal[:3, 3]) > 1e-4:
                time.sleep(0.02)
            moved_mm = (link.read_state().b_T_f[:3, 3] - start[:3, 3]) * 1000.0
            link.stop()
        proc.send_signal(signal.SIGINT)
        rest, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        responder.close()
    assert np.allclose(moved_mm, [10.0, 0.0, 0.0], atol=0.1), moved_mm
    assert proc.returncode == 0 and "Goodbye." in rest and "Traceback" not in err, err


@pytest.mark.parametrize(
    "args, says",
    [
        (["--egm-pc-port", "0"], "--egm-pc-port: 0 not in 1..65535"),
        (["--egm-pc-port", "6510", "--speedup", "4"], "EGM runs in real time"),
        (["--egm-pc-port", "6510", "--controller", "twin"], "the EGM mock runs rapid/IbvsEgm.mod"),
        (["--egm-pc-port", "6510", "--egm-comm-timeout", "0"], "--egm-comm-timeout: 0 must be in (0, 60] s"),
        (["--egm-comm-timeout", "0.5"], "--egm-comm-timeout: only with --egm-pc-port"),
    ],
)
def test_bad_egm_options_exit_2_before_anything_listens(args, says):
    from typer.testing import CliRunner

    from cell.cli.app import app

    r = CliRunner().invoke(app, ["mock-irc5", "--port", "0", *args])
    assert r.exit_code == 2 and says in r.output, r.output
