"""The running service's local HTTP API for the operator (FastAPI, served by uvicorn in a thread).

    POST /sighting   {east_m, north_m | lat_deg, lon_deg, sigma_m, reliability}
    POST /cleared    {vertices_east_north_m | vertices_lat_lon_deg: [[a, b], ...] (3..13), pod}
    POST /datum      {east_m, north_m | lat_deg, lon_deg, sigma_m, weight (1: reset the prior)}
    GET  /status     the search's step, P_k and vehicles, and the reports taken and refused
    GET  /docs       the OpenAPI page (/openapi.json the schema)

Each POST is validated field by field (pydantic, then against the mission by the inbox:
service/operator.py) and queued for the next step: 202 with the report's number, 422 naming the
field, 409 when the search is over, 503 when the queue is full, 413 for a body over
``MAX_BODY_BYTES``. It binds 127.0.0.1 unless told otherwise: whoever reaches it steers the search.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Sequence
from typing import Annotated, Protocol

import uvicorn
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, FiniteFloat

from sarplanner.core.reports import MAX_CERTAINTY, MAX_POLYGON_VERTICES, MAX_SIGMA_M
from sarplanner.errors import OperatorInputError, OperatorRefused

MAX_BODY_BYTES = 16 * 1024

Sigma = Annotated[FiniteFloat, Field(gt=0.0, le=MAX_SIGMA_M, description="1-sigma position error, metres")]
Lat = Annotated[FiniteFloat | None, Field(ge=-90.0, le=90.0, description="WGS-84 latitude, degrees")]
Lon = Annotated[FiniteFloat | None, Field(ge=-180.0, le=180.0, description="WGS-84 longitude, degrees")]
Metres = Annotated[FiniteFloat | None, Field(description="mission frame, metres from its datum")]
Pair = tuple[FiniteFloat, FiniteFloat]
Ring = Annotated[list[Pair] | None, Field(min_length=3, max_length=MAX_POLYGON_VERTICES)]


class _PositionIn(BaseModel):
    """A position in the mission frame or in lat/lon, with its 1-sigma uncertainty."""
    model_config = ConfigDict(extra="forbid")
    east_m: Metres = None
    north_m: Metres = None
    lat_deg: Lat = None
    lon_deg: Lon = None
    sigma_m: Sigma


class SightingIn(_PositionIn):
    """The target reported seen at a position."""
    reliability: Annotated[FiniteFloat, Field(ge=0.0, le=MAX_CERTAINTY,
                                              description="probability the report is true")]


class ClearedIn(BaseModel):
    """An area another asset searched without finding the target."""
    model_config = ConfigDict(extra="forbid")
    vertices_east_north_m: Ring = None
    vertices_lat_lon_deg: Ring = None
    pod: Annotated[FiniteFloat, Field(ge=0.0, le=MAX_CERTAINTY, description="its probability of detection")]


class DatumIn(_PositionIn):
    """A new last known position: the prior reset (weight 1) or mixed with the belief."""
    weight: Annotated[FiniteFloat, Field(gt=0.0, le=1.0, description="1 resets the prior")] = 1.0


class Inbox(Protocol):
    """What the API hands reports to (service/operator.py: OperatorInbox)."""

    def sighting(self, *, sigma_m: float, reliability: float, east_m: float | None = None,
                 north_m: float | None = None, lat_deg: float | None = None, lon_deg: float | None = None) -> int: ...

    def cleared(self, *, pod: float, vertices_east_north_m: Sequence[Sequence[float]] | None = None,
                vertices_lat_lon_deg: Sequence[Sequence[float]] | None = None) -> int: ...

    def datum(self, *, sigma_m: float, weight: float = 1.0, east_m: float | None = None,
              north_m: float | None = None, lat_deg: float | None = None, lon_deg: float | None = None) -> int: ...

    def status(self) -> dict: ...


def make_app(inbox: Inbox, title: str = "sarplanner operator API") -> FastAPI:
    app = FastAPI(title=title, description="Reports from the operator to the running search: each is "
                                           "applied at the next step by every node.")

    @app.middleware("http")
    async def bounded_body(request: Request, call_next):
        if request.method == "POST":
            length = request.headers.get("content-length")
            if length is None or not length.isdigit() or int(length) > MAX_BODY_BYTES:
                return JSONResponse(status_code=413, content={"detail": f"a report is at most {MAX_BODY_BYTES} "
                                                                        "bytes, with a Content-Length"})
        return await call_next(request)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        # the field and why, never the input echoed back (it may be huge, or NaN, which JSON cannot carry)
        return JSONResponse(status_code=422, content={"detail": [
            {"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
            for e in exc.errors()[:20]]})

    @app.exception_handler(OperatorInputError)
    async def bad_input(request: Request, exc: OperatorInputError) -> JSONResponse:
        return JSONResponse(status_code=422, content={"detail": [{"loc": ["body", exc.field], "msg": exc.message,
                                                                  "type": "value_error"}]})

    @app.exception_handler(OperatorRefused)
    async def refused(request: Request, exc: OperatorRefused) -> JSONResponse:
        code = 503 if exc.reason == "queue_full" else 409
        return JSONResponse(status_code=code, content={"detail": str(exc), "reason": exc.reason})

    def accepted(number: int) -> JSONResponse:
        return JSONResponse(status_code=202, content={"accepted": True, "number": number,
                                                      "applied": "at the next step"})

    @app.post("/sighting", status_code=202)
    def sighting(body: SightingIn) -> JSONResponse:
        return accepted(inbox.sighting(**body.model_dump()))

    @app.post("/cleared", status_code=202)
    def cleared(body: ClearedIn) -> JSONResponse:
        return accepted(inbox.cleared(**body.model_dump()))

    @app.post("/datum", status_code=202)
    def datum(body: DatumIn) -> JSONResponse:
        return accepted(inbox.datum(**body.model_dump()))

    @app.get("/status")
    def status() -> dict:
        return inbox.status()

    return app


class ApiServer:
    """The app served on ``host:port`` (port 0: a free one) by uvicorn in a daemon thread."""

    def __init__(self, inbox: Inbox, host: str = "127.0.0.1", port: int = 0):
        self._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._sock.bind((host, port))  # here, so a port in use is an error now, not in the thread
        except OSError:
            self._sock.close()
            raise
        self.host, self.port = host, self._sock.getsockname()[1]
        config = uvicorn.Config(make_app(inbox), log_level="warning", access_log=False, lifespan="off")
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [self._sock]},
                                        name="operator-api", daemon=True)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}"

    def start(self, timeout_s: float = 10.0) -> str:
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise OSError(f"the operator API did not start on {self.url}")
            time.sleep(0.01)
        return self.url

    def stop(self) -> None:
        self._server.should_exit = True
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._sock.close()


DEFAULT_PORT = 8765
DEFAULT_URL = f"http://127.0.0.1:{DEFAULT_PORT}"


class ApiUnreachable(OSError):
    """Nothing answered at the API's URL (no ``run --api`` there, or it has ended)."""


