"""Fuzz every decoder that reads the network with hostile MAVLink frames; print JSON; exit 1 on
any crash.

    python bench/fuzz_frames.py [--frames 1000000] [--seed 0] [--workers 1]

``--workers N`` splits the frames over N processes (seeds seed*1000 + i), summing their counts.

Each of ``--frames`` inputs (sarplanner.adapters.mavlink.fuzzing: genuine frames of the kinds the
planner reads, signed or not, intact, bit-flipped, cut, extended, spliced or noise) goes through:

* ``stream_parser`` / ``datagram_parser``: the frame parser of every link (wire/mavlink_frames.FrameParser),
  fed as a TCP byte stream in random chunks and as one datagram per frame;
* ``vehicle_link``: the vehicle link's frame-in point, every message the stream parser produced;
* ``node_receive``: a node's whole receive path (UdpPeers.receive_datagram: parse, signature,
  replay, source, codec, validation, rate, inbox), one datagram per frame, with a fresh frame
  signed by the team every tenth time so that some get past the signature;
* ``node_codec`` / ``payload_report``: the TUNNEL payload decoders on the payload bytes of every
  frame (whatever its message id), as each node payload type and as the payload report.

A crash is an exception that escapes a decoder other than its declared error (NodeCodecError,
ObservationFormatError). Garbage is counted, never printed; the first crashes are summarised
(type, message, where).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sarplanner.adapters.mavlink.fuzzing import FrameMaker  # noqa: E402
from sarplanner.adapters.mavlink.node_codec import NODE_TYPES, NodeCodec, NodeCodecError, NodeLimits  # noqa: E402
from sarplanner.adapters.mavlink.peers import InputLimits, UdpPeers  # noqa: E402
from sarplanner.wire import payload_format as pf  # noqa: E402
from sarplanner.wire.mavlink_frames import FrameParser  # noqa: E402

KEY = bytes(range(32))
NAMES = {1: "uav1", 2: "uav2", 3: "uav3"}
LIMITS = NodeLimits(max_seq=3616, max_step=3600, east_m=(-6000.0, 6000.0), north_m=(-6000.0, 6000.0),
                    alt_m=(-100.0, 10_000.0))


def vehicle_frame_in():
    """The vehicle link's frame-in point: a function taking one parsed message."""
    from sarplanner.adapters.mavlink.link import PymavlinkVehicle

    # not opened (no socket, no threads); bound to system 1 by its first autopilot heartbeat, so the
    # frames of system 1 (a fifth of them) reach the protocol state and the payload decoder
    link = PymavlinkVehicle("udpin:127.0.0.1:14540", name="fuzz", sysid=1)
    if hasattr(link, "receive_frame"):
        return link, lambda msg: link.receive_frame(msg, ("127.0.0.1", 14540))
    return link, link._handle


