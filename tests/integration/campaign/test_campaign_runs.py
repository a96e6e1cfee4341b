"""`offboard campaign` end to end on the in-process sim_bridge: real worker processes, a real Dask
LocalCluster, real results files and MCAP logs. Short hover plans keep each flight to about 7 s of
simulated time (well under a second of CPU)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from offboard.campaign.flight import DelayedSim
from offboard.cli import main
from offboard.recording.reader import read_log
from sim_bridge.simulation import SimConfig, Simulation
from tests.helpers.paths import FLIGHTS

pytestmark = pytest.mark.slow

SPEC = """
[campaign]
name = "tiny"
plans = ["short_hover"]
variants = ["ppc", "px4"]
runs = 2
seed = 5

[disturbance]
paper_scale = {{ uniform = [0.3, 0.6] }}
gust_sigma_mps = 0.3

[airframe]
mass_scale = {{ uniform = [0.8, 1.2] }}

[link]
loop_delay_s = {{ choice = [0.0, 0.02] }}
{extra}
"""


def _spec(tmp_path: Path, extra: str = "") -> Path:
    plan = (FLIGHTS / "hover.toml").read_text()
    plan = plan.replace("takeoff_duration_s = 4.0", "takeoff_duration_s = 2.5")
    plan = plan.replace("duration_s = 10.0", "duration_s = 1.5").replace("settle_s = 1.0", "settle_s = 0.5")
    (tmp_path / "short_hover.toml").write_text(plan)
    spec = tmp_path / "tiny.toml"
    spec.write_text(SPEC.format(extra=extra))
    return spec


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["campaign", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def _rows(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]


def test_local_pool_paired_rows_worst_logs_resume_and_no_second_flight(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec, out = _spec(tmp_path), tmp_path / "out"
    code, stdout, err = _run(capsys, str(spec), "--workers", "2", "--out", str(out), "--json")
    assert code == 0, err
    first = json.loads(stdout.strip().splitlines()[-1])
    assert first["runs"] == 2 and set(first["variants"]) == {"ppc", "px4"}
    for v in first["variants"].values():
        assert list(v) == [
            "kept_rate",
            "time_outside_share_p50",
            "episodes_outside_mean",
            "violation_rate",
            "rms_position_m_p50",
            "rms_position_m_p95",
            "J_common_mean",
            "aborted",
            "win_rate_vs_px4",
        ]
        assert v["aborted"] == 0 and 0.0 < v["rms_position_m_p50"] < 0.5
    assert 0.0 <= first["variants"]["ppc"]["win_rate_vs_px4"] <= 1.0
    assert first["variants"]["px4"]["win_rate_vs_px4"] is None
    assert "tiny [" in err and "4/4 runs" in err  # the progress bar
    rows = _rows(out)
    flown = [r for r in rows if not r["log"]]
    assert len(flown) == 4 and all(r["outcome"] == "completed" for r in flown)
    by = {(r["variant"], r["run"]): r for r in flown}
    cond = [k for k in by[("ppc", 0)] if k.startswith("c.")]
    assert "c.airframe.mass_scale" in cond and "c.sim_seed" in cond
    for run in (0, 1):  # paired: both variants flew the very same conditions
        assert {k: by[("ppc", run)][k] for k in cond} == {k: by[("px4", run)][k] for k in cond}
    assert by[("ppc", 0)]["c.airframe.mass_scale"] != by[("ppc", 1)]["c.airframe.mass_scale"]
    # --logs worst: each variant's worst run flown again with a log, the same flight (deterministic)
    logged = [r for r in rows if r["log"]]
    assert sorted(r["variant"] for r in logged) == ["ppc", "px4"]
    for r in logged:
        twin = by[(r["variant"], r["run"])]
        assert r["rms_position_m"] == twin["rms_position_m"] and r["violations"] == twin["violations"]
        log = read_log(Path(r["log"]))
        assert log.finished and log.metadata["run"]["variant"] == r["variant"]
    assert {p.name for p in (out / "plots").iterdir()} >= {"box_rms_position_m.png", "box_J_common.png"}
    csv = (out / "runs.csv").read_text().splitlines()
    assert len(csv) == 1 + 4

    # finished: nothing is flown again, the same answer
    code, stdout, err = _run(capsys, str(spec), "--out", str(out), "--json")
    assert code == 0 and "nothing to fly" in err
    assert json.loads(stdout.strip().splitlines()[-1]) == first
    assert len(_rows(out)) == len(rows)

    # interrupted after run 0: run 1 flies again, and the table is the same (seeded runs are deterministic)
    keep = [line for line in (out / "runs.jsonl").read_text().splitlines() if json.loads(line)["run"] == 0]
    (out / "runs.jsonl").write_text("\n".join(keep) + "\n" + '{"plan_name": "short_hover", "vari')
    code, stdout, err = _run(
        capsys, str(spec), "--out", str(out), "--json", "--logs", "none", "--workers", "1"
    )
    assert code == 0, err
    assert "resuming: 2 of 4 runs" in err
    assert json.loads(stdout.strip().splitlines()[-1]) == first

    # another spec in the same directory is refused, in one line
    spec.write_text(spec.read_text().replace("seed = 5", "seed = 6"))
    code, _, err = _run(capsys, str(spec), "--out", str(out))
    assert code == 2 and "holds a campaign of another spec digest" in err and err.count("\n") == 1


@pytest.mark.skipif(shutil.which("true") is None, reason="needs a POSIX system")
def test_dask_local_cluster_gives_the_local_pools_answer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("dask.distributed")
    spec = _spec(tmp_path)
    args = [str(spec), "--runs", "1", "--logs", "none", "--json"]
    code, stdout, err = _run(capsys, *args, "--dask", "local", "--workers", "2", "--out", str(tmp_path / "d"))
    assert code == 0, err
    dask = json.loads(stdout.strip().splitlines()[-1])
    code, stdout, err = _run(capsys, *args, "--workers", "1", "--out", str(tmp_path / "p"))
    assert code == 0, err
    assert dask == json.loads(stdout.strip().splitlines()[-1])
    assert len(_rows(tmp_path / "d")) == 2


def test_user_mistakes_are_one_line_without_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = _spec(tmp_path, extra="[link.faults]\ndrop_rate = 0.1\n")
    code, _, err = _run(capsys, str(spec), "--out", str(tmp_path / "o"))
    assert code == 2 and "[link.faults] drop_rate: unknown link fault" in err and "Traceback" not in err
    assert err.count("\n") == 1
    spec = _spec(tmp_path)
    for argv, message in (
        (["--runs", "0"], "--runs 0: must be in"),
        (["--workers", "0"], "--workers 0: must be in"),
        (["--out", str(spec)], "cannot create it"),
        (["--dask", "tcp://127.0.0.1:9"], "--dask tcp://127.0.0.1:9: cannot connect"),
    ):
        # an --out of the test's own (the last --out given wins), so nothing lands in flights/logs/
        code, _, err = _run(capsys, str(spec), "--out", str(tmp_path / "mistakes"), *argv)
        assert code == 2 and message in err and "Traceback" not in err, err
    # none of them flew, so none claimed the directory: another spec may use it
    assert not (tmp_path / "mistakes" / "campaign.json").exists()
    env = dict(os.environ)
    os.environ.pop("OFFBOARD_PX4_SITL", None)
    try:
        code, _, err = _run(capsys, str(spec), "--vehicle", "px4", "--out", str(tmp_path / "mistakes"))
        assert code == 2 and "--vehicle px4: give --px4" in err
    finally:
        os.environ.clear()
        os.environ.update(env)


def test_link_faults_are_sampled_per_run_and_flown_by_the_in_process_link(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """[link.faults]: a sampled loss probability (per run, the same for both variants) and a fixed uplink
    outage reach the in-process link: the runs receive fewer positions than the same runs without faults,
    by about the loss drawn."""
    rows = {}
    for name, extra in (
        ("clean", ""),
        ("faulty", '[link.faults]\nloss = { uniform = [0.2, 0.4] }\noutage = ["1:0.2@up"]\n'),
    ):
        out = tmp_path / name
        code, _, err = _run(capsys, str(_spec(tmp_path, extra)), "--workers", "1", "--out", str(out))
        assert code == 0, err
        rows[name] = {(r["variant"], r["run"]): r for r in _rows(out)}
    assert len(rows["faulty"]) == 4
    for key, r in rows["faulty"].items():
        clean = rows["clean"][key]
        loss = r["c.link.faults.loss"]
        assert 0.2 <= loss <= 0.4 and loss == rows["faulty"][("px4", key[1])]["c.link.faults.loss"]
        assert r["faults"] == f"loss={loss!r} outage=1:0.2@up" and "faults" not in clean
        assert "c.link.faults.loss" not in clean and r["c.sim_seed"] == clean["c.sim_seed"]
        ratio = r["samples"] / clean["samples"]
        assert 1.0 - loss - 0.1 < ratio < 1.0 - loss + 0.1, (key, loss, ratio)
    assert (
        rows["faulty"][("ppc", 0)]["c.link.faults.loss"] != rows["faulty"][("ppc", 1)]["c.link.faults.loss"]
    )


def test_added_loop_delay_delivers_each_setpoint_late_in_simulated_time() -> None:
    sim = Simulation(SimConfig.ideal(seed=1))
    late = DelayedSim(sim, 0.05)
    late.step(0.01)
    t_sent = sim.time_s
    late.set_position_target_local_ned(1, 3135, (0.0,) * 3, (0.0,) * 3, (0.0, 0.0, -0.1), 0.0, 0.0)
    before = sim.autopilot._ocm_t_s  # when the autopilot last received a setpoint
    late.step(0.03)
    assert sim.autopilot._ocm_t_s == before  # not yet
    late.step(0.03)
    assert sim.autopilot._ocm_t_s == pytest.approx(t_sent + 0.05, abs=1e-3)
    assert sim.time_s == pytest.approx(0.07, abs=1e-3)  # the simulation went on to where it was asked


def _full_pipe() -> tuple[int, int]:
    """A pipe whose buffer is already full: a child given its write end as stdout blocks on its first
    write until the reader drains it, so it cannot end before the test has sent its signal."""
    r, w = os.pipe()
    os.set_blocking(w, False)
    for size in (65536, 4096, 1):
        try:
            while True:
                os.write(w, b"x" * size)
        except BlockingIOError:
            pass
    os.set_blocking(w, True)
    return r, w


def _drain(fd: int) -> threading.Thread:
    def read() -> None:
        with os.fdopen(fd, "rb") as f:
            while f.read(65536):
                pass

    t = threading.Thread(target=read, daemon=True)
    t.start()
    return t


def _has_children(pid: int) -> bool:
    tasks = Path(f"/proc/{pid}/task")
    return any((t / "children").read_text().strip() for t in tasks.iterdir() if (t / "children").exists())


def _interrupted_at(argv: list[str], env: dict[str, str], out: Path, rows: int) -> tuple[int, str]:
    """Run the campaign, send SIGINT as soon as runs.jsonl holds ``rows`` rows (0: as soon as its first
    worker process is up), let it end; (exit, stderr). Its stdout is a full pipe until then, so the
    campaign (which prints its table at the very end) is still running when the signal arrives, whatever
    the load: no race with its end."""
    r, w = _full_pipe()
    proc = subprocess.Popen(argv, env=env, stdout=w, stderr=subprocess.PIPE, text=True)
    os.close(w)
    lines: list[str] = []  # its stderr, read as it comes (the progress bar: a line per run)
    assert proc.stderr is not None
    err_reader = threading.Thread(target=lambda: lines.extend(proc.stderr or ()), daemon=True)
    err_reader.start()
    try:
        deadline = time.monotonic() + 300.0  # a hang guard only: the signal follows an event
        while time.monotonic() < deadline and proc.poll() is None:
            if rows == 0 and _has_children(proc.pid):
                break
            if rows and (out / "runs.jsonl").exists() and len(_rows(out)) >= rows:
                break
            if any(" 12/12 runs" in line for line in lines):  # all done, rows or not: no use waiting
                break
            time.sleep(0.02)
        assert proc.poll() is None, "".join(lines)
        proc.send_signal(signal.SIGINT)
        reader = _drain(r)
        proc.wait(timeout=120.0)
        err_reader.join(timeout=10.0)
        reader.join(timeout=10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, "".join(lines)


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc for the worker process")
@pytest.mark.timeout(900)  # a hang guard: 5 program starts, each slow on a loaded runner
def test_ctrl_c_at_any_instant_exits_130_keeps_every_finished_run_and_resumes(tmp_path: Path) -> None:
    """SIGINT at 4 evenly spaced instants of a 12-run campaign: when its worker is up (no row yet),
    after 4 and 8 rows, and after the last row (during the summary). Each exits 130 without a
    traceback and keeps every run it reported finished; an interrupted one then resumes to the end."""
    spec = _spec(tmp_path)
    spec.write_text(spec.read_text().replace("runs = 2", "runs = 6"))
    env = {**os.environ, "PYTHONPATH": str(FLIGHTS.parent)}

    def argv(out: Path) -> list[str]:
        cmd = [sys.executable, "-m", "offboard.cli", "campaign", str(spec), "--workers", "1"]
        return [*cmd, "--out", str(out), "--logs", "none"]

    for at in (0, 4, 8, 12):
        out = tmp_path / f"at{at}"
        code, err = _interrupted_at(argv(out), env, out, at)
        assert code == 130, (at, err)
        assert "Traceback" not in err and "Exception ignored" not in err, err
        rows = _rows(out) if (out / "runs.jsonl").exists() else []
        assert len({(r["variant"], r["run"]) for r in rows}) == len(rows) >= at
        assert f"interrupted: {len(rows)} of 12 runs kept in {out}" in err, err
        bar = [line for line in err.splitlines() if line.startswith("tiny [")]
        flown = int(bar[-1].split("] ")[1].split("/")[0]) if bar else 0
        assert flown == len(rows), err  # every run it reported finished is in runs.jsonl
    resumed = tmp_path / "at8"
    kept = len(_rows(resumed))
    assert kept < 12
    done = subprocess.run([*argv(resumed), "--json"], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"resuming: {kept} of 12 runs" in done.stderr
    rows = _rows(resumed)
    assert len(rows) == 12 and len({(r["variant"], r["run"]) for r in rows}) == 12
    assert json.loads(done.stdout.strip().splitlines()[-1])["runs"] == 6


def test_a_million_run_campaign_says_it_is_preparing_and_ctrl_c_stops_it(tmp_path: Path) -> None:
    """--runs 1000000 (2 million runs): a line on stderr at once, not minutes of silence while the
    conditions are sampled; Ctrl-C then (the signal follows that line: an event) exits 130, claiming
    nothing."""
    spec, out = _spec(tmp_path), tmp_path / "big"
    argv = [
        sys.executable,
        "-m",
        "offboard.cli",
        "campaign",
        str(spec),
        "--runs",
        "1000000",
        "--out",
        str(out),
    ]
    env = {**os.environ, "PYTHONPATH": str(FLIGHTS.parent)}
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        first = proc.stderr.readline()
        proc.send_signal(signal.SIGINT)
        _, rest = proc.communicate(timeout=120.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert first == "offboard campaign: preparing 2000000 runs (sampling their conditions)\n", first + rest
    assert proc.returncode == 130 and "Traceback" not in rest, rest
    assert not (out / "campaign.json").exists()


def test_a_ctrl_c_after_the_command_ended_still_exits_130_without_a_traceback(tmp_path: Path) -> None:
    """The program's last instant: the command has returned (here an error, exit 2) and a SIGINT
    arrives before the interpreter is gone. It turns the exit status into 130; no "Exception ignored"
    or traceback from the interpreter's exit."""
    code = (
        "import os, signal, sys\n"
        "from offboard.cli import main\n"
        f"sys.argv = ['offboard', 'campaign', {str(tmp_path / 'none.toml')!r}]\n"
        "status = main()\n"
        "os.kill(os.getpid(), signal.SIGINT)\n"
        "sys.exit(status)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(FLIGHTS.parent)}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 130, r.stderr
    assert "offboard campaign: error:" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert "Exception ignored" not in r.stderr and "KeyboardInterrupt" not in r.stderr, r.stderr
