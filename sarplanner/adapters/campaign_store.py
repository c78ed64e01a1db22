"""The results store of a campaign: CSV files in one directory, appended one finished task at a time.

    DIR/campaign.json   what the campaign is (missions, planners, seed, jitter); --resume checks it
    DIR/trials.csv      one row per (mission, planner, trial): sim.campaign.TRIAL_COLUMNS
    DIR/curves.csv      expected-mode P_k curves, one row per (mission, planner, trial, step)
    DIR/summary.json    the statistics, rewritten at the end

Crash safety: every task's rows go out in one ``write`` on a file opened with O_APPEND, so a
``kill -9`` leaves at most one torn last line; opening the store cuts a torn line off (and a
curve with fewer than its steps' rows is dropped), so ``--resume`` re-runs only the tasks that had
not finished. Nothing is held in memory that is not already in the files.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any

from sarplanner.errors import SarplannerError
from sarplanner.sim.campaign import TRIAL_COLUMNS, Task

CURVE_COLUMNS = ("mission", "planner", "trial", "seed", "steps", "step", "time_s", "P")
# A resumed campaign may ask for more (or fewer) of these: a trial's target and start poses depend on
# the campaign's seed and jitter only, so a planner added later meets the same trials as the others.
EXTENSIBLE = ("trials", "curves", "planners")
MAX_FIELD_CHARS = 200  # a forged file cannot make us hold huge strings


class StoreError(SarplannerError):
    """A results directory that cannot be used (another campaign's, or malformed files)."""


def _cut_torn_tail(path: Path) -> int:
    """Truncate a file to its last complete line; returns the bytes cut."""
    if not path.exists():
        return 0
    size = path.stat().st_size
    if size == 0:
        return 0
    with path.open("rb+") as f:
        f.seek(max(0, size - 65536))
        tail = f.read()
        if tail.endswith(b"\n"):
            return 0
        cut = tail.rfind(b"\n")
        keep = (size - len(tail) + cut + 1) if cut >= 0 else 0
        if cut < 0 and size > len(tail):
            raise StoreError(f"{path}: last line longer than 64 KiB; not a results file")
        f.truncate(keep)
        return size - keep


def _append(path: Path, columns: tuple[str, ...], rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if not path.exists() or path.stat().st_size == 0:
        w.writerow(columns)
    for r in rows:
        w.writerow(["" if r[c] is None else (int(r[c]) if isinstance(r[c], bool) else r[c]) for c in columns])
    data = buf.getvalue().encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, data)  # one write per task: rows of one task land together or not at all
    finally:
        os.close(fd)


def _read(path: Path, columns: tuple[str, ...]) -> list[dict[str, str]]:
    if not path.exists() or path.stat().st_size == 0:
        return []
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if tuple(header or ()) != columns:
            raise StoreError(f"{path}: header {header} is not {list(columns)}")
        rows = []
        for n, values in enumerate(reader, start=2):
            if len(values) != len(columns) or any(len(v) > MAX_FIELD_CHARS for v in values):
                raise StoreError(f"{path}: line {n} is malformed")
            rows.append(dict(zip(columns, values, strict=True)))
        return rows


def _number(path: Path, value: str, kind=float):
    try:
        x = kind(value)
    except ValueError:
        raise StoreError(f"{path}: {value!r} is not a number") from None
    if isinstance(x, float) and not math.isfinite(x):
        raise StoreError(f"{path}: {value!r} is not finite")
    return x


class CampaignStore:
    def __init__(self, directory: str | Path):
        self.dir = Path(directory)
        self.trials_path = self.dir / "trials.csv"
        self.curves_path = self.dir / "curves.csv"
        self.config_path = self.dir / "campaign.json"
        self.summary_path = self.dir / "summary.json"

    def open(self, config: dict, *, resume: bool) -> int:
        """Create or reopen the store for a campaign described by ``config``; returns the bytes of torn
        lines cut off. Without ``resume`` the directory must not hold results; with it, the stored
        campaign must be this one (``trials`` and ``curves`` may differ: a campaign can be extended)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        has_results = any(p.exists() and p.stat().st_size for p in (self.trials_path, self.curves_path))
        if self.config_path.exists():
            try:
                stored = json.loads(self.config_path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise StoreError(f"{self.config_path}: unreadable ({exc})") from None
            if not isinstance(stored, dict):
                raise StoreError(f"{self.config_path}: not a JSON object")
            if has_results or resume:
                if not resume:
                    raise StoreError(f"{self.dir} already holds a campaign; pass --resume to finish it, or "
                                     "choose another --out")
                diff = sorted(k for k in set(stored) | set(config) if k not in EXTENSIBLE
                              and stored.get(k) != config.get(k))
                if diff:
                    raise StoreError(f"{self.dir} holds a different campaign (differs in {', '.join(diff)}); "
                                     "resume it with the same options or choose another --out")
        elif has_results:
            raise StoreError(f"{self.dir} holds results without {self.config_path.name}; choose another --out")
        cut = _cut_torn_tail(self.trials_path) + _cut_torn_tail(self.curves_path)
        self.config_path.write_text(json.dumps(config, indent=1) + "\n", encoding="utf-8")
        return cut

    def append(self, task: Task, row: dict) -> None:
        if task.kind == "trial":
            _append(self.trials_path, TRIAL_COLUMNS, [row])
        else:
            _append(self.curves_path, CURVE_COLUMNS,
                    [{**row, "step": k, "time_s": k * row["dt_s"], "P": p} for k, p in enumerate(row["P_k"], start=1)])

    def trials(self) -> list[dict]:
        """The stored trial rows, typed (``detected`` bool, ``time_to_detection_s`` None if not detected)."""
        p = self.trials_path
        out: dict[tuple[str, str, str], dict[str, Any]] = {}
        for r in _read(p, TRIAL_COLUMNS):
            key = (r["mission"], r["planner"], r["trial"])
            out.setdefault(key, {
                "mission": r["mission"], "planner": r["planner"], "trial": _number(p, r["trial"], int),
                "seed": _number(p, r["seed"], int), "detected": r["detected"] == "1",
                "time_to_detection_s": _number(p, r["time_to_detection_s"]) if r["time_to_detection_s"] else None,
                "detected_by": r["detected_by"] or None, "steps": _number(p, r["steps"], int),
                "dt_s": _number(p, r["dt_s"]), "horizon_s": _number(p, r["horizon_s"]),
                "P_final": _number(p, r["P_final"]),
                "wall_s": _number(p, r["wall_s"])})
        return list(out.values())

    def curves(self) -> list[dict]:
        """The complete stored curves: one dict per (mission, planner, trial) with ``P_k`` a list."""
        p = self.curves_path
        curves: dict[tuple, dict] = {}
        for r in _read(p, CURVE_COLUMNS):
            key = (r["mission"], r["planner"], _number(p, r["trial"], int))
            c = curves.setdefault(key, {"mission": key[0], "planner": key[1], "trial": key[2],
                                        "seed": _number(p, r["seed"], int), "steps": _number(p, r["steps"], int),
                                        "P_k": []})
            c["P_k"].append(_number(p, r["P"]))
        # a torn curve's rows are followed by the complete curve of the re-run: keep the last ``steps``
        return [{**c, "P_k": c["P_k"][-c["steps"]:]} for c in curves.values() if len(c["P_k"]) >= c["steps"] > 0]

    def done(self) -> set[tuple[str, str, str, int]]:
        """The keys (kind, mission, planner, trial) of the tasks already stored."""
        return ({("trial", r["mission"], r["planner"], r["trial"]) for r in self.trials()}
                | {("curve", c["mission"], c["planner"], c["trial"]) for c in self.curves()})

    def write_summary(self, summary: dict) -> None:
        tmp = self.summary_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
        os.replace(tmp, self.summary_path)
