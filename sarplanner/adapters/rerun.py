"""The Rerun recorder: search events in, a Rerun recording out (file, live viewer, web viewer).

This is the only module of the project that imports ``rerun``, and it does so lazily, inside
``RerunRecorder``: ``make_recorder()`` without a sink returns a ``NullRecorder`` that neither
imports rerun nor logs nor buffers anything (a rerun stream without a sink would buffer the
whole recording in RAM).

The recorder is an ``EventSink`` (``sarplanner.events``): the offline simulator and the MAVLink
service call it with the same events, so both record the same way. Entities::

    world/                    3D view, metres, ENU, z up
      pdf                     GridMap of the console PDF (uint8, viridis), at z = 0
      pdf_surface             the PDF as a height surface (Mesh3D, at most 64 x 64 vertices, the peak
                              at SURFACE_HEIGHT of the area's span), like the paper's figures 6, 8, 9
      vehicles                Points3D + heading Arrows3D + footprint circles (LineStrips3D)
      vehicles/trails         the newest trail segment per vehicle
      truth, detection
    map/                      2D view origin (north up, metres)
      enu/                    static Transform3D that flips north up; children are in (east, north)
        pdf                   DepthImage of the PDF (uint8, viridis), static Transform3D to metres
        vehicles              Points2D + heading Arrows2D + footprint Ellipses2D
        vehicles/trails
        truth, detection
        operator/N            the operator's report N: a sighting (point, its 1-sigma circle), a
                              cleared area (its polygon), a datum (point, 1-sigma circle)
    metrics/detection/P_k     cumulative P_k (and ``detected``: a marker at the detection)
    metrics/step              per step, series [1 - q_k, p_k, then each vehicle's 1 - q_k^i]
    metrics/entropy           entropy of the PDF (nats), on the PDF logging rate
    events                    text log: start, LogMessage events, status changes, vehicles sent home, detection,
                              operator reports, end
    metrics/sent_home/NAME/   time_left_s, time_home_s, reserve_s when NAME was sent home (endurance)

Timelines: ``step`` (sequence k; the prior is step 0) and ``time`` (duration t = k dt since the
start). Trails cost O(1) per step: only the newest segment is logged and the blueprint shows the
whole history with a visible-time-range override.
"""

from __future__ import annotations

import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
import uuid
from types import TracebackType
from typing import TYPE_CHECKING, Any
from urllib.parse import quote

import numpy as np

from sarplanner.events import (
    Event,
    FramesRefused,
    LogMessage,
    OperatorReported,
    SearchEnded,
    SearchStarted,
    StepRecorded,
    TargetDetected,
    VehicleSentHome,
    VehicleSnapshot,
)

if TYPE_CHECKING:
    from sarplanner.core.belief import Belief
    from sarplanner.core.grid import Grid

PDF_SCALES = ("linear", "log")
LOG_DECADES = 4.0  # the "log" PDF scale shows four decades below the peak

# Distinct, colour-blind-friendly vehicle colours (Okabe-Ito), cycled.
VEHICLE_COLORS = ((230, 159, 0), (86, 180, 233), (0, 158, 115), (240, 228, 66), (0, 114, 178),
                  (213, 94, 0), (204, 121, 167), (255, 255, 255))
TRUTH_COLOR = (255, 60, 60)
OPERATOR_COLOR = (255, 140, 255)
LOST_COLOR = (128, 128, 128)
WHITE = (255, 255, 255)
_TEXT_LEVELS = {"info": "INFO", "warning": "WARN", "error": "ERROR"}
_CIRCLE = np.linspace(0.0, 2.0 * math.pi, 49)


SURFACE_VERTICES = 64      # per side, at most
SURFACE_HEIGHT = 0.1       # the surface's peak, as a fraction of the area's larger side
# viridis at 0, 1/4, 1/2, 3/4, 1 (matplotlib's values), interpolated for the surface's vertex colours
_VIRIDIS = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)


