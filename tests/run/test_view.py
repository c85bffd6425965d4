"""`cell servo --view` and `cell view`: the live page in a real headless browser (Debian's chromium
through Playwright's Python API), during a run of the built-in cell and after it, its endpoints and
their URL variants, the fan-out to many readers (one serialization, slow readers dropped, a cap),
the token off loopback, and a bad address refused before anything runs."""

from __future__ import annotations

import json
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
import urllib.error
import urllib.request

import pytest

from cell.base.config import CONFIG_DIR
from cell.run.runlog import read_run
from cell.run.view import LiveView, ViewError, parse_address
from helpers.cli import CELL, slow_config

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _get(url: str, timeout: float = 5.0):
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return r.status, r.headers.get("content-type"), r.read()


def _first_line(proc) -> str:
    line = proc.stdout.readline()
    assert line.startswith("view: http://"), line
    return line.split(" ", 1)[1].strip()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """One headless chromium for the module's page tests (its start costs seconds); each test opens
    pages of its own."""
    from playwright import sync_api  # the test extra; its Python API only, pointed at Debian's chromium

    if not shutil.which("chromium"):
        pytest.fail("chromium is missing: .ci/run installs it (apt-get install -y chromium)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch_persistent_context(
            tempfile.mkdtemp(dir=tmp_path_factory.mktemp("chromium")),
            executable_path=CHROMIUM,
            headless=True,
            args=CHROMIUM_FLAGS,
            viewport={"width": 1200, "height": 800},
        )
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser):
    """A page of the module's browser, closed after the test (its event stream with it)."""
    pg = browser.new_page()
    yield pg
    pg.close()


