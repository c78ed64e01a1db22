"""The geofence in what a search writes: the shipped no-fly mission flown clear of its zone, its
QGroundControl .plan files read back with json, and its Rerun recording read back with rerun."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader
from test_geofence_property import violations

from sarplanner.adapters.export import export_all
from sarplanner.adapters.rerun import make_recorder
from sarplanner.mission import load_mission
from sarplanner.sim import simulate

MISSION = Path(__file__).resolve().parents[2] / "missions" / "demo-no-fly.toml"


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    m = load_mission(MISSION)
    m = dataclasses.replace(m, duration_s=40.0)
    out = tmp_path_factory.mktemp("fenced")
    with make_recorder(rrd_path=str(out / "run.rrd"), recording_id="fenced") as rec:
        r = simulate(m.scenario(), m.make_planner, on_event=rec)
    return m, r, out


def test_the_no_fly_demo_loads_a_fence_and_a_zone_and_flies_clear_of_them(flown):
    m, r, _ = flown
    f = m.geofence
    assert f is not None and f.inclusion is not None and len(f.no_fly) == 1 and f.margin_m == 20.0
    assert f.names == ("the no-fly zone geofence.no_fly[0] ('wind farm')",)
    # the zone lies over the prior: about a fifth of its mass is inside it
    g = m.grid
    e, n = np.meshgrid(g.centers_east(), g.centers_north())
    inside = f.clearance_m(e.ravel(), n.ravel()).reshape(g.shape) < 0
    assert 0.1 < float(m.prior.pdf[inside].sum()) < 0.5
    assert violations(m.scenario(), r, f) == 0


def _local(m, lat, lon):
    e, n, _ = m.datum.to_local(lat, lon)
    return float(e), float(n)


def _same_ring(got, want):
    """Equal polygons up to the starting vertex and the winding."""
    got, want = np.asarray(got), np.asarray(want)
    for ring in (want, want[::-1]):
        for shift in range(len(ring)):
            if np.allclose(got, np.roll(ring, shift, axis=0), atol=0.05):
                return True
    return False


def test_the_plan_files_carry_the_geofence_and_the_no_fly_zone(flown):
    m, r, out = flown
    paths = export_all(m, r, out / "export", next_steps=4)
    f = m.geofence
    for v in m.vehicles:
        plan = json.loads(Path(paths[f"plan:{v.name}"]).read_text(encoding="utf-8"))
        polygons = plan["geoFence"]["polygons"]
        assert [p["inclusion"] for p in polygons] == [True, False]
        rings = [[_local(m, lat, lon) for lat, lon in p["polygon"]] for p in polygons]
        assert _same_ring(rings[0], f.inclusion) and _same_ring(rings[1], f.no_fly[0])
        for ring in rings:  # clockwise, as the format asks
            area2 = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(ring, ring[1:] + ring[:1], strict=True))
            assert area2 < 0
        # the no-fly zone was written in lat/lon in the mission: the .plan gives back those numbers
        lat_lon = np.array(polygons[1]["polygon"])
        assert lat_lon[:, 0].min() == pytest.approx(50.418921, abs=1e-6)
        assert lat_lon[:, 1].max() == pytest.approx(-6.366341, abs=1e-6)


def test_the_recording_draws_the_geofence_and_the_no_fly_zone(flown):
    m, _, out = flown
    store = RrdReader(out / "run.rrd").store()
    f = m.geofence
    for entity, want in (("/map/enu/geofence", [f.inclusion]), ("/map/enu/no_fly", list(f.no_fly))):
        chunks = [pa.Table.from_batches([ch.to_record_batch()]) for ch in store.stream()
                  if ch.entity_path == entity and ch.is_static]
        assert chunks, entity
        strips = chunks[0].column("LineStrips2D:strips").to_pylist()[0]
        assert len(strips) == len(want)
        for strip, poly in zip(strips, want, strict=True):
            assert np.allclose(strip, [*poly, poly[0]])  # closed
    assert "/world/no_fly" in store.schema().entity_paths()