def surface_mesh(pdf: np.ndarray, grid: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertex positions, vertex colours, triangle indices) of the PDF as a height surface: the
    grid block-averaged to at most SURFACE_VERTICES per side, the peak at SURFACE_HEIGHT of the span."""
    ny, nx = pdf.shape
    f = max(1, math.ceil(max(nx, ny) / SURFACE_VERTICES))
    by, bx = ny // f, nx // f
    block = pdf[:by * f, :bx * f].reshape(by, f, bx, f).mean(axis=(1, 3))
    peak = float(block.max())
    level = block / peak if peak > 0 else block
    cell = grid.cell_m * f
    east = grid.west_m + (np.arange(bx) + 0.5) * cell
    north = grid.south_m + (np.arange(by) + 0.5) * cell
    height = SURFACE_HEIGHT * max(grid.nx, grid.ny) * grid.cell_m
    e, n = np.meshgrid(east, north)
    positions = np.stack([e.ravel(), n.ravel(), height * level.ravel()], axis=1).astype(np.float32)
    colors = np.stack([np.interp(level.ravel(), np.linspace(0, 1, 5), _VIRIDIS[:, c]) for c in range(3)],
                      axis=1).astype(np.uint8)
    i = np.arange(by * bx).reshape(by, bx)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    triangles = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.uint32)
    return positions, colors, triangles


def pdf_to_u8(pdf: np.ndarray, scale: str = "linear") -> np.ndarray:
    """The PDF as uint8 for a viewer colormap: 255 at its peak; ``log`` spans LOG_DECADES decades."""
    peak = float(pdf.max())
    if peak <= 0.0:
        return np.zeros(pdf.shape, np.uint8)
    if scale == "log":
        with np.errstate(divide="ignore"):
            v = (np.log10(pdf / peak) + LOG_DECADES) * (255.0 / LOG_DECADES)
        return np.clip(v, 0.0, 255.0).astype(np.uint8)
    v = pdf * (255.0 / peak)
    v += 0.5  # round: the cast truncates, and any tiny negative from the FFT still lands on 0
    return v.astype(np.uint8)



def _entity_part(text: str) -> str:
    """A name as one entity-path part: a vehicle name or a reason can hold anything a mission gave it."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", text)[:64] or "_"

