"""Crash-safe journal of a ``sarplanner run`` search, and resuming from it.

Everything the belief is made of goes to the journal before it is applied, one checksummed line
per record (journal_format.py), flushed at once and synced to disk at the end of every step:

- ``header``: the mission (its name and the SHA-256 of the mission file), the settings that shape
  the belief (planner, seed, mode, network) and the vehicles;
- ``start``: the search (re)starts after step ``step`` from these poses;
- ``obs``: a step's observations, exactly as handed to the team (before it applies them);
- ``op``: the operator's reports of a step (service/operator.py), as handed to the team;
- ``step``: the step is done: the poses it was taken at, P_k and the SHA-256 of the belief;
- ``decide``: the heading rates decided at a step (before they are sent);
- ``end``: how the search ended (detected, interrupted by an operator's Ctrl-C/SIGTERM/SIGHUP).

Resuming (``run --resume JOURNAL``) drops a torn tail and whatever follows the last completed
step, rebuilds the belief by replaying the observations from the prior through the same team code
(predict, then apply, step after step, as the search did), refuses to go on unless its hash is the
one the journal recorded for that step, and then appends to the same journal. The vehicles fly to
the poses of that step and the search goes on from the next one.

The belief depends on the mission file, the observations and, behind lossy links, the seed: a
journal is refused for another mission file, and settings given that differ from the journal's
are refused by name (those not given are taken from the journal).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from sarplanner.core.belief import Belief
from sarplanner.core.vehicle import Pose
from sarplanner.errors import SarplannerError
from sarplanner.mission import Mission
from sarplanner.network.node import SearchNode
from sarplanner.network.observation import OPERATOR, Observation, OperatorInput
from sarplanner.network.team import SearchTeam
from sarplanner.service.journal_format import FormatError, Parsed, encode, read_file
from sarplanner.service.operator_format import report_fields, report_from_fields, report_kind

FORMAT = "sarplanner-journal/1"
# options that change what is replayed or flown next, per command
SETTINGS = {"run": ("planner", "seed", "mode", "network"), "node": ("vehicle", "planner", "seed", "mode", "network")}


class JournalError(SarplannerError):
    """A journal that cannot be written, read or resumed; the message names the file."""


def belief_sha256(belief: Belief) -> str:
    """SHA-256 of the belief's cell masses (float64, row-major) and its off-grid mass."""
    h = hashlib.sha256(belief.pdf.astype("<f8", copy=False).tobytes(order="C"))
    h.update(struct.pack("<d", float(belief.outside_mass)))
    return h.hexdigest()


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _pose(p: Pose) -> list[float]:
    return [p.east_m, p.north_m, p.heading_rad, p.alt_m]


def _obs(o: Observation) -> list:
    return [o.sender, o.seq, o.step, *_pose(o.pose), o.sensor_id, o.detected]


@dataclass(slots=True)
class ResumePoint:
    """Where a journal lets the search go on: after ``step``, from ``poses``, with this belief."""

    path: Path
    header: dict
    step: int
    poses: dict[str, Pose]
    belief_sha256: str
    observations: list[list[Observation]]   # per step 1..step, as handed to the team
    keep_bytes: int                          # the journal is cut here before appending
    dropped_records: int                     # valid records after the last completed step
    torn_bytes: int
    torn_lines: int
    settings: dict = field(default_factory=dict)
    unfinished: list[Observation] = field(default_factory=list)  # received for step + 1 (node: kept)
    operator_inputs: dict[int, list[OperatorInput]] = field(default_factory=dict)  # as journaled, by step

    def warnings(self) -> list[str]:
        out = []
        if self.torn_lines:
            out.append(f"{self.path}: dropped a torn end ({self.torn_lines} damaged line(s), {self.torn_bytes} "
                       "bytes: a write cut short)")
        if self.unfinished and not self.dropped_records:
            out.append(f"{self.path}: kept the {len(self.unfinished)} observation(s) received for step "
                       f"{self.step + 1} before it stopped (its peers may hold them)")
        if self.dropped_records:
            out.append(f"{self.path}: dropped {self.dropped_records} record(s) after step {self.step} (its decision, "
                       f"step {self.step + 1} unfinished): decided and flown again")
        return out

    def mission(self, mission: Mission) -> Mission:
        """The mission with each vehicle's start at its pose of the resumed step (where it flies first)."""
        vehicles = tuple(dataclasses.replace(v, start=dataclasses.replace(
            self.poses[v.name], alt_m=v.start.alt_m)) for v in mission.vehicles)
        return dataclasses.replace(mission, vehicles=vehicles)


