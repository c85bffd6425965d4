"""The ``cell`` command line: thin wrappers over the library; each command lives in its module.

Exit codes: 0 success, 1 the run ended without success (see the command's help),
2 bad input (config, file or argument: the message names file, field and value).
"""

from __future__ import annotations

import sys

import typer

from .config import ConfigError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Visual-servoing cell for an ABB IRB 1200 (Krishnan & Sankar 2022).")


def fail(message: str, code: int = 2) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def main() -> None:  # pragma: no cover - console entry point wrapper
    try:
        app()
    except ConfigError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)


# Commands are registered below, one import per module, so that the CLI stays a table of contents
# (in the README's order: the operator's run, the researcher's tools, vision, the mock).
from .servo import servo_cmd  # noqa: E402
app.command("servo")(servo_cmd)
from .replay import replay_cmd  # noqa: E402
app.command("replay")(replay_cmd)
from .report import report_cmd  # noqa: E402
app.command("report")(report_cmd)
from .study_cli import simulate_cmd, table4_cmd  # noqa: E402
app.command("simulate")(simulate_cmd)
app.command("table4")(table4_cmd)
from .calibrate import calibrate_pdsmc_cmd  # noqa: E402
app.command("calibrate-pdsmc")(calibrate_pdsmc_cmd)
from vision.cli_detect import detect_cmd  # noqa: E402
app.command("detect")(detect_cmd)
from .mock_irc5 import mock_irc5_cmd  # noqa: E402
app.command("mock-irc5")(mock_irc5_cmd)

if __name__ == "__main__":
    main()
