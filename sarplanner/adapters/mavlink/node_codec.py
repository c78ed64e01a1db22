"""The search nodes' messages on the MAVLink network: four ``TUNNEL`` (id 385) payload types,
siblings of the payload report (sarplanner/wire/payload_format.py, type 0xA5A0), so they
cross ordinary MAVLink routers and radios beside the telemetry.

Nodes are named by their vehicle's MAVLink system id (the mission's vehicle i is system i + 1;
``names`` maps between the two). All little-endian; ``payload_length`` is the used length.

    0xA5A1 NODE_OBSERVATION   <BBBBIIdddd  44 bytes
        version, flags (bit 0: detected), sender sysid, sensor id (the mission's sensor model the
        observation was made with: ``Mission.sensor_wire_ids``, 1.. for the [sensors.NAME] tables
        in file order; 0 only for a codec given no sensor table, meaning "the sender's own sensor"),
        seq, step, east_m, north_m, alt_m, heading_rad (local frame of the mission datum;
        float64 so that every node applies exactly the pose the sender applied)
    0xA5A2 NODE_ADVERT        <BBB + n x <BI   3 + 5n bytes (n <= 25)
        version, advertiser sysid, n, then (sender sysid, contiguous prefix) pairs
    0xA5A3 NODE_REQUEST       <BBBB + n x <BI  4 + 5n bytes (n <= 24)
        version, requester sysid, the sysid asked, n, then (sender sysid, seq) ids

    0xA5A4 NODE_OPERATOR      <BBBBII + body   12 + body bytes
        version, kind (1 sighting, 2 cleared area, 3 datum), origin (``OPERATOR_SYSID`` = 255, the
        operator's input, core/reports.py), n (vertices, 0 unless kind 2), seq, step; then
        sighting <dddd east_m, north_m, sigma_m, reliability (44 bytes);
        cleared  <d pod + n x <ff east_m, north_m (20 + 8n bytes, 3 <= n <= 13: float32 vertices,
                 rounded so by the node that made it too: ``ClearedArea.rounded``);
        datum    <dddd east_m, north_m, sigma_m, weight (44 bytes)

An advert of more than 25 senders is split across several messages. The operator is named in
adverts and requests by ``OPERATOR_SYSID`` (MAVLink's ground-station id; no vehicle has it).

Everything decoded is validated before anything is built from it (``NodeLimits``): coordinates
finite and near the mission's grid, altitudes and headings in range, sequence numbers and steps
within what the mission can produce, counts within the payload, no unknown system or sensor
ids, no trailing bytes. Whatever fails is a ``NodeCodecError``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass

from sarplanner.core.reports import MAX_CERTAINTY, MAX_POLYGON_VERTICES, MAX_SIGMA_M, ClearedArea, Datum, Sighting
from sarplanner.core.vehicle import Pose
from sarplanner.network.observation import MAX_OPERATOR_INPUTS, OPERATOR, Observation, OperatorInput
from sarplanner.network.sync import Advert, Message, Request

OBSERVATION_TYPE, ADVERT_TYPE, REQUEST_TYPE, OPERATOR_TYPE = 0xA5A1, 0xA5A2, 0xA5A3, 0xA5A4
NODE_TYPES = (OBSERVATION_TYPE, ADVERT_TYPE, REQUEST_TYPE, OPERATOR_TYPE)
OPERATOR_SYSID = 255
SIGHTING, CLEARED, DATUM = 1, 2, 3
VERSION = 1
TUNNEL_PAYLOAD_MAX = 128
_OBS = struct.Struct("<BBBBIIdddd")
_PAIR = struct.Struct("<BI")
_OP_HEAD = struct.Struct("<BBBBII")
_OP_FOUR = struct.Struct("<dddd")
_OP_POD = struct.Struct("<d")
_VERTEX = struct.Struct("<ff")
MAX_ADVERT_PAIRS = (TUNNEL_PAYLOAD_MAX - 3) // _PAIR.size
MAX_REQUEST_IDS = (TUNNEL_PAYLOAD_MAX - 4) // _PAIR.size


class NodeCodecError(ValueError):
    """A TUNNEL payload that is not a valid node message."""


@dataclass(frozen=True, slots=True, kw_only=True)
class NodeLimits:
    """What a valid node message may carry (``limits_for_mission`` in node_runtime.py fills it
    from the mission); the defaults only refuse what no mission can mean."""

    max_seq: int = 2**32 - 1
    max_step: int = 2**32 - 1
    east_m: tuple[float, float] = (-1e7, 1e7)
    north_m: tuple[float, float] = (-1e7, 1e7)
    alt_m: tuple[float, float] = (-500.0, 1e5)
    max_abs_heading_rad: float = 8.0 * math.pi


def _check(ok: bool, what: str) -> None:
    if not ok:
        raise NodeCodecError(what)


class NodeCodec:
    """Encode and decode node messages, given the mission's node names in sysid order."""

    def __init__(self, names_by_sysid: Mapping[int, str], limits: NodeLimits | None = None,
                 sensors_by_id: Mapping[int, str] | None = None):
        self.limits = limits or NodeLimits()
        self.name_of = dict(names_by_sysid)
        self.sysid_of = {n: s for s, n in self.name_of.items()}
        if len(self.sysid_of) != len(self.name_of) or not all(1 <= s <= 255 for s in self.name_of):
            raise ValueError("node names and system ids must be unique, ids in 1..255")
        # Without a sensor table an observation's sensor_id is its sender's name, sent as id 0.
        self.sensor_of = dict(sensors_by_id) if sensors_by_id is not None else None
        if OPERATOR in self.sysid_of or OPERATOR_SYSID in self.name_of:
            raise ValueError(f"node name {OPERATOR!r} and system id {OPERATOR_SYSID} are the operator's")
        if self.sensor_of is not None:
            self.sensor_id_of = {n: i for i, n in self.sensor_of.items()}
            if len(self.sensor_id_of) != len(self.sensor_of) or not all(1 <= i <= 255 for i in self.sensor_of):
                raise ValueError("sensor names and ids must be unique, ids in 1..255")

    def _sid(self, name: str) -> int:
        if name == OPERATOR:
            return OPERATOR_SYSID
        try:
            return self.sysid_of[name]
        except KeyError:
            raise NodeCodecError(f"node {name!r} has no system id") from None

    def _name(self, sysid: int) -> str:
        if sysid == OPERATOR_SYSID:
            return OPERATOR
        try:
            return self.name_of[sysid]
        except KeyError:
            raise NodeCodecError(f"system id {sysid} is not a node of this mission") from None

    def _sensor_wire_id(self, obs: Observation) -> int:
        if self.sensor_of is None:
            if obs.sensor_id != obs.sender:
                raise NodeCodecError(f"sensor {obs.sensor_id!r} has no id (this codec has no sensor table)")
            return 0
        try:
            return self.sensor_id_of[obs.sensor_id]
        except KeyError:
            raise NodeCodecError(f"sensor {obs.sensor_id!r} has no id in this mission") from None

    def _sensor_name(self, sensor: int, sender: str) -> str:
        if self.sensor_of is None:
            _check(sensor == 0, f"sensor id {sensor} is not known (this codec has no sensor table)")
            return sender
        try:
            return self.sensor_of[sensor]
        except KeyError:
            raise NodeCodecError(f"sensor id {sensor} is not a sensor of this mission") from None

    def _check_seq(self, seq: int, allow_zero: bool = False, sender: str | None = None) -> None:
        lo = 0 if allow_zero else 1
        top = MAX_OPERATOR_INPUTS if sender == OPERATOR else self.limits.max_seq
        _check(lo <= seq <= top, f"sequence number {seq} outside {lo}..{top}")

    def _check_position(self, e: float, n: float) -> None:
        lim = self.limits
        _check(math.isfinite(e) and math.isfinite(n), f"position not finite: {e}, {n}")
        _check(lim.east_m[0] <= e <= lim.east_m[1] and lim.north_m[0] <= n <= lim.north_m[1],
               f"position ({e:.1f}, {n:.1f}) m is not near the grid")

    def _encode_operator(self, m: OperatorInput) -> bytes:
        r = m.report
        if isinstance(r, ClearedArea):
            head = _OP_HEAD.pack(VERSION, CLEARED, OPERATOR_SYSID, len(r.vertices_east_north_m), m.seq, m.step)
            if ClearedArea.rounded(r.vertices_east_north_m, r.pod) != r:
                raise NodeCodecError("a cleared area's vertices must be float32 (ClearedArea.rounded)")
            return head + _OP_POD.pack(r.pod) + b"".join(_VERTEX.pack(e, n) for e, n in r.vertices_east_north_m)
        kind, last = (SIGHTING, r.reliability) if isinstance(r, Sighting) else (DATUM, r.weight)
        return _OP_HEAD.pack(VERSION, kind, OPERATOR_SYSID, 0, m.seq, m.step) + \
            _OP_FOUR.pack(r.east_m, r.north_m, r.sigma_m, last)

    def _decode_operator(self, data: bytes) -> OperatorInput:
        _check(len(data) >= _OP_HEAD.size, f"truncated operator input: {len(data)} bytes")
        _, kind, origin, count, seq, step = _OP_HEAD.unpack_from(data)
        _check(origin == OPERATOR_SYSID, f"operator input from system id {origin}, not {OPERATOR_SYSID}")
        self._check_seq(seq, sender=OPERATOR)
        _check(1 <= step <= self.limits.max_step, f"step {step} outside 1..{self.limits.max_step}")
        body = len(data) - _OP_HEAD.size
        if kind in (SIGHTING, DATUM):
            _check(count == 0 and body == _OP_FOUR.size, f"operator input kind {kind}: {count} vertices, "
                                                         f"{body} bytes of body, not 0 and {_OP_FOUR.size}")
            e, n, sigma, last = _OP_FOUR.unpack_from(data, _OP_HEAD.size)
            self._check_position(e, n)
            _check(0.0 < sigma <= MAX_SIGMA_M, f"sigma {sigma} m outside (0, {MAX_SIGMA_M:g}]")
            if kind == SIGHTING:
                _check(0.0 <= last <= MAX_CERTAINTY, f"reliability {last} outside 0..{MAX_CERTAINTY}")
                return OperatorInput(sender=OPERATOR, seq=seq, step=step,
                                     report=Sighting(east_m=e, north_m=n, sigma_m=sigma, reliability=last))
            _check(0.0 < last <= 1.0, f"datum weight {last} outside (0, 1]")
            return OperatorInput(sender=OPERATOR, seq=seq, step=step,
                                 report=Datum(east_m=e, north_m=n, sigma_m=sigma, weight=last))
        _check(kind == CLEARED, f"operator input kind {kind} not known")
        _check(3 <= count <= MAX_POLYGON_VERTICES and body == _OP_POD.size + _VERTEX.size * count,
               f"cleared area of {count} vertices in {body} bytes of body (3..{MAX_POLYGON_VERTICES} vertices)")
        (pod,) = _OP_POD.unpack_from(data, _OP_HEAD.size)
        _check(0.0 <= pod <= MAX_CERTAINTY, f"probability of detection {pod} outside 0..{MAX_CERTAINTY}")
        vertices = tuple(_VERTEX.unpack_from(data, _OP_HEAD.size + _OP_POD.size + _VERTEX.size * i)
                         for i in range(count))
        for e, n in vertices:
            self._check_position(e, n)
        return OperatorInput(sender=OPERATOR, seq=seq, step=step,
                             report=ClearedArea(vertices_east_north_m=vertices, pod=pod))

    def _check_pose(self, e: float, n: float, a: float, h: float) -> None:
        lim = self.limits
        _check(all(math.isfinite(v) for v in (e, n, a, h)), f"pose not finite: {e}, {n}, {a}, {h}")
        _check(lim.east_m[0] <= e <= lim.east_m[1] and lim.north_m[0] <= n <= lim.north_m[1],
               f"position ({e:.1f}, {n:.1f}) m is not near the grid")
        _check(lim.alt_m[0] <= a <= lim.alt_m[1], f"altitude {a:.1f} m outside {lim.alt_m[0]:g}..{lim.alt_m[1]:g}")
        _check(abs(h) <= lim.max_abs_heading_rad, f"heading {h:.3g} rad out of range")

    def encode(self, message: Message, to: str | None = None) -> list[tuple[int, bytes]]:
        """(payload_type, payload bytes) for each TUNNEL message that carries this message."""
        if isinstance(message, Observation):
            p = message.pose
            data = _OBS.pack(VERSION, 1 if message.detected else 0, self._sid(message.sender),
                             self._sensor_wire_id(message), message.seq, message.step, p.east_m, p.north_m,
                             p.alt_m, p.heading_rad)
            return [(OBSERVATION_TYPE, data)]
        if isinstance(message, OperatorInput):
            return [(OPERATOR_TYPE, self._encode_operator(message))]
        if isinstance(message, Advert):
            pairs = sorted(message.summary.items())
            out = []
            for i in range(0, max(1, len(pairs)), MAX_ADVERT_PAIRS):
                chunk = pairs[i:i + MAX_ADVERT_PAIRS]
                head = struct.pack("<BBB", VERSION, self._sid(message.sender), len(chunk))
                out.append((ADVERT_TYPE, head + b"".join(_PAIR.pack(self._sid(s), top) for s, top in chunk)))
            return out
        if isinstance(message, Request):
            if to is None:
                raise NodeCodecError("a request is addressed to one node")
            out = []
            ids = list(message.ids)
            for i in range(0, len(ids), MAX_REQUEST_IDS):
                chunk = ids[i:i + MAX_REQUEST_IDS]
                head = struct.pack("<BBBB", VERSION, self._sid(message.sender), self._sid(to), len(chunk))
                out.append((REQUEST_TYPE, head + b"".join(_PAIR.pack(self._sid(s), q) for s, q in chunk)))
            return out
        raise NodeCodecError(f"not a node message: {type(message).__name__}")

    def decode(self, payload_type: int, payload: bytes) -> tuple[Message, str | None]:
        """(message, the node it is addressed to or None for everyone); NodeCodecError if invalid."""
        data = bytes(payload)
        if not data or data[0] != VERSION:
            raise NodeCodecError(f"node message version {data[0] if data else None}, expected {VERSION}")
        try:
            if payload_type == OBSERVATION_TYPE:
                _check(len(data) == _OBS.size, f"truncated or overlong observation: {len(data)} bytes, not {_OBS.size}")
                _, flags, sid, sensor, seq, step, e, n, a, h = _OBS.unpack(data)
                _check(flags <= 1, f"observation flags {flags:#x} not known")
                self._check_seq(seq)
                _check(1 <= step <= self.limits.max_step, f"step {step} outside 1..{self.limits.max_step}")
                self._check_pose(e, n, a, h)
                pose = Pose(east_m=e, north_m=n, alt_m=a, heading_rad=h)
                name = self._name(sid)
                return Observation(sender=name, seq=seq, step=step, pose=pose,
                                   sensor_id=self._sensor_name(sensor, name), detected=bool(flags & 1)), None
            if payload_type == ADVERT_TYPE:
                _, sid, count = struct.unpack_from("<BBB", data)
                _check(count <= MAX_ADVERT_PAIRS and len(data) == 3 + _PAIR.size * count,
                       f"truncated or overlong advert: {count} pairs in {len(data)} bytes")
                pairs = [_PAIR.unpack_from(data, 3 + _PAIR.size * i) for i in range(count)]
                summary = {}
                for s, top in pairs:
                    self._check_seq(top, allow_zero=True, sender=self._name(s))
                    _check(self._name(s) not in summary, f"system id {s} twice in one advert")
                    summary[self._name(s)] = top
                return Advert(sender=self._name(sid), summary=summary), None
            if payload_type == REQUEST_TYPE:
                _, sid, target, count = struct.unpack_from("<BBBB", data)
                _check(count <= MAX_REQUEST_IDS and len(data) == 4 + _PAIR.size * count,
                       f"truncated or overlong request: {count} ids in {len(data)} bytes")
                ids = []
                for s, q in (_PAIR.unpack_from(data, 4 + _PAIR.size * i) for i in range(count)):
                    self._check_seq(q, sender=self._name(s))
                    ids.append((self._name(s), q))
                return Request(sender=self._name(sid), ids=tuple(ids)), self._name(target)
            if payload_type == OPERATOR_TYPE:
                return self._decode_operator(data), None
        except struct.error as exc:
            raise NodeCodecError(f"truncated node message (type {payload_type:#x}, {len(data)} bytes): {exc}") from None
        raise NodeCodecError(f"payload type {payload_type:#x} is not a node message")
