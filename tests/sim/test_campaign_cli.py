"""`sarplanner evaluate`: bad options are exit 2 naming the option; a tiny campaign writes its files."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sarplanner.cli import app

ROOT = Path(__file__).resolve().parents[2]
TINY = Path(__file__).with_name("campaign_tiny.toml")


@pytest.mark.parametrize(("args", "message"), [
    (["--planners", "greedy,nope"], "--planners: unknown planner 'nope'"),
    (["--planners", "greedy,greedy"], "names a planner twice"),
    (["--planners", " , "], "--planners: give at least one planner"),
    (["--engine", "spark"], "--engine must be one of local, ray"),
    (["--address", "auto"], "--address needs --engine ray"),
    (["--jitter-m", "nan"], "--jitter-m"),
    (["--trials", "0"], "--trials"),
    (["--workers", "0"], "--workers"),
])
def test_bad_options_exit_2_naming_the_option(tmp_path, args, message):
    r = CliRunner().invoke(app, ["evaluate", str(TINY), "--out", str(tmp_path / "o"), *args])
    assert r.exit_code == 2, r.output
    assert message in " ".join(r.output.split())
    assert "Traceback" not in r.output
    assert not (tmp_path / "o" / "trials.csv").exists()


def test_two_missions_of_one_name_are_refused(tmp_path):
    r = CliRunner().invoke(app, ["evaluate", str(TINY), str(TINY), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "names must be unique" in r.output


def test_a_tiny_campaign_writes_rows_summary_and_plots_and_resume_runs_nothing_more(tmp_path):
    out = tmp_path / "out"
    args = [sys.executable, "-m", "sarplanner.cli", "evaluate", str(TINY), "--planners", "greedy,quasi_optimal",
            "--trials", "3", "--curves", "1", "--workers", "1", "--out", str(out)]
    r = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "tiny: 3 paired trials" in r.stdout and "greedy - quasi_optimal" in r.stdout and "McNemar" in r.stdout
    with open(out / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted((r["planner"], r["trial"]) for r in rows) == [(p, str(i)) for p in ("greedy", "quasi_optimal")
                                                                for i in range(3)]
    assert {r["seed"] for r in rows if r["trial"] == "0"} == {rows[0]["seed"]}  # paired
    with open(out / "curves.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 2 * 12
    s = json.loads((out / "summary.json").read_text())
    ms = s["missions"]["tiny"]
    assert ms["trials"] == 3 and set(ms["planners"]) == {"greedy", "quasi_optimal"}
    assert ms["paired"][0]["a"] == "greedy" and 0 <= ms["paired"][0]["mcnemar"]["p"] <= 1
    assert ms["planners"]["greedy"]["expected_curves"]["n"] == 1
    for png in s["plots"]:
        assert Path(png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = subprocess.run([*args, "--resume"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "(8 already in" in again.stderr and "0 to run" in again.stderr
    assert (out / "trials.csv").read_text().count("\n") == 7
    fresh = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert fresh.returncode == 2 and "--resume" in fresh.stderr
    other = subprocess.run([*args, "--resume", "--seed", "9"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert other.returncode == 2 and "differs in seed" in other.stderr
    # a planner added on resume runs only its own tasks, on the same trials; the stored rows stay as they were
    before = (out / "trials.csv").read_text()
    at = args.index("--planners") + 1
    more = [*args[:at], "greedy,quasi_optimal,formation", *args[at + 1:]]
    added = subprocess.run([*more, "--resume"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert added.returncode == 0, added.stderr
    assert "(8 already in" in added.stderr and "4 to run" in added.stderr
    after = (out / "trials.csv").read_text()
    assert after.startswith(before)
    with open(out / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    seeds = {(r["planner"], r["trial"]): r["seed"] for r in rows}
    assert all(seeds[("formation", str(i))] == seeds[("greedy", str(i))] for i in range(3))
    assert "greedy - formation" in added.stdout


def _children(pid: int) -> set[int]:
    """The live processes whose parent is ``pid`` (from /proc)."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found.add(int(stat.parent.name))
    return found


def test_sigterm_stops_a_campaign_with_its_workers_and_resume_finishes_it(tmp_path):
    """A campaign killed with SIGTERM (or started in the background, where SIGINT is ignored) stops at once,
    exit 143, its worker processes ended too rather than left computing; --resume finishes it."""
    import os
    import signal
    import time
    out = tmp_path / "out"
    args = [sys.executable, "-m", "sarplanner.cli", "evaluate", str(TINY), "--planners", "greedy", "--trials", "400",
            "--curves", "0", "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if out.joinpath("trials.csv").exists() and out.joinpath("trials.csv").read_text().count("\n") >= 3:
                break
            time.sleep(0.05)
        workers = _children(proc.pid)
        assert proc.poll() is None and len(workers) >= 2, "the campaign ended before it could be stopped"
        proc.send_signal(signal.SIGTERM)
        _, errs = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 143, errs
    assert "SIGTERM: stopped after" in errs and "--resume" in errs and "Traceback" not in errs
    deadline = time.monotonic() + 30
    while any(Path(f"/proc/{w}").exists() and "Z" not in Path(f"/proc/{w}/stat").read_text().rsplit(")", 1)[1][:3]
              for w in workers):
        assert time.monotonic() < deadline, "a worker outlived its campaign"
        time.sleep(0.2)
    rows = out.joinpath("trials.csv").read_text().count("\n") - 1
    assert 2 <= rows < 400
    done = subprocess.run([*args[:args.index("400")], "20", *args[args.index("400") + 1:], "--resume"], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