class Stats:
    def __init__(self) -> None:
        self.inputs: Counter[str] = Counter()
        self.crashes: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        self.examples: list[dict] = []

    def run(self, decoder: str, fn, *args, expected: tuple[type[BaseException], ...] = ()):
        self.inputs[decoder] += 1
        try:
            return fn(*args)
        except expected:
            self.refused[decoder] += 1
        except Exception as exc:  # noqa: BLE001 - what we are here to find
            self.crashes[decoder] += 1
            if len(self.examples) < 10:
                where = traceback.extract_tb(exc.__traceback__)[-1]
                self.examples.append({"decoder": decoder, "error": f"{type(exc).__name__}: {exc}"[:300],
                                      "at": f"{Path(where.filename).name}:{where.lineno}"})
        return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    t0 = time.perf_counter()
    if args.workers <= 1:
        out = fuzz(args.frames, args.seed)
    else:
        from concurrent.futures import ProcessPoolExecutor

        shares = [args.frames // args.workers + (i < args.frames % args.workers) for i in range(args.workers)]
        with ProcessPoolExecutor(args.workers) as pool:
            out = combine(list(pool.map(fuzz, shares, [args.seed * 1000 + i for i in range(args.workers)])))
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    out["workers"] = args.workers
    print(json.dumps(out, indent=1))
    return 1 if out["crashes"] else 0


def combine(parts: list[dict]) -> dict:
    """Sum the counts of several runs."""
    def add(a, b):
        if a is None or b is None:
            return b if a is None else a
        if isinstance(a, dict):
            return {k: add(a.get(k), b.get(k)) for k in {**a, **b}}
        return a + b

    out = {"frames": 0, "seeds": [p["seed"] for p in parts], "crashes": 0, "decoders": {}, "mutations": {},
           "garbage_counted": {}, "crash_examples": []}
    for p in parts:
        for key in ("frames", "crashes", "decoders", "mutations", "garbage_counted"):
            out[key] = add(out[key], p[key])
        out["crash_examples"] += p["crash_examples"][:10 - len(out["crash_examples"])]
    return out


def fuzz(frames: int, seed: int) -> dict:
    maker = FrameMaker(KEY, seed=seed, pool=5000)
    codec = NodeCodec(NAMES, LIMITS)
    stream, datagram = FrameParser(), FrameParser()
    link, frame_in = vehicle_frame_in()
    stats = Stats()
    mutations: Counter[str] = Counter()
    tunnel_payloads = 0
    # the rate limit and inbox are exercised by the security tests; here every frame should be looked at
    with UdpPeers("uav1", codec, "127.0.0.1:0", [], key=KEY,
                  limits=InputLimits(rate_per_s=1e9, burst=1e9, inbox=1 << 20)) as node:
        for i in range(frames):
            how, data = maker.hostile(maker.genuine() if i % 10 == 0 else None)
            mutations[how] += 1
            cut = int(maker.rng.integers(0, len(data) + 1))
            msgs = (stats.run("stream_parser", stream.feed, data[:cut], False) or []) + \
                   (stats.run("stream_parser", stream.feed, data[cut:], False) or [])
            stats.run("datagram_parser", datagram.feed, data, True)
            for msg in msgs:
                stats.run("vehicle_link", frame_in, msg)
                if msg.get_type() == "TUNNEL":
                    tunnel_payloads += 1
            stats.run("node_receive", node.receive_datagram, data, ("127.0.0.1", 14600))
            payload = data[10:138]
            ptype = NODE_TYPES[i % len(NODE_TYPES)]
            stats.run("node_codec", codec.decode, ptype, payload[: int(maker.rng.integers(0, 129))],
                      expected=(NodeCodecError,))
            stats.run("payload_report", pf.decode, pf.OBSERVATION_PAYLOAD_TYPE, int(maker.rng.integers(0, 256)),
                      payload, expected=(pf.ObservationFormatError,))
            for msg in msgs:
                if msg.get_type() == "TUNNEL":
                    stats.run("node_codec", codec.decode, msg.payload_type, bytes(msg.payload[:msg.payload_length]),
                              expected=(NodeCodecError,))
                    stats.run("payload_report", pf.decode, msg.payload_type, msg.payload_length, msg.payload,
                              expected=(pf.ObservationFormatError,))
            if i % 1000 == 0:
                node.poll()
                stats.run("vehicle_link", _drain, link)
        counters = node.counters()
    return {
        "frames": frames, "seed": seed,
        "crashes": sum(stats.crashes.values()),
        "decoders": {d: {"inputs": stats.inputs[d], "crashes": stats.crashes[d], "refused": stats.refused[d]}
                     for d in sorted(stats.inputs)},
        "mutations": dict(mutations),
        "garbage_counted": {
            "stream_parser_bad_frames": stream.bad_frames, "datagram_parser_bad_frames": datagram.bad_frames,
            "node_rejected_frames": {k: v for k, v in counters["rejected_frames"].items() if v},
            "node_messages_accepted": counters["messages_received"],
            "vehicle_link": _link_counts(link), "tunnel_frames_parsed": tunnel_payloads,
        },
        "crash_examples": stats.examples,
    }


def _drain(link) -> None:
    try:
        link.drain_payload()
    except Exception as exc:  # noqa: BLE001
        if type(exc).__name__ != "VehicleError":
            raise


def _link_counts(link) -> dict:
    return {k: v for k, v in ((k, getattr(link, k, None)) for k in
                              ("bad_frames_dropped", "handler_errors", "rejected_frames", "payload_rejected"))
            if v is not None}


if __name__ == "__main__":
    raise SystemExit(main())