class NullRecorder:
    """The recorder when no sink is requested: it records nothing and imports nothing."""

    __slots__ = ()
    enabled = False
    url: str | None = None

    def __call__(self, event: Event) -> None:
        pass

    def close(self) -> None:
        pass

    def serve_until_interrupted(self) -> None:
        pass

    def __enter__(self) -> NullRecorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class RerunRecorder:
    """Records search events to Rerun sinks (see the module docstring for the entities).

    Sinks, any combination: ``rrd_path`` (an .rrd file), ``connect_url`` (a running viewer,
    e.g. ``rerun+http://127.0.0.1:9876/proxy``), ``serve_web`` (start the rerun CLI as a gRPC
    server and web viewer bound to 127.0.0.1 on ``grpc_port``/``web_port``; ``url`` is the page
    to open; ``close()`` stops it). The PDF (both views) and its entropy
    are logged every ``pdf_every`` steps, plus the prior and the final step; everything else
    every step. ``pdf_scale`` is ``linear`` (p / max) or ``log`` (shows swept lanes better, but
    compresses worse).
    """

    enabled = True

    def __init__(self, *, rrd_path: str | None = None, connect_url: str | None = None,
                 serve_web: bool = False, pdf_every: int = 1, pdf_scale: str = "linear",
                 grpc_port: int = 9876, web_port: int = 9090, open_browser: bool = False,
                 recording_id: str | None = None, application_id: str = "sarplanner"):
        if not (rrd_path or connect_url or serve_web):
            raise ValueError("RerunRecorder needs a sink: rrd_path, connect_url or serve_web "
                             "(use make_recorder() to get a null recorder instead)")
        if int(pdf_every) < 1:
            raise ValueError(f"pdf_every must be >= 1, got {pdf_every}")
        if pdf_scale not in PDF_SCALES:
            raise ValueError(f"pdf_scale must be one of {PDF_SCALES}, got {pdf_scale!r}")
        import rerun as rr
        import rerun.blueprint as rrb

        self._rr, self._rrb = rr, rrb
        self.pdf_every = int(pdf_every)
        self.pdf_scale = pdf_scale
        self.rrd_path = str(rrd_path) if rrd_path else None
        self.url: str | None = None
        self._rec = rr.RecordingStream(application_id, recording_id=recording_id or str(uuid.uuid4()))
        rr.set_log_time_enabled(False, recording=self._rec)
        rr.set_log_tick_enabled(False, recording=self._rec)
        sinks: list[Any] = []
        if self.rrd_path:
            sinks.append(rr.FileSink(self.rrd_path))
        if connect_url:
            sinks.append(rr.GrpcSink(connect_url))
        self._server: subprocess.Popen[bytes] | None = None
        if serve_web:
            grpc_uri = self._start_web_server(grpc_port, web_port)
            sinks.append(rr.GrpcSink(grpc_uri))
            self.url = web_viewer_url(web_port, grpc_uri)
        self._rec.set_sinks(*sinks)  # before any logging: nothing is buffered without a sink
        if self.url and open_browser:
            import webbrowser

            webbrowser.open(self.url)
        self._closed = False
        self._grid: Grid | None = None
        self._names: tuple[str, ...] = ()
        self._colors: dict[str, tuple[int, int, int]] = {}
        self._status: dict[str, str] = {}
        self._prev_xyz: dict[str, tuple[float, float, float]] = {}
        self._style: tuple[tuple[str, str], ...] = ()
        self._last_step: StepRecorded | None = None
        self._pdf_logged_step = -1
        self._surface_indexed = False
        self._truth: tuple[float, float] | None = None
        self._step = 0
        self._sizes = (1.0, 1.0)  # heading-arrow length, point radius (m)

    # -- the EventSink ------------------------------------------------------------------------
    def __call__(self, event: Event) -> None:
        if self._closed:
            return
        if isinstance(event, StepRecorded):
            self._on_step(event)
        elif isinstance(event, SearchStarted):
            self._on_started(event)
        elif isinstance(event, TargetDetected):
            self._on_detected(event)
        elif isinstance(event, LogMessage):
            self._on_message(event)
        elif isinstance(event, SearchEnded):
            self._on_ended(event)
        elif isinstance(event, FramesRefused):
            self._on_refused(event)
        elif isinstance(event, VehicleSentHome):
            self._on_sent_home(event)
        elif isinstance(event, OperatorReported):
            self._on_operator(event)

    def close(self) -> None:
        """Flush and close every sink (the .rrd is complete afterwards) and stop the web server.

        Idempotent. With ``serve_web`` the recording lives in the server: call
        ``serve_until_interrupted()`` first to let the user look at it.
        """
        if self._closed:
            return
        self._closed = True
        self._rec.flush()
        self._rec.disconnect()
        self._stop_server()

    def serve_until_interrupted(self) -> None:
        """Keep the web viewer up (after the search) until Ctrl-C; a no-op without ``serve_web``."""
        if self._server is None:
            return
        self._rec.flush()
        try:
            while self._server.poll() is None:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass

    def _start_web_server(self, grpc_port: int, web_port: int) -> str:
        self._server, grpc_uri = start_web_viewer(grpc_port, web_port)
        return grpc_uri

    def _stop_server(self) -> None:
        server, self._server = self._server, None
        stop_web_viewer(server)

    def __enter__(self) -> RerunRecorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- events -------------------------------------------------------------------------------
    def _set_time(self, step: int, time_s: float) -> None:
        self._step = step
        self._rec.set_time("step", sequence=step)
        self._rec.set_time("time", duration=float(time_s))

    def _on_started(self, ev: SearchStarted) -> None:
        rr, rec, g = self._rr, self._rec, ev.grid
        self._grid, self._names = g, ev.vehicle_names
        self._colors = {n: VEHICLE_COLORS[i % len(VEHICLE_COLORS)] for i, n in enumerate(ev.vehicle_names)}
        self._status = dict.fromkeys(ev.vehicle_names, "searching")
        span = max(g.nx, g.ny) * g.cell_m
        self._sizes = (span / 25.0, span / 150.0)
        rec.send_blueprint(self._blueprint(g), make_active=True, make_default=True)
        if ev.mission:
            rec.send_recording_name(ev.mission)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/area", rr.LineStrips3D([_rect(g, 0.0)], colors=[(160, 160, 160)],
                                              radii=rr.Radius.ui_points(1.0)), static=True)
        # 2D: y_view = (2 south + H) - north puts north up; children log (east, north) metres.
        rec.log("map/enu", rr.Transform3D(translation=[0.0, 2.0 * g.south_m + g.ny * g.cell_m, 0.0],
                                          scale=[1.0, -1.0, 1.0]), static=True)
        rec.log("map/enu/pdf", rr.Transform3D(translation=[g.west_m, g.south_m, 0.0], scale=g.cell_m),
                rr.DepthImage.from_fields(
                    format=rr.components.ImageFormat(width=g.nx, height=g.ny, channel_datatype="U8"),
                    colormap="viridis", depth_range=(0.0, 255.0), draw_order=-10), static=True)
        rec.log("world/pdf", rr.GridMap.from_fields(
            format=rr.components.ImageFormat(width=g.nx, height=g.ny, color_model="L", channel_datatype="U8"),
            cell_size=g.cell_m, translation=[g.west_m, g.south_m, 0.0], colormap="viridis"), static=True)
        rec.log("metrics/detection/P_k", rr.SeriesLines(names="P_k", colors=[(0, 200, 0)], widths=2),
                static=True)
        rec.log("metrics/detection/detected", rr.SeriesPoints(names="detection", colors=[TRUTH_COLOR],
                                                              markers="cross", marker_sizes=8), static=True)
        rec.log("metrics/step", rr.SeriesLines(
            names=["1 - q_k", "p_k", *(f"{n}: 1 - q_k^i" for n in self._names)],
            colors=[(255, 255, 255), (255, 80, 80), *(self._colors[n] for n in self._names)],
            widths=[2, 2, *([1] * len(self._names))]), static=True)
        rec.log("metrics/entropy", rr.SeriesLines(names="entropy [nats]", colors=[(86, 180, 233)], widths=2),
                static=True)
        self._set_time(0, 0.0)
        rec.log("events", rr.TextLog(
            f"search started: mission {ev.mission or '?'}, planner {ev.planner or '?'}, "
            f"{len(ev.vehicle_names)} vehicles, grid {g.nx} x {g.ny} x {g.cell_m:g} m, dt {ev.dt_s:g} s",
            level="INFO"))
        self._log_pdf(ev.prior)
        if ev.truth_east_north_m is not None:
            self._log_truth(ev.truth_east_north_m)
        self._log_fence(ev)

    def _log_fence(self, ev: SearchStarted) -> None:
        """The geofence (amber) and the no-fly zones (red), closed outlines on the map and the sea."""
        rr, rec = self._rr, self._rec
        for name, polygons, color in (("geofence", [ev.geofence_east_north_m] if ev.geofence_east_north_m else [],
                                       (255, 191, 0)), ("no_fly", list(ev.no_fly_east_north_m), (230, 30, 30))):
            if not polygons:
                continue
            rings = [np.array([*p, p[0]], dtype=np.float64) for p in polygons]
            rec.log(f"map/enu/{name}", rr.LineStrips2D(rings, colors=[color], radii=rr.Radius.ui_points(2.0),
                                                        draw_order=12), static=True)
            rec.log(f"world/{name}", rr.LineStrips3D([np.column_stack([r, np.zeros(len(r))]) for r in rings],
                                                     colors=[color], radii=rr.Radius.ui_points(2.0)), static=True)

    def _on_step(self, ev: StepRecorded) -> None:
        rr, rec = self._rr, self._rec
        self._set_time(ev.step, ev.time_s)
        self._last_step = ev
        self._log_vehicles(ev.vehicles)
        if ev.truth_east_north_m is not None and ev.truth_east_north_m != self._truth:
            self._log_truth(ev.truth_east_north_m)
        rec.log("metrics/detection/P_k", rr.Scalars(ev.P))
        per_step = [1.0 - ev.q, ev.p]  # and each vehicle's 1 - q_k^i: one entity, one call
        per_step += [float(ev.contributions.get(n, math.nan)) for n in self._names]
        rec.log("metrics/step", rr.Scalars(np.array(per_step)))
        if ev.step % self.pdf_every == 0:
            self._log_pdf(ev.belief)
        if self.rrd_path:  # every step on disk: after a kill -9 the recording still opens, up to this step
            rec.flush()

    def _on_detected(self, ev: TargetDetected) -> None:
        rr, rec = self._rr, self._rec
        self._set_time(ev.step, ev.time_s)
        color = self._colors.get(ev.vehicle, TRUTH_COLOR)
        label = [f"detected by {ev.vehicle}"]
        rec.log("world/detection", rr.Points3D([[ev.east_m, ev.north_m, 0.0]], colors=[TRUTH_COLOR],
                                               radii=[2.0 * self._sizes[1]], labels=label))
        rec.log("map/enu/detection", rr.Points2D([[ev.east_m, ev.north_m]], colors=[TRUTH_COLOR],
                                                 radii=[2.0 * self._sizes[1]], labels=label, draw_order=40))
        if self._last_step is not None:
            rec.log("metrics/detection/detected", rr.Scalars(self._last_step.P))
        rec.log("events", rr.TextLog(f"target detected by {ev.vehicle} at step {ev.step} "
                                     f"(t = {ev.time_s:g} s, {ev.east_m:.0f} E {ev.north_m:.0f} N m)",
                                     level="WARN", color=color))

    def _on_message(self, ev: LogMessage) -> None:
        self._rec.set_time("time", duration=float(ev.time_s))
        self._rec.log("events", self._rr.TextLog(ev.text, level=_TEXT_LEVELS.get(ev.level, ev.level.upper())))

    def _on_sent_home(self, ev: VehicleSentHome) -> None:
        """The decision in the event log, and its numbers as scalars beside P_k."""
        self._rec.set_time("time", duration=float(ev.time_s))
        self._rec.log("events", self._rr.TextLog(ev.text, level="WARN", color=self._colors.get(ev.vehicle, WHITE)))
        for key in ("time_left_s", "time_home_s", "reserve_s"):
            value = ev.numbers.get(key)
            if isinstance(value, int | float):
                self._rec.log(f"metrics/sent_home/{_entity_part(ev.vehicle)}/{key}", self._rr.Scalars(float(value)))

    def _on_operator(self, ev: OperatorReported) -> None:
        """The report on the 2D map (what and where) and in the text log (with its wall time)."""
        from sarplanner.core.reports import ClearedArea, Sighting

        rr, rec, r = self._rr, self._rec, ev.report
        self._set_time(ev.step, ev.time_s)
        where = f"map/enu/operator/{ev.seq}"
        if isinstance(r, ClearedArea):
            ring = [list(v) for v in r.vertices_east_north_m] + [list(r.vertices_east_north_m[0])]
            label = f"cleared #{ev.seq}, POD {r.pod:g}"
            rec.log(where, rr.LineStrips2D([ring], colors=[OPERATOR_COLOR], labels=[label], draw_order=35))
            text = f"operator: area cleared by another asset, POD {r.pod:g}, {len(r.vertices_east_north_m)} vertices"
        else:
            kind = "sighting" if isinstance(r, Sighting) else "datum"
            extra = f"reliability {r.reliability:g}" if isinstance(r, Sighting) else f"weight {r.weight:g}"
            label = f"{kind} #{ev.seq}"
            rec.log(where, rr.Points2D([[r.east_m, r.north_m]], colors=[OPERATOR_COLOR], radii=[self._sizes[1]],
                                       labels=[label], draw_order=35))
            rec.log(f"{where}/sigma", rr.Ellipses2D(centers=[[r.east_m, r.north_m]],
                                                    half_sizes=[[r.sigma_m, r.sigma_m]], colors=[OPERATOR_COLOR]))
            text = (f"operator: {kind} at {r.east_m:.0f} E {r.north_m:.0f} N m, sigma {r.sigma_m:g} m, {extra}")
        rec.log("events", rr.TextLog(f"{text} (report #{ev.seq}, received {ev.received_wall}, applied at step "
                                     f"{ev.step}, t = {ev.time_s:g} s)", level="INFO", color=OPERATOR_COLOR))

    def _on_refused(self, ev: FramesRefused) -> None:
        """One time series per link and reason, so an attack shows as a rising line beside P_k."""
        for reason, n in sorted(ev.counts.items()):
            self._rec.log(f"metrics/refused_frames/{_entity_part(ev.link)}/{_entity_part(reason)}",
                          self._rr.Scalars(float(n)))

    def _on_ended(self, ev: SearchEnded) -> None:
        last = self._last_step
        if last is not None:
            self._set_time(last.step, last.time_s)
            if self._pdf_logged_step != last.step:
                self._log_pdf(last.belief)
        self._rec.log("events", self._rr.TextLog(
            f"search ended after {ev.steps} steps (t = {ev.time_s:g} s): P = {ev.P_final:.4f}, "
            f"{'target detected' if ev.detected else 'not detected'}", level="INFO"))
        self._rec.flush()

    # -- parts --------------------------------------------------------------------------------
    def _log_pdf(self, belief: Belief) -> None:
        """Both PDF views as uint8; format and colormap are static, so a step logs only the bytes."""
        rr, rec = self._rr, self._rec
        u8 = pdf_to_u8(belief.pdf, self.pdf_scale)
        rec.log("map/enu/pdf", rr.DepthImage.from_fields(buffer=u8.reshape(-1)))
        # GridMap draws its data row 0 at the north edge: flip the south-first rows.
        rec.log("world/pdf", rr.GridMap.from_fields(data=u8[::-1].reshape(-1)))
        positions, colors, triangles = surface_mesh(belief.pdf, belief.grid)
        if not self._surface_indexed:  # the triangles never change: send them once
            rec.log("world/pdf_surface", rr.Mesh3D.from_fields(triangle_indices=triangles), static=True)
            self._surface_indexed = True
        rec.log("world/pdf_surface", rr.Mesh3D.from_fields(vertex_positions=positions, vertex_colors=colors))
        rec.log("metrics/entropy", rr.Scalars(belief.entropy_nats()))
        self._pdf_logged_step = self._step

    def _log_truth(self, east_north: tuple[float, float]) -> None:
        rr, rec = self._rr, self._rec
        self._truth = (float(east_north[0]), float(east_north[1]))
        e, n = self._truth
        r = self._sizes[1]
        rec.log("world/truth", rr.Points3D([[e, n, 0.0]], colors=[TRUTH_COLOR], radii=[r], labels=["truth"]))
        rec.log("map/enu/truth", rr.Points2D([[e, n]], colors=[TRUTH_COLOR], radii=[r], labels=["truth"],
                                             draw_order=30))

    def _log_vehicles(self, vehicles: tuple[VehicleSnapshot, ...]) -> None:
        """Positions, headings and footprints in one call per view, plus the newest trail segment.

        Colours, labels and radii are logged only when they change (the first step, a status
        change): the viewer takes them latest-at, and each archetype converted costs ~70 us.
        """
        rr, rec = self._rr, self._rec
        n = len(vehicles)
        xyz = np.array([[v.pose.east_m, v.pose.north_m, v.pose.alt_m] for v in vehicles], dtype=np.float64)
        heading = np.array([v.pose.heading_rad for v in vehicles])
        radius = np.array([v.footprint_radius_m for v in vehicles])
        vec = np.stack([np.cos(heading), np.sin(heading)], axis=1) * self._sizes[0]
        circles = xyz[:, None, :2] + radius[:, None, None] * np.stack(
            [np.cos(_CIRCLE), np.sin(_CIRCLE)], axis=1)[None]  # (n, 49, 2)
        ground = np.concatenate([circles, np.ones((n, len(_CIRCLE), 1))], axis=2)
        prev = np.array([self._prev_xyz.get(v.name, tuple(xyz[i])) for i, v in enumerate(vehicles)])
        segments = np.stack([prev, xyz], axis=1)  # (n, 2, 3): the newest segment of each trail
        self._prev_xyz = {v.name: (xyz[i, 0], xyz[i, 1], xyz[i, 2]) for i, v in enumerate(vehicles)}
        style = tuple((v.name, v.status) for v in vehicles)
        if style != self._style:
            self._log_vehicle_style(vehicles)
            self._style = style
        rec.log("world/vehicles", rr.Points3D(xyz),
                rr.Arrows3D(vectors=np.concatenate([vec, np.zeros((n, 1))], axis=1), origins=xyz),
                rr.LineStrips3D(ground))
        rec.log("world/vehicles/trails", rr.LineStrips3D(segments))
        rec.log("map/enu/vehicles", rr.Points2D(xyz[:, :2]), rr.Arrows2D(vectors=vec, origins=xyz[:, :2]),
                rr.Ellipses2D(centers=xyz[:, :2], half_sizes=np.stack([radius, radius], axis=1)))
        rec.log("map/enu/vehicles/trails", rr.LineStrips2D(segments[:, :, :2]))

    def _log_vehicle_style(self, vehicles: tuple[VehicleSnapshot, ...]) -> None:
        rr, rec = self._rr, self._rec
        colors = np.array([_rgba(LOST_COLOR if v.status == "lost" else self._colors.get(v.name, WHITE))
                           for v in vehicles], dtype=np.uint32)
        labels = [v.name if v.status == "searching" else f"{v.name} ({v.status})" for v in vehicles]
        point_r = [self._sizes[1]]
        line, arrow = rr.Radius.ui_points(1.5), rr.Radius.ui_points(2.0)
        for v in vehicles:
            old = self._status.get(v.name)
            if old is not None and old != v.status:
                rec.log("events", rr.TextLog(f"{v.name}: {old} -> {v.status}",
                                             level="WARN" if v.status == "lost" else "INFO"))
            self._status[v.name] = v.status
        rec.log("world/vehicles", rr.Points3D.from_fields(colors=colors, radii=point_r, labels=labels),
                rr.Arrows3D.from_fields(colors=colors, radii=arrow),
                rr.LineStrips3D.from_fields(colors=colors, radii=line))
        rec.log("world/vehicles/trails", rr.LineStrips3D.from_fields(colors=colors, radii=line))
        rec.log("map/enu/vehicles",
                rr.Points2D.from_fields(colors=colors, radii=point_r, labels=labels, draw_order=30),
                rr.Arrows2D.from_fields(colors=colors, radii=arrow, draw_order=25),
                rr.Ellipses2D.from_fields(colors=colors, line_radii=line, draw_order=20))
        rec.log("map/enu/vehicles/trails",
                rr.LineStrips2D.from_fields(colors=colors, radii=line, draw_order=15))

    def _blueprint(self, g: Grid) -> Any:
        rr, rrb = self._rr, self._rrb
        history = rrb.VisibleTimeRanges(timeline="step", start=rr.TimeRangeBoundary.infinite(),
                                        end=rr.TimeRangeBoundary.cursor_relative())
        cx, cy = g.west_m + g.nx * g.cell_m / 2, g.south_m + g.ny * g.cell_m / 2
        w, h = g.nx * g.cell_m, g.ny * g.cell_m
        view3d = rrb.Spatial3DView(
            name="PDF and fleet (3D)", origin="world",
            eye_controls=rrb.EyeControls3D(position=[cx - 0.35 * w, cy - 1.05 * h, 0.9 * max(w, h)],
                                           look_target=[cx, cy, 0.0]),
            overrides={"world/vehicles/trails": history})
        view2d = rrb.Spatial2DView(
            name="PDF on the map (north up, m)", origin="map",
            visual_bounds=rrb.VisualBounds2D(x_range=[g.west_m, g.west_m + w],
                                             y_range=[g.south_m, g.south_m + h]),
            overrides={"map/enu/vehicles/trails": history})
        plots = rrb.Vertical(
            rrb.TimeSeriesView(name="Cumulative detection P_k", origin="metrics/detection",
                               axis_y=rrb.ScalarAxis(range=(0.0, 1.0))),
            rrb.TimeSeriesView(name="Per step: 1 - q_k, p_k, contributions", origin="metrics/step"),
            rrb.TimeSeriesView(name="Entropy of the PDF", origin="metrics/entropy"),
            rrb.TextLogView(name="Events", origin="events"),
            row_shares=[2, 2, 2, 2])
        return rrb.Blueprint(
            rrb.Horizontal(view3d, view2d, plots, column_shares=[3, 3, 2]),
            rrb.TimePanel(timeline="step", state="collapsed"),
            rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
            collapse_panels=True)


