"""Without a sink the recorder is a no-op that never imports rerun and never buffers anything."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from sarplanner.adapters.rerun import NullRecorder, make_recorder
from sarplanner.events import LogMessage, SearchEnded


def test_no_sink_gives_a_null_recorder():
    rec = make_recorder()
    assert isinstance(rec, NullRecorder) and not rec.enabled and rec.url is None
    with rec as same:
        assert same is rec
        assert rec(LogMessage(time_s=0.0, level="info", text="x")) is None
        rec(SearchEnded(steps=0, time_s=0.0, detected=False, P_final=0.0))
    assert not hasattr(rec, "__dict__")  # stateless: nothing can accumulate in it


def test_null_recorder_imports_no_rerun_through_a_whole_run():
    code = textwrap.dedent("""
        import math, sys
        from sarplanner.adapters.rerun import make_recorder
        from sarplanner.core import (ConstantSpeedVehicle, Grid, Pose, RangeDetectionSensor,
                                     StationaryMotion, gaussian_prior)
        from sarplanner.planning import GreedyPlanner, Platform
        from sarplanner.sim import Scenario, simulate
        g = Grid.centered(center_east_m=0, center_north_m=0, width_m=2000, height_m=2000, cell_m=40)
        sc = Scenario(name="null", grid=g, prior=gaussian_prior(g, east_m=0, north_m=0, sigma_m=300),
                      motion=StationaryMotion(), dt_s=1.0, steps=5,
                      platforms=(Platform(name="uav0", vehicle=ConstantSpeedVehicle(speed_m_s=50,
                                 max_turn_rate_rad_s=1.0), sensor=RangeDetectionSensor()),),
                      start_poses=(Pose(east_m=0, north_m=-500, heading_rad=math.pi / 2, alt_m=250),))
        with make_recorder(pdf_every=3) as rec:
            simulate(sc, lambda: GreedyPlanner(), on_event=rec)
        leaked = sorted(m for m in sys.modules if m == "rerun" or m.startswith(("rerun.", "rerun_")))
        print(leaked)
        sys.exit(1 if leaked else 0)
    """)
    out = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
