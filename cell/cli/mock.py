"""``cell mock-irc5``: the mock IRC5 (cell.sim.mock_irc5, or cell.sim.mock_irc5_egm with
``--egm-pc-port``) in the foreground until Ctrl-C."""

from __future__ import annotations

import math
import signal
import sys
import time
from pathlib import Path

import typer

from cell.base.config import ConfigError
from cell.cli.common import fail
from cell.link.link_config import load_link_config
from cell.sim.mock_irc5 import (
    CONTROLLER_KINDS,
    DEFAULT_PASSWORD,
    DEFAULT_SYSTEM,
    DEFAULT_USER,
    Q_TEST5_DEG,
    SYSTEM_NAME,
    MockIRC5,
)


def mock_irc5_cmd(
    port: int = typer.Option(2121, help="FTP port on 127.0.0.1 (0: any free port, printed)."),
    speedup: float = typer.Option(1.0, help="A move takes 1/K of the time its speed and the joint speed limits imply."),
    system: str = typer.Option(DEFAULT_SYSTEM, help="System name: the FTP root serves /hd0a/SYSTEM/HOME."),
    user: str = typer.Option(DEFAULT_USER, help="The only FTP account accepted."),
    password: str = typer.Option(DEFAULT_PASSWORD, help="Its password (a mock's; never a real controller's)."),
    q0: str = typer.Option(
        ",".join(f"{v:g}" for v in Q_TEST5_DEG),
        help="Initial joint angles, 6 comma-separated deg (default: Test 5 of Table 6).",
    ),
    config: Path | None = typer.Option(None, help="The link file (default config/irc5.yaml): folder, polling, limits."),
    controller: str = typer.Option(
        "rapid",
        help="rapid: run rapid/IbvsServer.mod itself (interpreted); twin: its Python twin (faster, same answers).",
    ),
    speed_override: float = typer.Option(
        100.0,
        help="The FlexPendant speed override, % (1-100): moves take 100/override times longer (rapid controller only).",
    ),
    egm_pc_port: int | None = typer.Option(
        None,
        help="Run rapid/IbvsEgm.mod instead: its EGM stream goes to this UDP port of 127.0.0.1, where the "
        "PC's EGM link listens (its cell file's link.port). Real time: speedup 1, rapid controller.",
    ),
    egm_comm_timeout: float | None = typer.Option(
        None,
        help="With --egm-pc-port: EGMSetupUC's \\CommTimeout, s (default 0.5, rapid/IbvsEgm.mod's "
        "COMM_TIMEOUT_S): the arm stops after this long without the PC.",
    ),
) -> None:
    """Run a mock IRC5 (FTP on 127.0.0.1 + the RAPID module, interpreted) until Ctrl-C."""

    q0_deg = _check_options(q0, port, speedup, system, controller, speed_override)
    egm_comm_timeout = _check_egm_options(egm_pc_port, egm_comm_timeout, speedup, controller)
    try:
        cfg = load_link_config(config)
    except ConfigError as exc:
        fail(str(exc))
    kw = dict(
        port=port,
        system=system,
        user=user,
        password=password,
        q0_deg=q0_deg,
        speedup=speedup,
        cfg=cfg,
        controller=controller,
        speed_override_pct=speed_override,
        ftp="process",  # as a separate machine's: cell/sim/mock_ftp.py
    )
    try:
        mock = MockIRC5(**kw) if egm_pc_port is None else _egm_mock(kw, egm_pc_port, egm_comm_timeout)
    except ValueError as exc:
        fail(f"--q0: {exc}")
    _start(mock, port)
    _take_signals()  # before the banner: a Ctrl-C that follows it is the serving loop's to take
    egm = None if egm_pc_port is None else f"udp://127.0.0.1:{egm_pc_port}"
    _serve(mock, lambda: _banner(mock, user, password, system, cfg.folder, speedup, controller, egm))


def _check_egm_options(pc_port: int | None, comm_timeout: float | None, speedup: float, controller: str) -> float:
    """The EGM options checked (exit 2 naming the bad one); the comm timeout, s."""
    if pc_port is None:
        if comm_timeout is not None:
            fail("--egm-comm-timeout: only with --egm-pc-port (the FTP module has no EGM session)")
        return 0.0
    comm_timeout = 0.5 if comm_timeout is None else comm_timeout  # rapid/IbvsEgm.mod's COMM_TIMEOUT_S
    if not 1 <= pc_port <= 65535:
        fail(f"--egm-pc-port: {pc_port} not in 1..65535")
    if not (math.isfinite(comm_timeout) and 0 < comm_timeout <= 60):
        fail(f"--egm-comm-timeout: {comm_timeout:g} must be in (0, 60] s")
    if speedup != 1.0:
        fail(f"--speedup: {speedup:g} with --egm-pc-port: EGM runs in real time (4 ms cycles), speedup 1 only")
    if controller != "rapid":
        fail(f"--controller: {controller!r} with --egm-pc-port: the EGM mock runs rapid/IbvsEgm.mod (rapid only)")
    return comm_timeout


