"""runs.jsonl as a resume reads it (offboard/campaign/results.py): damaged lines are skipped, never a
traceback, so the run they held flies again."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from offboard.campaign.results import RUNS, ResultsDir

GOOD = {"plan_name": "p", "variant": "ppc", "run": 0, "rms_position_m": 0.1, "log": None}


@pytest.mark.parametrize(
    "damage",
    [
        b"\xff\xfe{}\n",  # not UTF-8
        b'{"plan_name": "p", "variant": "ppc", "run": 1e400}\n',  # a run number that is no integer
        b'{"plan_name": "p", "variant": "ppc", "run": 1, "log": 5}\n',  # a log that is no path
        b'{"plan_name": "p", "variant": "ppc", "run": NaN}\n',
        b"[1, 2]\n",
        b'"text"\n',
        b'{"plan_name": "p", "variant": "ppc"}\n',
        b'{"plan_name": "p", "vari',  # cut by a kill
    ],
)
def test_a_damaged_line_is_skipped_and_the_others_are_kept(tmp_path: Path, damage: bytes) -> None:
    (tmp_path / RUNS).write_bytes(json.dumps(GOOD).encode() + b"\n" + damage)
    results = ResultsDir(tmp_path)
    done = results.open({"spec_digest": "d", "vehicle": "sim"})
    assert list(done) == [("p", "ppc", 0)]
    results.append({**GOOD, "run": 1})  # the damaged one, flown again, lands on a line of its own
    assert sorted(r["run"] for r in results.rows()) == [0, 1]