def header_record(mission: Mission, mission_file: Path, settings: dict, command: str = "run") -> dict:
    return {"t": "header", "format": FORMAT, "command": command, "mission": mission.name,
            "mission_file": str(mission_file), "mission_sha256": file_sha256(mission_file),
            "vehicles": [v.name for v in mission.vehicles], "dt_s": mission.dt_s, "steps": mission.steps,
            "grid": list(mission.grid.shape), "settings": {k: settings[k] for k in SETTINGS[command]}}


def read_resume(path: Path, mission_file: Path, mission: Mission, given: dict, command: str = "run") -> ResumePoint:
    """Read a journal for resuming ``mission`` (from ``mission_file``): JournalError naming the file for
    a missing, empty, damaged or foreign journal, for another mission, for a setting in ``given``
    (None: not given) that differs from the journal's, and for a search that already ended.

    ``run`` goes on after the last completed step and drops what followed it (nothing left the
    process); a ``node`` keeps the observations it had received for the unfinished step, since its
    own may already be with its peers (made again, it would differ from theirs under the same id)."""
    try:
        parsed = read_file(path)
    except FileNotFoundError:
        raise JournalError(f"--resume {path}: no such file") from None
    except IsADirectoryError:
        raise JournalError(f"--resume {path}: is a directory, not a journal") from None
    except OSError as exc:
        raise JournalError(f"--resume {path}: cannot read it: {exc.strerror or exc}") from None
    except FormatError as exc:
        raise JournalError(f"--resume {path}: damaged journal: {exc}") from None
    if not parsed.records:
        what = "is empty" if not parsed.torn_bytes else "has no valid journal record"
        raise JournalError(f"--resume {path}: {what}: not a sarplanner journal")
    header = parsed.records[0]
    if header.get("t") != "header" or header.get("format") != FORMAT:
        raise JournalError(f"--resume {path}: not a sarplanner journal (its first record is not a "
                           f"{FORMAT} header)")
    if header.get("command") != command:
        raise JournalError(f"--resume {path}: written by 'sarplanner {header.get('command')}', not "
                           f"'sarplanner {command}'")
    sha = file_sha256(mission_file)
    if header.get("mission_sha256") != sha or header.get("mission") != mission.name:
        raise JournalError(f"--resume {path}: written for mission {header.get('mission')!r} "
                           f"({header.get('mission_file')}, sha256 {str(header.get('mission_sha256'))[:12]}), not "
                           f"{mission_file} ({mission.name!r}, sha256 {sha[:12]}); resume with the mission file "
                           "it was written for")
    names = [v.name for v in mission.vehicles]
    if header.get("vehicles") != names or header.get("dt_s") != mission.dt_s:
        raise JournalError(f"--resume {path}: header does not match the mission's vehicles and dt_s")
    settings = _settings(path, header, given, SETTINGS[command])
    try:
        return _resume_point(path, parsed, header, names, settings, keep_unfinished=command == "node")
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise JournalError(f"--resume {path}: malformed record: {exc}") from None


def _settings(path: Path, header: dict, given: dict, keys: tuple[str, ...]) -> dict:
    written = header.get("settings")
    if not isinstance(written, dict) or set(written) != set(keys):
        raise JournalError(f"--resume {path}: its header has no settings ({', '.join(keys)})")
    out = {}
    for key in keys:
        value = given.get(key)
        if value is not None and value != written[key]:
            raise JournalError(f"--{key} {value}: the journal {path} was written with --{key} {written[key]}; "
                               "give the same or leave it out")
        out[key] = written[key]
    return out


def _check_pose(values, what: str) -> Pose:
    if not isinstance(values, list) or len(values) != 4 or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in values):
        raise ValueError(f"{what}: a pose is 4 finite numbers")
    return Pose(east_m=float(values[0]), north_m=float(values[1]), heading_rad=float(values[2]),
                alt_m=float(values[3]))


