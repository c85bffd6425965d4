"""config/placement.yaml's plate pose against a grid search around it (cell/study/placement_search.py).

config/placement_search.json records the search whole: every point of a grid around the shipped pose
with its 1 px settling times, first-step joint speed ratios and stop reasons on Tests 1-3, and its
cost. The fast test holds the record's grid to the code's (the shipped pose its middle point) and
its ranking to the feasibility and cost recomputed from each row's figures (the shipped pose is not
the grid's best: docs/simulation.md says where it ranks and why it stays); the slow one reruns the
search on the grid's five lines through the shipped pose, and the record's best point, and finds
the record's figures. A pose edited by hand, a grid changed without a new
record, or a simulator change that moves the search's figures fails one of them. After such a
change, rewrite the record (`.venv/bin/python tests/study/test_placement.py`, one simulation
process, a minute or two).
"""

from __future__ import annotations

import itertools
import json
import math
import sys

import numpy as np
import pytest

from cell.base.config import CONFIG_DIR
from cell.study.placement_search import (
    CASES,
    FIRST_STEP_LIMIT,
    GRID,
    PITCH_DEG,
    TESTS,
    plate_pose,
    score_points,
    search,
    write_record,
)
from cell.study.scenario import default_placement

RECORD = CONFIG_DIR / "placement_search.json"


def _key(point: dict) -> tuple:
    return tuple(float(point[k]) for k in GRID)


def _record() -> dict:
    return json.loads(RECORD.read_text())


def _shipped_point() -> dict:
    """The grid point config/placement.yaml ships: the middle of each axis of the grid."""
    return {k: v[len(v) // 2] for k, v in GRID.items()}


def test_the_placement_record_is_the_search_of_the_code_ranked_by_its_figures():
    rec = _record()
    assert rec["grid"] == {k: list(v) for k, v in GRID.items()} and rec["tests"] == list(TESTS)
    assert rec["cases"] == {k: list(v) for k, v in CASES.items()}
    assert rec["pitch_deg"] == PITCH_DEG
    rows = rec["rows"]
    assert sorted(_key(r["point"]) for r in rows) == sorted(itertools.product(*GRID.values()))
    np.testing.assert_allclose(plate_pose(_shipped_point()), default_placement(), rtol=0, atol=1e-12)
    # The ranking recomputed from each row's figures: feasible if every case started, asked at most
    # the joint speed limits on its first step and ran to the end; cost the summed 1 px settling
    # times; a tie to the smaller largest first-step ratio.
    keys = []
    for r in rows:
        ratios = [r["first_step_ratio"][c] for c in CASES]
        settle = [r["settling_1px_s"][t] for t in TESTS]
        feasible = (
            None not in ratios and max(ratios) <= FIRST_STEP_LIMIT and all(r["stop_reason"][c] is None for c in CASES)
        )
        cost = round(settle[0] + settle[1] + settle[2], 6) if feasible and None not in settle else math.inf
        assert (r["cost"] is None) == math.isinf(cost), r["point"]
        if r["cost"] is not None:
            assert r["cost"] == cost, r["point"]
        keys.append((cost, math.inf if None in ratios else max(ratios)))
    assert keys == sorted(keys) and keys[0] < keys[1] and math.isfinite(keys[0][0])  # a unique, feasible best


@pytest.mark.slow
def test_the_search_rerun_through_the_shipped_pose_finds_the_recorded_figures():
    """Each axis of the grid swept with the other four at the shipped pose (11 of the 243 points),
    and the record's best point: each point's figures are the record's."""
    shipped, rows = _shipped_point(), _record()["rows"]
    recorded = {_key(r["point"]): r for r in rows}
    points = {_key(shipped): shipped, _key(rows[0]["point"]): rows[0]["point"]}
    for axis, values in GRID.items():
        points |= {_key(p): p for p in (shipped | {axis: v} for v in values)}
    assert len(points) == 1 + sum(len(v) - 1 for v in GRID.values()) + (_key(rows[0]["point"]) != _key(shipped))
    rerun = {_key(r["point"]): r for r in score_points(list(points.values()))}
    for key, row in rerun.items():
        rec = recorded[key]
        assert row["settling_1px_s"] == rec["settling_1px_s"] and row["stop_reason"] == rec["stop_reason"], key
        assert row["cost"] == rec["cost"], key
        for c in CASES:
            assert row["first_step_ratio"][c] == pytest.approx(rec["first_step_ratio"][c], rel=1e-9), (key, c)


if __name__ == "__main__":
    found = search(progress=lambda done, total: print(f"\r{done}/{total}", end="", file=sys.stderr))
    write_record(RECORD, found)
    print(f"\n{RECORD}: {len(found)} grid points, best {found[0]['point']} cost {found[0]['cost']}", file=sys.stderr)