@pytest.mark.slow
def test_the_page_shows_the_run_live_and_its_stop_button_ends_it_as_ctrl_c_does(tmp_path, page):
    """Frame appears and updates, the error plot grows, /state and /frame.jpg answer, and Stop ends
    the run: exit 130, the stop document naming the view, no command after the stop."""
    out = tmp_path / "runs"
    proc = subprocess.Popen(
        [
            *CELL,
            "servo",
            "--view",
            "--view-close",
            "0",
            "--config",
            str(slow_config(tmp_path, speedup=8.0)),
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url = _first_line(proc)
        assert url.startswith("http://127.0.0.1:") and "token" not in url  # loopback: no token needed
        page.goto(url)
        page.wait_for_function("document.getElementById('frame').dataset.k >= 1", timeout=30000)
        k0 = int(page.eval_on_selector("#frame", "e => e.dataset.k"))
        n0 = int(page.eval_on_selector("#errplot", "e => e.dataset.points"))
        page.wait_for_function(f"document.getElementById('frame').dataset.k > {k0}", timeout=30000)
        page.wait_for_function(f"document.getElementById('errplot').dataset.points > {n0}", timeout=30000)
        status, ctype, body = _get(url + "state")
        state = json.loads(body)
        assert status == 200 and state["event"]["k"] >= k0 and state["threshold_px"] == 1.0
        status, ctype, jpg = _get(url + "frame.jpg")
        assert status == 200 and ctype == "image/jpeg" and jpg[:2] == b"\xff\xd8"
        page.click("#stop")
        page.wait_for_function("document.body.dataset.ended === 'interrupted'", timeout=30000)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    run = read_run(next(out.iterdir()))
    assert run.stop["reason"] == "interrupted" and run.stop["exit_code"] == 130
    assert "live view" in run.stop["message"] and "live view" in run.stop["summary"]["stopped_by"]
    assert len(run.events) < 40  # stopped long before convergence
    sent = [e for e in run.events if e["sent"]]
    assert run.stop["summary"]["commands_sent"] == len(sent)  # nothing left the PC unrecorded
    assert "cell report" in stdout  # the next step is printed


@pytest.mark.slow
@pytest.mark.parametrize("link", ["ftp", "egm"])
def test_after_the_run_the_page_stays_with_its_outcome_and_every_iteration_until_ctrl_c(tmp_path, page, link):
    """The built-in cell at its own speed, over the file link or streaming over EGM
    (config/cell-egm.yaml): the run is over in seconds; the page opened after it shows the outcome
    and the summary, its scrubber shows an early iteration's frame, and Ctrl-C closes it with the
    run's own exit code (0 for a converged run, not 130)."""
    out = tmp_path / "runs"
    config = ["--config", str(CONFIG_DIR / "cell-egm.yaml")] if link == "egm" else []
    proc = subprocess.Popen(
        [*CELL, "servo", "--view", *config, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url = _first_line(proc)
        lines = []
        while not any(line.startswith("view: the run has ended") for line in lines):
            lines.append(proc.stdout.readline())
            assert lines[-1], "".join(lines)
        assert "until Ctrl-C" in lines[-1]
        page.goto(url + "/")  # the printed URL with a slash more, as a hand types it
        # The page shows the run's own outcome, whatever it was: a real-time EGM run on a loaded machine
        # may miss cycles and end otherwise; the stop document says how it ended.
        stop = read_run(next(out.iterdir())).stop
        page.wait_for_function("document.body.dataset.ended", timeout=30000)
        assert page.evaluate("document.body.dataset.ended") == stop["reason"]
        assert f"Run ended: {stop['reason']} (exit {stop['exit_code']})" in page.inner_text("#outcome")
        summary = page.inner_text("#summary")
        assert "iterations to converge" in summary and "null" not in summary and "undefined" not in summary
        assert "s from the first command to the end" in summary  # the robot time, as the terminal says
        assert ("EGM stream" in summary and " cycles answered, " in summary) == (link == "egm"), summary
        n = int(page.eval_on_selector("#scrub", "e => e.max"))
        assert n == len(read_run(next(out.iterdir())).events) - 1
        page.wait_for_function(f"document.getElementById('frame').dataset.k == {n}", timeout=30000)
        page.eval_on_selector("#scrub", "e => { e.value = 3; e.dispatchEvent(new Event('input')); }")
        page.wait_for_function("document.getElementById('frame').dataset.k == 3", timeout=30000)
        assert page.inner_text("#scrubk") == f"iteration 3 of {n}" and page.inner_text("#k") == "3"
        assert _get(url + "state?k=3")[0] == 200
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == stop["exit_code"], stderr
    # The file link's run is not real-time: it converges. A real-time EGM run on a loaded machine may
    # end as a run disturbed by timing does, never with an error of the software.
    timing = {"converged", "not_converged", "features_lost", "command_refused", "stream_lost"}
    assert stop["reason"] in (timing if link == "egm" else {"converged"}), stop
    assert "view: closed" in stdout and "Traceback" not in stderr


@pytest.mark.slow
def test_cell_view_serves_a_recorded_run_until_ctrl_c(builtin_run):
    _, run_dir = builtin_run("test5")
    proc = subprocess.Popen(
        [*CELL, "view", str(run_dir) + "/"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        url = _first_line(proc)
        state = json.loads(_get(url + "state")[2])
        assert state["stop"]["reason"] == "converged" and state["iterations"] == len(read_run(run_dir).events)
        body = _get(url + "events")[2].decode()  # a finished run's stream ends after its outcome
        assert body.startswith("event: hello") and body.count("event: iteration") == state["iterations"]
        assert body.rstrip().split("\n\n")[-1].startswith("event: end")
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0 and "view: closed" in stdout, stderr


@pytest.mark.slow
def test_cell_view_of_a_folder_that_is_not_a_run_exits_2(tmp_path):
    p = subprocess.run([*CELL, "view", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "not a run folder" in p.stderr and "Traceback" not in p.stderr


EVENT = {
    "k": 0,
    "state": "tracking",
    "t_s": 0.0,
    "sent": True,
    "e_final_px": 3.0,
    "V": [0.0] * 6,
    "ms": {"software": 1.0},
}


def _stream(port: int, path: str = "/events", rcvbuf: int | None = None) -> socket.socket:
    s = socket.socket()
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.connect(("127.0.0.1", port))
    s.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
    return s


def _read_all(s: socket.socket, timeout: float = 5.0) -> bytes:
    s.settimeout(timeout)
    data = bytearray()  # appended in place: the flood test reads megabytes
    while chunk := s.recv(1 << 16):
        data += chunk
    return bytes(data)


@pytest.mark.parametrize("path", ["/", "//", "/index.html", "/state/", "//state", "/frame.jpg/"])
def test_the_obvious_variants_of_a_url_lead_to_its_endpoint(path):
    with LiveView() as view:
        view.publish(EVENT)
        status, ctype, _ = _get(f"http://127.0.0.1:{view.port}{path}") if "frame" not in path else (200, "", b"")
        assert status == 200 and ("json" in ctype if "state" in path else "html" in ctype or not ctype)
        if "frame" in path:  # no frame file behind this event: a 404 that says so, not "Not Found" of a route
            with pytest.raises(urllib.error.HTTPError) as err:
                _get(f"http://127.0.0.1:{view.port}{path}")
            assert err.value.read() == b"frame not readable\n"


N_FLOOD = 400


@pytest.mark.slow
def test_every_reader_gets_the_same_bytes_a_silent_one_is_dropped_and_one_over_the_cap_refused(monkeypatch, capfd):
    import cell.run.view as view_module

    monkeypatch.setattr(view_module, "MAX_READERS", 3)
    monkeypatch.setattr(view_module, "QUEUE", 8)
    with LiveView() as view:
        readers = [_stream(view.port) for _ in range(2)]
        silent = _stream(view.port, rcvbuf=4096)  # opens the stream and never reads it
        time.sleep(0.3)
        with pytest.raises(urllib.error.HTTPError) as err:  # the fourth, over the cap
            _get(f"http://127.0.0.1:{view.port}/events")
        assert err.value.code == 503 and b"already has 3 readers" in err.value.read()
        got = [bytearray(), bytearray()]  # appended in place (20 MB each: bytes would copy it all each time)
        for k in range(N_FLOOD):  # 50 kB each: the silent reader's socket fills, then its 8 chunks
            view.publish({**EVENT, "k": k, "ms": {"software": 1.0, "pad": "x" * 50000}})
            for i, s in enumerate(readers):
                s.setblocking(False)
                try:
                    while True:
                        got[i] += s.recv(1 << 20)
                except BlockingIOError:
                    pass
            time.sleep(0.001)
        view.finish({"reason": "converged", "exit_code": 0, "message": "done"})
        got = [bytes(g) + _read_all(s) for g, s in zip(got, readers)]
        assert view.dropped == 1
        silent.close()
    body = [g.split(b"\r\n\r\n", 1)[1] for g in got]  # past the headers (their date may differ)
    assert body[0] == body[1] and body[0].count(b"event: iteration") == N_FLOOD
    assert b"event: end" in body[0]
    err_text = capfd.readouterr().err
    assert "fell" in err_text and "behind: dropped" in err_text and "refused: 3 already read this view" in err_text


def test_off_loopback_every_request_needs_the_printed_token():
    with LiveView("127.0.0.2", 0) as view:  # another address (still this machine)
        assert view.token and f"token={view.token}" in view.url
        base = f"http://127.0.0.2:{view.port}/"
        for path in ("", "state", "frame.jpg", "events", f"state?token=x{view.token}"):
            with pytest.raises(urllib.error.HTTPError) as err:
                _get(base + path)
            assert err.value.code == 403, path
        req = urllib.request.Request(base + "stop", method="POST")
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(req, timeout=5)
        assert not view.stop_requested
        status, _, body = _get(base + f"state?token={view.token}")
        assert status == 200 and json.loads(body)["event"] is None
        status, _, page = _get(view.url)
        assert status == 200 and view.token.encode() in page


def test_on_loopback_a_foreign_host_and_a_foreign_pages_post_are_refused():
    """DNS rebinding (a web page whose name now points at 127.0.0.1) cannot read the run, and a form
    on another site cannot press Stop; the page's own requests go through."""
    with LiveView() as view:
        base = f"http://127.0.0.1:{view.port}/"
        for req in (
            urllib.request.Request(base + "state", headers={"Host": f"evil.example:{view.port}"}),
            urllib.request.Request(base + "stop", method="POST", headers={"Origin": "http://evil.example"}),
        ):
            with pytest.raises(urllib.error.HTTPError) as err:
                urllib.request.urlopen(req, timeout=5)
            assert err.value.code == 403, req.full_url
        assert not view.stop_requested
        assert _get(f"http://localhost:{view.port}/state")[0] == 200
        own = urllib.request.Request(base + "stop", method="POST", headers={"Origin": base.rstrip("/")})
        assert urllib.request.urlopen(own, timeout=5).status == 202 and view.stop_requested


def test_a_client_that_never_reads_holds_neither_the_publisher_nor_the_server():
    """The loop's side returns at once however many events pile up behind a stalled stream, and the
    server goes on answering others while that stream's socket is full (10 MB it never reads)."""
    import socket

    with LiveView() as view:
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.connect(("127.0.0.1", view.port))
        s.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")  # and never reads
        ev = {
            "k": 0,
            "state": "tracking",
            "t_s": 0.0,
            "sent": True,
            "e_final_px": 3.0,
            "V": [0.0] * 6,
            "ms": {"software": 1.0, "pad": "x" * 20000},
        }  # the stream sends ms: 20 kB an event
        done = threading.Event()

        def publish_all():
            for k in range(500):
                view.publish({**ev, "k": k})
            done.set()

        threading.Thread(target=publish_all, daemon=True).start()
        # A publisher that waited on the stalled reader would never finish (the 10 MB do not fit in
        # its socket): a liveness bound, not a speed figure (benchmarks/run.py view measures that).
        assert done.wait(10.0), "publish blocked behind a reader that never reads"
        time.sleep(0.3)  # the stream has drained the inbox and is stuck writing to the full socket
        status, _, body = _get(f"http://127.0.0.1:{view.port}/state", timeout=5)
        assert status == 200 and json.loads(body)["iterations"] == 500
        s.close()


@pytest.mark.parametrize(
    "text, expected",
    [
        (None, ("127.0.0.1", 0)),
        ("", ("127.0.0.1", 0)),
        (":8080", ("127.0.0.1", 8080)),
        ("0.0.0.0:80", ("0.0.0.0", 80)),
        ("[::1]:9000", ("::1", 9000)),
        ("::1", ("::1", 0)),
        ("localhost", ("localhost", 0)),
    ],
)
def test_view_addresses(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("bad", ["127.0.0.1:http", "127.0.0.1:70000", "[::1", "127.0.0.1:0:0"])
def test_a_malformed_view_address_is_refused(bad):
    with pytest.raises(ViewError, match="--view"):
        parse_address(bad)


@pytest.mark.slow
def test_a_bad_view_address_exits_2_before_anything_runs(tmp_path):
    p = subprocess.run(
        [*CELL, "servo", "--view", "127.0.0.1:70000", "--out", str(tmp_path / "runs")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "--view" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "runs").exists()