def rerun_executable() -> str:
    """The rerun CLI that ships with the SDK (the same version as the recordings it reads)."""
    import rerun_cli

    return os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")


# Run argv[2:] in this process, asking Linux to send it SIGTERM when its parent (argv[1]) dies: the
# server is in a session of its own (so a Ctrl-C at the terminal does not reach it first), so a view or
# a run killed outright (SIGKILL, a crash) would otherwise leave it serving. The ask survives the exec;
# elsewhere (no prctl) the server is only stopped by stop_web_viewer. The check after the ask covers a
# parent that died before it.
_EXEC_TIED_TO_PARENT = """
import ctypes, os, signal, sys
try:
    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # 1: PR_SET_PDEATHSIG
except (AttributeError, OSError):
    pass
if os.getppid() != int(sys.argv[1]):
    sys.exit(0)
os.execv(sys.argv[2], sys.argv[2:])
"""


def start_web_viewer(grpc_port: int, web_port: int, recording: str | None = None,
                     timeout_s: float = 20.0) -> tuple[subprocess.Popen[bytes], str]:
    """The rerun CLI as gRPC server + web viewer, both bound to loopback, in its own session and ended
    by the kernel if this process dies without stopping it (``_EXEC_TIED_TO_PARENT``); with
    ``recording`` (an .rrd path) it serves that file. Returns (the process, its gRPC URI) once the
    gRPC port accepts connections; ``stop_web_viewer`` ends it.

    (The SDK's ``serve_web_viewer`` binds 0.0.0.0 and cannot be stopped.)
    """
    server = subprocess.Popen(
        [sys.executable, "-c", _EXEC_TIED_TO_PARENT, str(os.getpid()),
         rerun_executable(), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
         "--web-viewer-port", str(web_port), *([recording] if recording else [])],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise RuntimeError(f"the rerun web viewer exited (code {server.returncode}); "
                               f"are ports {grpc_port}/{web_port} free?")
        try:
            with socket.create_connection(("127.0.0.1", grpc_port), timeout=0.5):
                return server, f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        except OSError:
            time.sleep(0.1)
    stop_web_viewer(server)
    raise RuntimeError(f"the rerun web viewer did not listen on 127.0.0.1:{grpc_port} within {timeout_s:g} s")


def web_viewer_url(web_port: int, grpc_uri: str) -> str:
    return f"http://127.0.0.1:{web_port}/?url={quote(grpc_uri, safe='')}"


def stop_web_viewer(server: subprocess.Popen[bytes] | None) -> None:
    if server is None:
        return
    try:
        os.killpg(server.pid, signal.SIGTERM)  # the whole session: no orphaned viewer
        server.wait(timeout=10)
    except ProcessLookupError:
        pass
    except subprocess.TimeoutExpired:
        os.killpg(server.pid, signal.SIGKILL)
        server.wait(timeout=10)


def _rgba(rgb: tuple[int, int, int]) -> int:
    return (rgb[0] << 24) | (rgb[1] << 16) | (rgb[2] << 8) | 0xFF


def _rect(g: Grid, z: float) -> np.ndarray:
    w, s, e, n = g.west_m, g.south_m, g.east_m, g.north_m
    return np.array([[w, s, z], [e, s, z], [e, n, z], [w, n, z], [w, s, z]])


def make_recorder(rrd_path: str | None = None, viewer: str | None = None, serve_web: bool = False,
                  pdf_every: int = 1, **options: Any) -> NullRecorder | RerunRecorder:
    """The recorder for the requested sinks: ``RerunRecorder``, or a ``NullRecorder`` for none.

    ``viewer`` is the gRPC URL of a running viewer (``rerun+http://127.0.0.1:9876/proxy``);
    ``options`` go to ``RerunRecorder`` (``pdf_scale``, ports, ``recording_id``).
    """
    if int(pdf_every) < 1:
        raise ValueError(f"pdf_every must be >= 1, got {pdf_every}")
    if not (rrd_path or viewer or serve_web):
        return NullRecorder()
    return RerunRecorder(rrd_path=rrd_path, connect_url=viewer, serve_web=serve_web, pdf_every=pdf_every,
                         **options)
