"""The Rerun recorder: record short simulated runs and read the .rrd back without a GUI."""

from __future__ import annotations

import math
import os
import subprocess

import numpy as np
import pyarrow as pa  # noqa: E402  (rerun-sdk depends on it: a missing one is a failure, not a skip)
import pytest
from rerun.chunk import RrdReader  # noqa: E402

from sarplanner.adapters.rerun import RerunRecorder, make_recorder, pdf_to_u8, surface_mesh  # noqa: E402
from sarplanner.core import (  # noqa: E402
    ConstantSpeedVehicle,
    Grid,
    Pose,
    RangeDetectionSensor,
    StationaryMotion,
    gaussian_prior,
)
from sarplanner.events import LogMessage, StepRecorded  # noqa: E402
from sarplanner.planning import GreedyPlanner, Platform  # noqa: E402
from sarplanner.sim import Scenario, simulate  # noqa: E402

STEPS = 20
ENTITIES = {
    "/world", "/world/area", "/world/pdf", "/world/pdf_surface", "/world/vehicles", "/world/vehicles/trails",
    "/map/enu", "/map/enu/pdf", "/map/enu/vehicles", "/map/enu/vehicles/trails",
    "/metrics/detection/P_k", "/metrics/detection/detected", "/metrics/step", "/metrics/entropy", "/events",
}


def small_scenario(steps: int = STEPS, truth: tuple[float, float] | None = None) -> Scenario:
    """Fig. 7 shrunk: two vehicles side by side 1.25 km south of a 500 m Gaussian, heading north."""
    grid = Grid.centered(center_east_m=0, center_north_m=0, width_m=4000, height_m=3600, cell_m=40)
    vehicle = ConstantSpeedVehicle(speed_m_s=50, max_turn_rate_rad_s=1.1607)
    sensor = RangeDetectionSensor()
    return Scenario(
        name="test-fig7", grid=grid, prior=gaussian_prior(grid, east_m=0, north_m=0, sigma_m=500),
        motion=StationaryMotion(), dt_s=1.0, steps=steps,
        platforms=tuple(Platform(name=f"uav{i}", vehicle=vehicle, sensor=sensor) for i in range(2)),
        start_poses=(Pose(east_m=-50, north_m=-1250, heading_rad=math.pi / 2, alt_m=250),
                     Pose(east_m=50, north_m=-1250, heading_rad=math.pi / 2, alt_m=250)),
        truth_east_north_m=truth)


def entity_table(store, entity: str, *, static: bool = False):
    tables = [pa.Table.from_batches([ch.to_record_batch()]) for ch in store.stream()
              if ch.entity_path == entity and ch.is_static == static]
    assert tables, f"no {'static' if static else 'temporal'} chunk for {entity}"
    t = pa.concat_tables(tables, promote_options="default")
    return t.sort_by("step") if "step" in t.column_names else t


def scalars(store, entity: str) -> tuple[list[int], np.ndarray]:
    t = entity_table(store, entity)
    return t.column("step").to_pylist(), np.array([r[0] for r in t.column("Scalars:scalars").to_pylist()])


