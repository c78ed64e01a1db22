"""One search node per OS process (``sarplanner node``) over real UDP MAVLink on loopback.

The bundled fake fleet flies three copters in this process; three node subprocesses, one per
vehicle, exchange observations with each other through lossy links (30 % loss, 0-1 s delay,
5 % duplicates, injected on send). After the links quiet down every node must hold every
observation any node made (none lost, none applied twice) and a belief bit-identical to the
others' and to a centralised belief rebuilt here from the union of the observations.

Meanwhile an attacker on loopback without the team's key (issue 10) sends every node forged
observations as uav2 (one a detection, one with east_m = NaN), adverts claiming uav2 with seq
0xFFFFFFFF and replays of nothing it could sign: the nodes count and refuse all of it.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sarplanner.adapters.mavlink.node_codec import NodeCodec
from sarplanner.adapters.mavlink.peers import node_mavlink, tunnel_frames
from sarplanner.core.vehicle import Pose
from sarplanner.mission import load_mission
from sarplanner.network import Advert, Observation
from sarplanner.service.bundled import bundled_fleet
from sarplanner.service.node_runtime import belief_digest, node_for, observation_from_json
from sitl.fleet import PortLayout

ROOT = Path(__file__).resolve().parents[2]
LOSSY = "lossy:loss=0.3,delay_s=0-1,dup=0.05"
STEPS = 30
# The fleet flies in this process, the nodes in theirs: nothing paces one by the other. At 10x a node
# starved for 0.1 s of wall time (two busy loops beside the suite) missed PX4's 1 s offboard timeout.
SPEEDUP = 4.0

MISSION = """
[mission]
name = "three-copter-nodes"
duration_s = {steps}
dt_s = 1.0
planner = "{planner}"
seed = 0

[datum]
lat_deg = 50.42
lon_deg = -6.37
alt_m = 0.0

[grid]
center_east_m = 0.0
center_north_m = 0.0
width_m = 1000.0
height_m = 1000.0
cell_m = 10.0

[prior]
kind = "gaussian"
east_m = 0.0
north_m = 0.0
sigma_m = 150.0

{motion}

[sensors.camera]
p_std = 0.8
d_std_m = 60.0
alpha_per_m = 0.0166667
alpha_std_per_m = 0.0166667

[planner_options.greedy]
n_candidates = 11