def _resume_point(path: Path, parsed: Parsed, header: dict, names: list[str], settings: dict, *,
                  keep_unfinished: bool) -> ResumePoint:
    steps = int(header["steps"])
    observations: list[list[Observation]] = []
    pending: list[Observation] | None = None   # the observations of the step in progress
    operator_inputs: dict[int, list[OperatorInput]] = {}
    last_step, last_sha, poses, keep, kept_index = 0, "", {}, parsed.ends[0], 0
    for i, rec in enumerate(parsed.records[1:], start=1):
        kind, k = rec["t"], rec.get("step")
        where = f"record {i + 1} ({kind})"
        if kind == "obs":  # one record per step from run; a node's own, then its peers'
            if k != last_step + 1:
                raise ValueError(f"{where}: observations of step {k} after step {last_step}")
            pending = pending or []
            for o in rec["obs"]:
                sender, seq, step, *pose, sensor_id, detected = o
                if sender not in names or not isinstance(seq, int) or not isinstance(step, int) \
                        or not 1 <= step <= k or not isinstance(detected, bool) or not isinstance(sensor_id, str):
                    raise ValueError(f"{where}: malformed observation")
                pending.append(Observation(sender=sender, seq=seq, step=step, pose=_check_pose(pose, where),
                                           sensor_id=sensor_id, detected=detected))
        elif kind == "op":
            if k != last_step + 1:
                raise ValueError(f"{where}: operator reports of step {k} after step {last_step}")
            try:
                ops = [OperatorInput(sender=OPERATOR, seq=int(seq), step=int(step),
                                     report=report_from_fields(what, fields)) for seq, step, what, fields in rec["ops"]]
            except (KeyError, TypeError, ValueError):
                raise ValueError(f"{where}: malformed operator report") from None
            if not all(1 <= e.step <= k for e in ops):
                raise ValueError(f"{where}: an operator report for a step after {k}")
            operator_inputs.setdefault(k, []).extend(ops)
        elif kind == "step":
            if k != last_step + 1 or pending is None:
                raise ValueError(f"{where}: step {k} after step {last_step}")
            sha = rec["belief_sha256"]
            if not isinstance(sha, str) or len(sha) != 64:
                raise ValueError(f"{where}: belief_sha256")
            poses = {n: _check_pose(rec["poses"][n], where) for n in names}
            observations.append(pending)
            pending, last_step, last_sha, keep, kept_index = None, k, sha, parsed.ends[i], i
        elif kind == "start":
            if k != last_step:
                raise ValueError(f"{where}: restarts after step {k}, the journal is at step {last_step}")
        elif kind not in ("decide", "end"):
            raise ValueError(f"{where}: unknown record")
    if last_step == 0:
        raise JournalError(f"--resume {path}: no step was completed before it stopped; start the search again "
                           "without --resume")
    if last_step >= steps or any(o.detected for o in observations[-1]):
        why = "the target was detected" if last_step < steps else "its time limit"
        raise JournalError(f"--resume {path}: the search ended at step {last_step} ({why}): nothing to resume")
    if keep_unfinished:
        keep, kept_index = parsed.good_bytes, len(parsed.records) - 1
    return ResumePoint(path=path, header=header, step=last_step, poses=poses, belief_sha256=last_sha,
                       observations=observations, keep_bytes=keep,
                       dropped_records=len(parsed.records) - 1 - kept_index, torn_bytes=parsed.torn_bytes,
                       torn_lines=parsed.torn_lines, settings=settings,
                       unfinished=(pending or []) if keep_unfinished else [],
                       operator_inputs={s: ops for s, ops in operator_inputs.items() if s <= last_step})


