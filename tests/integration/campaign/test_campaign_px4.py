"""`offboard campaign --vehicle px4`: two runs on real PX4 SITL (SIH) instances in parallel, one per worker,
with the ground truth from SIH's display link. Skips without PX4 (fails under CI=true), as tests/px4/."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from offboard.cli import main
from offboard.recording.reader import read_log
from tests.helpers.paths import FLIGHTS

pytestmark = pytest.mark.slow

SPEC = """
[campaign]
name = "tiny_px4"
plans = ["short_hover"]
variants = ["ppc", "px4"]
runs = 1
seed = 3
profiles = { px4 = "px4_sih" }

[disturbance]
paper_scale = 0.5  # flown as SIH wind; its vertical part is not (listed in the row's not_applied)

[airframe]
mass_scale = 1.1
"""


def test_px4_campaign_flies_each_worker_on_its_own_instance_with_truth(
    px4_sitl_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan = (FLIGHTS / "hover.toml").read_text()
    plan = plan.replace("duration_s = 10.0", "duration_s = 3.0")
    (tmp_path / "short_hover.toml").write_text(plan)
    spec = tmp_path / "tiny_px4.toml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    argv = ["campaign", str(spec), "--vehicle", "px4", "--px4", str(px4_sitl_root), "--workers", "2"]
    code = main([*argv, "--out", str(out), "--json"])
    stdout, err = capsys.readouterr()
    assert code == 0, err
    result = json.loads(stdout.strip().splitlines()[-1])
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    why = [(r["variant"], r["outcome"], r["reason"]) for r in rows]
    assert result["variants"]["ppc"]["aborted"] == 0 and result["variants"]["px4"]["aborted"] == 0, why
    assert len(rows) == 2
    for r in rows:
        assert r["outcome"] in ("completed", "completed_with_breach"), r["reason"]
        # a sanity bound: EKF2's height drift alone is ~0.4 m rms against the truth (docs/benchmarks.md)
        assert r["position_source"] == "truth" and 0.0 < r["rms_truth_m"] < 1.0
        assert r["not_applied"] == "disturbance.paper_scale:vertical"
        assert r["px4_wind_sets"] > 20 and r["px4_wind_unechoed"] <= 2, r
        assert 0 <= r["px4_instance"] <= 8
    # --logs worst on PX4: every run was logged, only each variant's worst is kept (here: the only one)
    for r in rows:
        log = read_log(Path(r["log"]))
        assert log.finished and log.count("/vehicle/ground_truth") > 0 and log.count("/wind") > 0