def rerun_bin() -> str:
    import rerun_cli

    return os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One expected-mode run, recorded with a LogMessage injected at step 5."""
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    with make_recorder(rrd_path=str(path), recording_id="test-run") as rec:
        assert isinstance(rec, RerunRecorder)

        def sink(event):
            rec(event)
            if isinstance(event, StepRecorded) and event.step == 5:
                rec(LogMessage(time_s=event.time_s, level="warning", text="uav1 failsafe: test"))

        result = simulate(small_scenario(), lambda: GreedyPlanner(), on_event=sink)
    return path, result


def test_recording_holds_the_expected_entities_and_timelines(recorded):
    path, _ = recorded
    reader = RrdReader(path)
    assert [r.recording_id for r in reader.recordings()] == ["test-run"]
    assert len(reader.blueprints()) == 1  # the default blueprint travels with the recording
    schema = reader.store().schema()
    assert set(schema.entity_paths()) == ENTITIES
    assert {c.name for c in schema.index_columns()} == {"step", "time"}


def test_recorded_statistics_equal_the_simulators(recorded):
    path, result = recorded
    store = RrdReader(path).store()
    steps, P = scalars(store, "/metrics/detection/P_k")
    assert steps == list(range(1, STEPS + 1)) and result.steps == STEPS
    np.testing.assert_allclose(P, result.stats.P, rtol=0, atol=1e-12)
    t = entity_table(store, "/metrics/step")
    per_step = np.array(t.column("Scalars:scalars").to_pylist())
    assert per_step.shape == (STEPS, 4)  # 1 - q_k, p_k, uav0, uav1
    np.testing.assert_allclose(per_step[:, 0], 1.0 - np.asarray(result.stats.q), atol=1e-12)
    np.testing.assert_allclose(per_step[:, 1], result.stats.p, atol=1e-12)
    contrib = per_step[:, 2:]
    assert (contrib >= 0).all() and (contrib <= 1).all() and (contrib.sum(axis=1) > 0).all()
    names = entity_table(store, "/metrics/step", static=True).column("SeriesLines:names").to_pylist()
    assert names == [["1 - q_k", "p_k", "uav0: 1 - q_k^i", "uav1: 1 - q_k^i"]]
    times = t.column("time").cast(pa.int64()).to_pylist()
    assert times == [k * 1_000_000_000 for k in range(1, STEPS + 1)]  # t = k dt, ns


def test_pdf_images_have_the_grid_shape_and_match_the_final_belief(recorded):
    path, result = recorded
    store = RrdReader(path).store()
    grid = result.final_belief.grid
    img = entity_table(store, "/map/enu/pdf")
    assert img.column("step").to_pylist() == list(range(0, STEPS + 1))  # the prior is step 0
    static = entity_table(store, "/map/enu/pdf", static=True)
    fmt = static.column("DepthImage:format").to_pylist()[0][0]
    assert static.column("DepthImage:colormap").to_pylist() != [None]
    assert (fmt["height"], fmt["width"]) == grid.shape == (90, 100)
    last = np.frombuffer(bytes(img.column("DepthImage:buffer").to_pylist()[-1][0]), np.uint8)
    np.testing.assert_array_equal(last.reshape(grid.shape), pdf_to_u8(result.final_belief.pdf))
    gm = entity_table(store, "/world/pdf")
    data = np.frombuffer(bytes(gm.column("GridMap:data").to_pylist()[-1][0]), np.uint8)
    np.testing.assert_array_equal(data.reshape(grid.shape)[::-1], pdf_to_u8(result.final_belief.pdf))
    mesh = entity_table(store, "/world/pdf_surface")
    assert mesh.column("step").to_pylist() == list(range(0, STEPS + 1))
    verts = np.frombuffer(bytes(np.asarray(mesh.column("Mesh3D:vertex_positions").to_pylist()[-1], np.float32)),
                          np.float32).reshape(-1, 3)
    positions, _, triangles = surface_mesh(result.final_belief.pdf, grid)
    assert len(verts) == 45 * 50  # the 100 x 90 grid averaged in 2 x 2 blocks (at most 64 per side)
    np.testing.assert_array_equal(verts, positions)
    assert verts[:, 2].max() == pytest.approx(0.1 * 4000)  # the peak at 10 % of the span
    tris = entity_table(store, "/world/pdf_surface", static=True).column("Mesh3D:triangle_indices").to_pylist()[0]
    assert len(tris) == len(triangles) == 2 * 44 * 49
    _, entropy = scalars(store, "/metrics/entropy")
    assert len(entropy) == STEPS + 1
    assert entropy[-1] == pytest.approx(result.final_belief.entropy_nats())
    assert entropy[-1] < entropy[0]  # negative observations sharpen the PDF


def test_vehicles_and_trails_are_logged_every_step(recorded):
    path, result = recorded
    store = RrdReader(path).store()
    pos = entity_table(store, "/world/vehicles")
    pos = pos.filter(pos.column("Points3D:positions").is_valid())
    assert pos.column("step").to_pylist() == list(range(1, STEPS + 1))
    final = np.array(pos.column("Points3D:positions").to_pylist()[-1])
    expected = [[p[-1].east_m, p[-1].north_m, p[-1].alt_m] for p in result.trajectories.values()]
    np.testing.assert_allclose(final, expected, atol=1e-3)  # float32 in the recording
    headings = np.array(pos.column("Arrows3D:vectors").to_pylist()[-1])
    final_heading = [p[-1].heading_rad for p in result.trajectories.values()]
    np.testing.assert_allclose(np.arctan2(headings[:, 1], headings[:, 0]), final_heading, atol=1e-4)
    trails = entity_table(store, "/world/vehicles/trails")
    strips = [s for s in trails.column("LineStrips3D:strips").to_pylist() if s is not None]
    assert len(strips) == STEPS and all(len(s) == 2 and len(s[0]) == 2 for s in strips)  # O(1) segments
    styled = entity_table(store, "/world/vehicles")
    labels = [x for x in styled.column("Points3D:labels").to_pylist() if x is not None]
    assert labels == [["uav0", "uav1"]]  # styling is logged once, not every step


def test_event_log_has_start_message_and_end(recorded):
    path, _ = recorded
    texts = entity_table(RrdReader(path).store(), "/events").column("TextLog:text").to_pylist()
    texts = [t[0] for t in texts]
    assert texts[0].startswith("search started") and texts[-1].startswith("search ended")
    assert "uav1 failsafe: test" in texts


def test_rrd_verify_passes(recorded):
    path, _ = recorded
    out = subprocess.run([rerun_bin(), "rrd", "verify", str(path)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "verified without error" in out.stdout + out.stderr


def test_truth_and_detection_are_recorded(tmp_path):
    path = tmp_path / "truth.rrd"
    with make_recorder(rrd_path=str(path)) as rec:
        result = simulate(small_scenario(truth=(0.0, -900.0)), lambda: GreedyPlanner(), mode="truth",
                          seed=1, on_event=rec)
    assert result.detected
    store = RrdReader(path).store()
    assert {"/world/truth", "/map/enu/truth", "/world/detection", "/map/enu/detection"} <= set(
        store.schema().entity_paths())
    truth = entity_table(store, "/world/truth").column("Points3D:positions").to_pylist()
    np.testing.assert_allclose(truth[0][0], [0.0, -900.0, 0.0])
    det = entity_table(store, "/world/detection")
    assert det.column("step").to_pylist() == [result.detection_step]
    _, marker = scalars(store, "/metrics/detection/detected")
    assert marker[0] == pytest.approx(result.stats.P[-1])
    texts = [t[0] for t in entity_table(store, "/events").column("TextLog:text").to_pylist()]
    assert any(t.startswith(f"target detected by {result.detected_by}") for t in texts)


def test_pdf_every_decimates_pdf_and_entropy_but_keeps_the_final_step(tmp_path):
    path = tmp_path / "decimated.rrd"
    with make_recorder(rrd_path=str(path), pdf_every=5) as rec:
        simulate(small_scenario(steps=18), lambda: GreedyPlanner(), on_event=rec)
    store = RrdReader(path).store()
    for entity in ("/map/enu/pdf", "/world/pdf", "/metrics/entropy"):
        assert entity_table(store, entity).column("step").to_pylist() == [0, 5, 10, 15, 18]
    assert scalars(store, "/metrics/detection/P_k")[0] == list(range(1, 19))


def test_log_scale_and_u8_conversion():
    pdf = np.array([[0.0, 1e-6], [1e-3, 2e-3]])
    np.testing.assert_array_equal(pdf_to_u8(pdf), [[0, 0], [128, 255]])
    log = pdf_to_u8(pdf, "log")
    assert log[1, 1] == 255 and log[0, 0] == 0 and 0 < log[0, 1] < log[1, 0] < 255
    assert not pdf_to_u8(np.zeros((3, 4))).any()


def test_bad_options_are_refused(tmp_path):
    with pytest.raises(ValueError, match="sink"):
        RerunRecorder()
    with pytest.raises(ValueError, match="pdf_every"):
        make_recorder(rrd_path=str(tmp_path / "x.rrd"), pdf_every=0)
    with pytest.raises(ValueError, match="pdf_scale"):
        RerunRecorder(rrd_path=str(tmp_path / "x.rrd"), pdf_scale="cubic")


def test_close_is_idempotent_and_events_after_close_are_ignored(tmp_path):
    path = tmp_path / "closed.rrd"
    rec = make_recorder(rrd_path=str(path))
    rec.close()
    rec(LogMessage(time_s=0.0, level="info", text="late"))
    rec.close()
    assert path.exists()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_web_hosts_the_viewer_on_loopback_and_close_stops_it(tmp_path):
    import socket
    import urllib.request

    grpc_port, web_port = _free_port(), _free_port()
    rec = make_recorder(serve_web=True, rrd_path=str(tmp_path / "web.rrd"), grpc_port=grpc_port,
                        web_port=web_port)
    try:
        assert rec.url == (f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A"
                           f"{grpc_port}%2Fproxy")
        simulate(small_scenario(steps=3), lambda: GreedyPlanner(), on_event=rec)
        with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=10) as page:
            assert page.status == 200
    finally:
        rec.close()
    for port in (grpc_port, web_port):
        with pytest.raises(OSError), socket.create_connection(("127.0.0.1", port), timeout=1):
            pass
    assert RrdReader(tmp_path / "web.rrd").recordings()


def test_refused_frames_are_a_time_series_per_link_and_reason(tmp_path):
    from sarplanner.events import FramesRefused

    path = tmp_path / "refused.rrd"
    with make_recorder(rrd_path=str(path)) as rec:
        def sink(event):
            rec(event)
            if isinstance(event, StepRecorded) and event.step in (3, 6):  # running totals, as the service emits
                rec(FramesRefused(time_s=event.time_s, link="uav 1/x", counts={"unsigned": 2 * event.step,
                                                                                "other_address": 1}))
        simulate(small_scenario(8), lambda: GreedyPlanner(), on_event=sink)
    store = RrdReader(path).store()
    steps, unsigned = scalars(store, "/metrics/refused_frames/uav_1_x/unsigned")
    assert steps == [3, 6] and unsigned.tolist() == [6.0, 12.0]
    assert scalars(store, "/metrics/refused_frames/uav_1_x/other_address")[1].tolist() == [1.0, 1.0]


def test_the_service_emits_each_links_refused_frames_and_nothing_for_a_clean_link():
    import types

    from sarplanner.events import FramesRefused
    from sarplanner.service.flights import emit_refused

    flights = [types.SimpleNamespace(name="uav1", link=types.SimpleNamespace(rejected_frames={"unsigned": 4, "x": 0})),
               types.SimpleNamespace(name="uav2", link=types.SimpleNamespace(rejected_frames={})),
               types.SimpleNamespace(name="uav3", link=object())]
    out = []
    emit_refused(flights, out.append, 12.0)
    assert out == [FramesRefused(time_s=12.0, link="uav1", counts={"unsigned": 4})]