class SearchJournal:
    """The journal a search writes (new, or appended to when resuming) and the hooks the service
    calls (runtime.py): ``replay`` before the vehicles fly, then one call per record."""

    def __init__(self, path: Path, *, header: dict | None = None, resume: ResumePoint | None = None):
        if (header is None) == (resume is None):
            raise ValueError("a new journal needs a header, a resumed one its resume point")
        self.path, self.resume = path, resume
        self.last_step = 0
        self.last_sha256: str | None = None
        self.replayed_sha256: str | None = None
        self._header = header
        self._f: BinaryIO | None = None  # opened at the first record: a search that never starts leaves no journal
        if resume is None:  # refuse now what would fail then
            if path.exists() or path.is_symlink():
                raise JournalError(f"--journal {path}: already exists; resume it with --resume {path} or choose "
                                   "another file")
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise JournalError(f"--journal {path}: cannot create its directory: {exc.strerror or exc}") from None
            if not os.access(path.parent, os.W_OK):
                raise JournalError(f"--journal {path}: cannot write the journal there (directory not writable)")

    def _open(self) -> BinaryIO:
        try:
            f: BinaryIO
            if self.resume is None:
                if self._header is None:
                    raise JournalError(f"{self.path}: a new journal needs its header")
                f = open(self.path, "xb")  # never overwrite another search's journal
                f.write(encode(self._header))
            else:  # cut the torn end and the unfinished step, then go on after the last step
                f = open(self.path, "r+b")
                f.truncate(self.resume.keep_bytes)
                f.seek(self.resume.keep_bytes)
        except FileExistsError:
            raise JournalError(f"--journal {self.path}: already exists; resume it with --resume {self.path} or "
                               "choose another file") from None
        except OSError as exc:
            raise JournalError(f"--journal {self.path}: cannot write the journal there: {exc.strerror or exc}") \
                from None
        return f

    def _write(self, record: dict, sync: bool = False) -> None:
        if self._f is None:
            self._f = self._open()
        try:
            self._f.write(encode(record))
            self._f.flush()
            if sync:
                os.fsync(self._f.fileno())
        except OSError as exc:  # a disk full: the search must not go on unjournaled
            raise JournalError(f"journal {self.path}: cannot write: {exc.strerror or exc}") from None

    def replay(self, team: SearchTeam) -> int:
        """Rebuild the team's belief from the journal (new journal: nothing) and return the step it is at."""
        point = self.resume
        if point is None:
            return 0
        for k, obs in enumerate(point.observations, start=1):
            team.predict()
            made = [team.report(o.sender, o.step, o.pose, o.detected) for o in obs]
            if made != obs:  # the same sequence numbers as first given: the same observations everywhere
                raise JournalError(f"--resume {point.path}: step {k}: replayed observations differ from the journal's")
            ops = point.operator_inputs.get(k, [])
            if [team.operator_input(e.report, now_s=k * team.dt_s) for e in ops] != ops:
                raise JournalError(f"--resume {point.path}: step {k}: replayed operator reports differ from the "
                                   "journal's")
            team.observe(made, now_s=k * team.dt_s)
        self.replayed_sha256 = belief_sha256(team.console.belief)
        if self.replayed_sha256 != point.belief_sha256:
            raise JournalError(f"--resume {point.path}: the belief rebuilt at step {point.step} has sha256 "
                               f"{self.replayed_sha256}, the journal recorded {point.belief_sha256}")
        self.last_step, self.last_sha256 = point.step, point.belief_sha256
        return point.step

    def replay_node(self, node: SearchNode) -> int:
        """Rebuild a single node's belief (``sarplanner node``) as its search loop made it: per step,
        predict, take the step's observations in the order received, apply; then take the
        unfinished step's. Returns the step it is at (0 for a new journal)."""
        point = self.resume
        if point is None:
            return 0
        for k, obs in enumerate(point.observations, start=1):
            node.predict()
            for o in obs:
                node.receive(o)
            for e in point.operator_inputs.get(k, []):
                node.receive(e)
            node.apply_observations()
        self.replayed_sha256 = belief_sha256(node.belief)
        if self.replayed_sha256 != point.belief_sha256:
            raise JournalError(f"--resume {point.path}: the belief rebuilt at step {point.step} has sha256 "
                               f"{self.replayed_sha256}, the journal recorded {point.belief_sha256}")
        for o in point.unfinished:
            node.receive(o)
        self.last_step, self.last_sha256 = point.step, point.belief_sha256
        return point.step

    def started(self, step: int, names: Sequence[str], poses: Sequence[Pose]) -> None:
        self._write({"t": "start", "step": step, "poses": {n: _pose(p) for n, p in zip(names, poses, strict=True)}})

    def observed(self, step: int, observations: Sequence[Observation]) -> None:
        self._write({"t": "obs", "step": step, "obs": [_obs(o) for o in observations]})

    def operated(self, step: int, entries: Sequence[OperatorInput]) -> None:
        self._write({"t": "op", "step": step,
                     "ops": [[e.seq, e.step, report_kind(e.report), report_fields(e.report)] for e in entries]})

    def stepped(self, step: int, belief: Belief, P: float, names: Sequence[str], poses: Sequence[Pose]) -> None:
        self.last_step, self.last_sha256 = step, belief_sha256(belief)
        self._write({"t": "step", "step": step, "P": P, "belief_sha256": self.last_sha256,
                     "poses": {n: _pose(p) for n, p in zip(names, poses, strict=True)}}, sync=True)

    def decided(self, step: int, rates: Sequence[float]) -> None:
        self._write({"t": "decide", "step": step, "rates": [float(u) for u in rates]})

    def ended(self, step: int, detected: bool, interrupted: bool) -> None:
        with contextlib.suppress(JournalError):  # said at the write that failed; the search is over anyway
            self._write({"t": "end", "step": step, "detected": detected, "interrupted": interrupted}, sync=True)

    def close(self) -> None:
        if self._f is not None:
            self._f.close()

    def summary(self) -> dict:
        point = self.resume
        return {"path": str(self.path), "last_step": self.last_step,
                "resumed_from_step": point.step if point else None,
                "resumed_belief_sha256": self.replayed_sha256,
                "torn_lines_dropped": point.torn_lines if point else 0,
                "records_dropped": point.dropped_records if point else 0}