def _egm_mock(kw: dict, pc_port: int, comm_timeout_s: float):
    from cell.sim.mock_egm import EgmSetup
    from cell.sim.mock_irc5_egm import MockEgmIRC5

    # The 4 ms loop in a process of its own, as on a separate machine (cell/sim/mock_egm.py).
    return MockEgmIRC5(egm=EgmSetup(pc_port=pc_port, comm_timeout_s=comm_timeout_s, process=True), **kw)


def _check_options(q0: str, port: int, speedup: float, system: str, controller: str, speed_override: float) -> list:
    """The options checked (exit 2 naming the bad one); the initial joint angles from ``--q0``, deg."""
    try:
        q0_deg = [float(v) for v in q0.split(",")]
    except ValueError:
        fail(f"--q0: {q0!r} is not 6 comma-separated angles in deg")
    if not 0 <= port <= 65535:
        fail(f"--port: {port} not in 0..65535")
    if not (math.isfinite(speedup) and speedup > 0):
        fail(f"--speedup: {speedup} must be a number > 0")
    if not SYSTEM_NAME.match(system):
        fail(f"--system: {system!r} must be 1-32 letters, digits or '_' (a folder name under the FTP root)")
    if controller not in CONTROLLER_KINDS:
        fail(f"--controller: {controller!r} is not one of {', '.join(CONTROLLER_KINDS)}")
    if not 1 <= speed_override <= 100:
        fail(f"--speed-override: {speed_override:g} not in 1..100 %")
    return q0_deg


def _banner(mock, user, password, system, folder, speedup, controller, egm: str | None) -> None:
    """Where the mock listens, its account and folders: what a client needs to connect."""
    source = "the mock's default" if password == DEFAULT_PASSWORD else "given with --password"
    module = "IbvsServer.mod" if egm is None else f"IbvsEgm.mod, its EGM stream to {egm}"
    print(
        f"mock IRC5 on ftp://127.0.0.1:{mock.port} user {user!r} password {password!r} ({source}; a client "
        f"reads them from IRC5_FTP_USER and IRC5_FTP_PASSWORD), system folder /hd0a/{system}/HOME, protocol "
        f"folder HOME:/{folder}, speedup {speedup:g}, controller {controller} ({module}). Ctrl-C to stop.",
        flush=True,
    )


def _start(mock, port: int) -> None:
    """Its controller and FTP server up, or exit 1 saying why (the port, the module, the server)."""
    from cell.sim.rapid import LoadError, RapidSyntaxError

    try:
        mock.start()
    except OSError as exc:
        mock.stop()
        fail(f"--port {port}: cannot listen on 127.0.0.1: {exc}", code=1)
    except (RapidSyntaxError, LoadError) as exc:
        mock.stop()
        fail(f"the RAPID module does not load: {exc}", code=1)
    except RuntimeError as exc:  # its FTP server process
        mock.stop()
        fail(str(exc), code=1)


def _take_signals() -> None:
    def _terminate(*_):
        raise KeyboardInterrupt  # SIGTERM too ends with the temporary root removed

    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # not cell.cli's start-up handler


def _serve(mock, banner) -> None:
    """``banner()``, then until Ctrl-C or SIGTERM: the program's stop told as the FlexPendant would; then
    goodbye, with the mock's temporary root removed. The banner is printed inside the guarded part: a
    Ctrl-C sent the moment it is read still ends in the goodbye."""

    told = False
    try:
        banner()
        while True:
            time.sleep(0.5)
            if mock.controller.stopped and not told:  # as the FlexPendant would show it
                print(f"the RAPID program stopped: {mock.controller.stopped}", file=sys.stderr, flush=True)
                told = True
    except KeyboardInterrupt:
        print("mock IRC5: stopping (Ctrl-C)", flush=True)
    finally:
        mock.stop()
    print("mock IRC5: stopped, its FTP server closed and its temporary files removed. Goodbye.", flush=True)
