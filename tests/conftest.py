"""Session fixtures: expensive run folders that several test files only read."""

from __future__ import annotations

import os

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    # The workers already keep the cores busy; OpenCV and OpenBLAS would each start a thread per
    # core more, which then wait on one another (and so do the `cell` processes a test starts, which
    # inherit this). Set before either library is imported by a test module.
    for _var in ("OPENCV_FOR_THREADS_NUM", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        os.environ.setdefault(_var, "1")


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (pyproject's addopts): one worker more than the cores this process may use. Many
    tests wait in real time (an EGM run at 4 ms cycles, an FTP poll, a process's start and stop, a
    browser's page): the extra worker's CPU work fills those waits."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return cores + 1


@pytest.fixture(scope="session")
def killed_run_folder(tmp_path_factory):
    """A `cell servo` process killed (SIGKILL) mid-run: a run folder without a stop document.
    Shared by test_report and test_replay, which only read it (a process start each otherwise)."""
    from helpers.cli import killed_run

    return killed_run(tmp_path_factory.mktemp("killed"))


@pytest.fixture(scope="session")
def builtin_run(tmp_path_factory):
    """``builtin_run("test5")``: (outcome, run folder) of one `cell servo` of the built-in simulated
    cell on that experiment, run in-process once per session. test_servo checks its convergence,
    test_report draws it, test_replay replays copies of it; none changes it (a report goes into its
    report/ subfolder)."""
    from cell.cli.servo import servo
    from cell.run.cellconfig import load_cell_config
    from helpers.cli import quiet

    runs = {}

    def get(scenario: str):
        if scenario not in runs:
            runs[scenario] = servo(
                load_cell_config(scenario=scenario), out_root=tmp_path_factory.mktemp(scenario), console=quiet()
            )
        return runs[scenario]

    return get
