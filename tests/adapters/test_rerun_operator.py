"""The operator's reports in the Rerun recording: a text log line with its wall time and step, and
the report on the 2D map (a point and its 1-sigma circle, or the cleared polygon)."""

from __future__ import annotations

import numpy as np
import pytest
from rerun.chunk import RrdReader

from sarplanner.adapters.rerun import make_recorder
from sarplanner.core.reports import ClearedArea, Sighting
from sarplanner.events import OperatorReported, StepRecorded
from sarplanner.planning import GreedyPlanner
from sarplanner.sim import simulate
from tests.adapters.test_rerun_recorder import entity_table, small_scenario

AREA = ClearedArea.rounded([(-1000.0, -1000.0), (0.0, -1000.0), (0.0, 500.0)], 0.8)
SIGHTING = Sighting(east_m=200.0, north_m=-300.0, sigma_m=150.0, reliability=0.7)


def test_reports_are_on_the_map_and_in_the_event_log(tmp_path):
    path = tmp_path / "operator.rrd"
    with make_recorder(rrd_path=str(path)) as rec:
        def sink(event):
            rec(event)
            if isinstance(event, StepRecorded) and event.step == 3:
                rec(OperatorReported(step=3, time_s=3.0, seq=1, received_wall="2026-12-16T08:00:00Z", report=SIGHTING))
                rec(OperatorReported(step=3, time_s=3.0, seq=2, received_wall="2026-12-16T08:00:01Z", report=AREA))
        simulate(small_scenario(6), lambda: GreedyPlanner(), on_event=sink)
    store = RrdReader(path).store()
    point = entity_table(store, "/map/enu/operator/1")
    assert point.column("step").to_pylist() == [3]
    np.testing.assert_allclose(point.column("Points2D:positions").to_pylist()[0][0], [200.0, -300.0])
    circle = entity_table(store, "/map/enu/operator/1/sigma").column("Ellipses2D:half_sizes").to_pylist()
    np.testing.assert_allclose(circle[0][0], [150.0, 150.0])
    ring = entity_table(store, "/map/enu/operator/2").column("LineStrips2D:strips").to_pylist()[0][0]
    assert len(ring) == 4 and ring[0] == pytest.approx(ring[-1]) and ring[1] == pytest.approx([0.0, -1000.0])
    texts = [t[0] for t in entity_table(store, "/events").column("TextLog:text").to_pylist()]
    assert any(t.startswith("operator: sighting at 200 E -300 N m, sigma 150 m, reliability 0.7 (report #1, "
                            "received 2026-12-16T08:00:00Z, applied at step 3") for t in texts)
    assert any(t.startswith("operator: area cleared by another asset, POD 0.8, 3 vertices (report #2") for t in texts)