class ApiRefused(Exception):
    """The API answered with an error: ``status`` and its ``detail`` (the field named for a 422)."""

    def __init__(self, status: int, detail: str):
        super().__init__(detail)
        self.status = status


def post_report(url: str, path: str, body: dict, timeout_s: float = 10.0) -> dict:
    """The ``sarplanner report`` client: POST one report as JSON, the API's answer back."""
    import json
    import urllib.error
    import urllib.request

    data = json.dumps(body).encode()
    req = urllib.request.Request(url.rstrip("/") + path, data=data, method="POST",
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=timeout_s) as resp:
            return json.loads(resp.read(MAX_BODY_BYTES))
    except urllib.error.HTTPError as exc:
        try:
            detail = json.loads(exc.read(MAX_BODY_BYTES)).get("detail", exc.reason)
        except ValueError:
            detail = exc.reason
        if isinstance(detail, list):  # pydantic's: each error with the field it is about
            detail = "; ".join(f"{'.'.join(str(p) for p in d.get('loc', [])[1:]) or 'body'}: {d.get('msg')}"
                               for d in detail)
        raise ApiRefused(exc.code, str(detail)) from None
    except (urllib.error.URLError, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        raise ApiUnreachable(f"cannot reach the operator API at {url}: {reason}") from None