[planner_options.horizon]
n_pieces = 6
budget_fraction = 0.1
"""

VEHICLE = """
[[vehicles]]
name = "uav{i}"
speed_m_s = 12.0
max_turn_rate_rad_s = 0.5
alt_m = 60.0
sensor = "camera"
start_east_m = {east}
start_north_m = -300.0
start_heading_deg = 0.0
autopilot = "px4"
airframe = "copter"
"""

STATIONARY = '[motion]\nkind = "stationary"'
# A slow drift (about 2 m/s); the nodes keep 60 steps of checkpoints, well beyond the 0-1 s wall
# delay (4 steps at SPEEDUP) and the spread of the nodes' start times.
DRIFTING = ('[motion]\nkind = "wind_drift"\na = 4.0\nb = 5.0\nv_max_m_s = 6.0\nmean_direction_deg = 45.0\n'
            'sigma_direction_deg = 45.0\ndrift_factor = 0.5')


def write_mission(path: Path, motion: str, planner: str = "greedy") -> Path:
    text = MISSION.format(steps=STEPS, motion=motion, planner=planner) + "".join(
        VEHICLE.format(i=i + 1, east=-60.0 + 60.0 * i) for i in range(3))
    path.write_text(text, encoding="utf-8")
    return path


def free_udp_ports(n: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def free_udp_base(n: int) -> int:
    """A base port with n consecutive free UDP ports (the fake PX4 vehicle i sends to base + i)."""
    for _ in range(50):
        base = free_udp_ports(1)[0]
        if base + n >= 65535:
            continue
        socks = []
        try:
            for i in range(n):
                socks.append(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
                socks[-1].bind(("127.0.0.1", base + i))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP ports")


ATTACK_ROUNDS = 20


def attack(ports: list[int], names: list[str], stop: threading.Event) -> int:
    """Forged traffic at every node until stopped, unsigned and signed with a wrong key; returns
    the frames sent."""
    codec = NodeCodec({i + 1: n for i, n in enumerate(names)})
    unsigned, wrong_key = node_mavlink(2), node_mavlink(2, bytes(32))
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        for n in range(1_000_000):
            if stop.is_set():
                break
            seq = n % ATTACK_ROUNDS + 1
            east = float("nan") if seq == 2 else 0.0
            forged = [Observation(sender="uav2", seq=seq, step=seq, sensor_id="uav2", detected=seq == 1,
                                  pose=Pose(east_m=east, north_m=0.0, alt_m=60.0, heading_rad=0.0)),
                      Advert(sender="uav2", summary={"uav2": 0xFFFFFFFF})]
            for mav in (unsigned, wrong_key):
                for message in forged:
                    for frame in tunnel_frames(codec, mav, message):
                        for port in ports:
                            sock.sendto(frame, ("127.0.0.1", port))
                            sent += 1
            stop.wait(0.2)
    return sent


def run_nodes(tmp_path: Path, motion: str, planner: str = "greedy") -> tuple[object, list[dict]]:
    mission_path = write_mission(tmp_path / "mission.toml", motion, planner)
    (tmp_path / "mission.key").write_bytes(os.urandom(32))  # the team key, found beside the mission
    m = load_mission(mission_path)
    names = [v.name for v in m.vehicles]
    bundled = bundled_fleet(m, speedup=SPEEDUP, payload=False, ports=PortLayout.free(api_base=free_udp_base(3)))
    fleet = bundled.fleet.start()
    ports = free_udp_ports(3)
    procs: list[subprocess.Popen] = []
    try:
        for i, (name, endpoint) in enumerate(zip(names, fleet.endpoints(), strict=True)):
            peers = [a for p in ports if p != ports[i] for a in ("--peers", f"127.0.0.1:{p}")]
            cmd = [sys.executable, "-m", "sarplanner.cli", "node", "--mission", str(mission_path), "--vehicle", name,
                   "--connect", endpoint.pymavlink_url, "--listen", f"127.0.0.1:{ports[i]}", *peers,
                   "--network", LOSSY, "--mode", "expected", "--seed", str(i), "--quiet-s", "2",
                   "--max-quiet-s", "40", "--state-out", str(tmp_path / f"{name}.json"), "--speedup", str(SPEEDUP)]
            procs.append(subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                          start_new_session=True))
        stop = threading.Event()
        attacker = threading.Thread(target=lambda: sent.append(attack(ports, names, stop)), daemon=True)
        sent: list[int] = []
        attacker.start()
        deadline = time.monotonic() + 100.0
        for p in procs:
            try:
                _, errs = p.communicate(timeout=max(1.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired as exc:
                raise AssertionError(f"a node did not finish: {(exc.stderr or b'')[-3000:]!r}") from None
            assert p.returncode == 0, errs[-3000:]
            assert "Traceback" not in errs
        stop.set()
        attacker.join()
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            for stream in (p.stdout, p.stderr):
                stream.close()
        fleet.stop()
    states = [json.loads((tmp_path / f"{n}.json").read_text()) for n in names]
    for s in states:
        s["attack_frames_sent"] = sent[0]
    return m, states


@pytest.mark.slow
@pytest.mark.parametrize(("motion", "planner"), [(STATIONARY, "greedy"), (DRIFTING, "greedy"), (STATIONARY, "horizon")],
                         ids=["stationary", "drifting", "stationary-horizon"])
def test_three_node_processes_over_lossy_udp_converge_bit_identically(tmp_path, motion, planner):
    # horizon: each node plans the team on its own belief within its wall budget (a fraction of
    # dt_s / --speedup) and flies its own piece
    m, states = run_nodes(tmp_path, motion, planner)
    names = [v.name for v in m.vehicles]
    assert all(s["planner"] == planner for s in states)

    # Every node searched the whole horizon in expected mode, flying guided, and went home.
    for name, s in zip(names, states, strict=True):
        assert s["node"] == name and s["steps"] == STEPS and s["made"] == STEPS and s["error"] is None
        assert s["flew_guided"] and s["final_mode"] == "RTL" and s["agreed"]
    # The faults happened on the real sockets.
    bw = [s["bandwidth"]["total"] for s in states]
    assert sum(b["dropped"] for b in bw) > 0 and sum(b["duplicated"] for b in bw) > 0
    assert all(b["bytes_sent"] > 0 and b["bytes_received"] > 0 for b in bw)
    assert all(s["bandwidth"]["search"]["messages_sent"] >= 2 * STEPS for s in states)  # observation + advert
    assert sum(s["refilters"] for s in states) > 0  # observations did come late and were re-filtered

    # No loss: every node holds every observation any node made; none twice; none too late.
    made = set()
    for name, s in zip(names, states, strict=True):
        made |= {tuple(i) for i in s["observation_ids"] if i[0] == name}
    assert len(made) == 3 * STEPS
    for s in states:
        ids = [tuple(i) for i in s["observation_ids"]]
        assert len(ids) == len(set(ids)) and set(ids) == made
        assert s["too_late"] == []
    assert sum(s["duplicates_ignored"] for s in states) > 0  # duplicates arrived and were ignored by id

    # Bit-identical beliefs, equal to the centralised one rebuilt from the union of the observations.
    assert len({(s["belief_sha256"], s["outside_mass"]) for s in states}) == 1
    central = node_for(m, "central")
    by_id = {}
    for s in states:
        for d in s["observations"]:
            o = observation_from_json(d)
            assert by_id.setdefault(o.id, o) == o  # every node holds exactly the sender's values
    for o in by_id.values():
        central.receive(o)
    for _ in range(STEPS):
        central.apply_observations()
    assert belief_digest(central.belief) == states[0]["belief_sha256"]
    assert central.belief.outside_mass == states[0]["outside_mass"]
    assert all(s["q_history"] == central.q_history for s in states)

    # The attack was refused and counted: every forged frame that reached a node while it listened
    # is unsigned or badly signed; none of uav2's observations is the attacker's (pose east 0, north 0).
    assert states[0]["attack_frames_sent"] > 0
    for s in states:
        r = s["rejected_frames"]
        assert r["unsigned"] > 0 and r["bad_signature"] > 0
        assert r["unsigned"] + r["bad_signature"] <= s["attack_frames_sent"] // 3
        assert not any(d["sender"] == "uav2" and d["east_m"] == 0.0 and d["north_m"] == 0.0
                       for d in s["observations"])
