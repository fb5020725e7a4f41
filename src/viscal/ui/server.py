"""The web application (Starlette on uvicorn): three pages and a small JSON/SSE API.

Pages (plain HTML/JS in ``static/``, no build step): ``/live`` (GenVisCalData), ``/summary``
(SumVisCal), ``/review`` (RoboVisCal), ``/history`` (the calibration history, with its
read-only API in :mod:`viscal.ui.history_routes`).

API (SI units throughout):

* ``GET  /api/state``                      robot, joints, limits, set, job
* ``GET  /api/live/stream``                server-sent events, one per live frame: the split
  view as a base64 JPEG and the numbers (joints, predictions, measurement, errors)
* ``GET  /api/live/frame.jpg``              one live frame
* ``GET  /api/events``                      server-sent events when the set, the models or a job change
* ``GET  /api/set``                         every sample: measured and predicted, in pixels, errors
* ``GET  /api/set/{i}``, ``/api/set/{i}/image.jpg``  one sample and its split view
* ``POST /api/live/log``                    log the current sample            (state-changing)
* ``POST /api/robot/move``                  ``{"q": [...]}`` or ``{"sample": i}`` (moves the robot)
* ``POST /api/set/{i}/valid``               ``{"valid": false, "reason": "..."}``
* ``POST /api/set/{i}/remeasure``           drive there and measure again (moves the robot)
* ``POST /api/collect``                     ``{"resume": false}`` active collection (moves the robot)
* ``POST /api/calibrate``                   ``{"mode": "daily"}``
* ``POST /api/live/target``                 ``{"target": "left_fixture"}`` (several arms: the one measured)

Safety: the server binds 127.0.0.1 unless told otherwise, and binding any other address
needs a token. With a token, every state-changing request must carry it in the
``X-Viscal-Token`` header (403 otherwise). Every POST must be ``application/json`` (so a
page of another site cannot send one without a CORS preflight, which is never granted),
and on loopback the Host header must name loopback (no DNS rebinding).
"""

from __future__ import annotations

import asyncio
import base64
import hmac
import ipaddress
import json
import math
import re
import threading
import time
from importlib import resources
from pathlib import Path

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import (FileResponse, JSONResponse, RedirectResponse, Response,
                                 StreamingResponse)
from starlette.routing import Route
from starlette.concurrency import run_in_threadpool

from viscal.errors import RobotError, ViscalError
from viscal.ui.session import ConflictError, Session

STATIC = Path(str(resources.files("viscal.ui") / "static"))
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1", "[::1]")
TOKEN_HEADER = "x-viscal-token"
PAGES = {"live": "live.html", "summary": "summary.html", "review": "review.html",
         "history": "history.html"}
MAX_BODY = 64 * 1024  # bytes of a request body; the largest real one (a q list) is < 1 KiB
MAX_DEPTH = 8  # nesting of a request body's JSON (the real ones have 2)
STATIC_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
INDEX = re.compile(r"-?[0-9]{1,9}")


class RequestError(ViscalError):
    """A request the API refuses (400, or ``status``: 413 for a body too large)."""

    def __init__(self, message: str, status: int = 400):
        super().__init__(message)
        self.status = status


def _depth(value, limit: int) -> int:
    """Nesting depth of parsed JSON ``value``, counted up to ``limit + 1``."""
    if isinstance(value, (dict, list)) and limit >= 0:
        items = value.values() if isinstance(value, dict) else value
        return 1 + max((_depth(v, limit - 1) for v in items), default=0)
    return 0


def _no_constant(name: str):
    raise RequestError(f"the request body holds {name}: numbers must be finite")


def parse_body(raw: bytes) -> dict:
    """A request body as a JSON object: at most MAX_BODY bytes and MAX_DEPTH levels, no
    NaN or Infinity (also not as a number too large for a float); RequestError otherwise."""
    if len(raw) > MAX_BODY:
        raise RequestError(f"the request body exceeds {MAX_BODY} bytes", 413)
    if not raw:
        return {}
    try:
        data = json.loads(raw, parse_constant=_no_constant)
    except RecursionError:
        raise RequestError(f"the request body is nested deeper than {MAX_DEPTH} levels") from None
    except ValueError:  # JSONDecodeError, UnicodeDecodeError, an integer of > 4300 digits
        raise RequestError("the request body is not valid JSON") from None
    if not isinstance(data, dict):
        raise RequestError("the request body must be a JSON object")
    if _depth(data, MAX_DEPTH) > MAX_DEPTH:
        raise RequestError(f"the request body is nested deeper than {MAX_DEPTH} levels")
    return data


def _number(value, what: str) -> float:
    """A finite JSON number (not a boolean)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RequestError(f"{what} must be a number")
    out = float(value)
    if not math.isfinite(out):
        raise RequestError(f"{what} must be finite")
    return out


def _integer(value, what: str) -> int:
    """A JSON integer (not a boolean, not 1.0)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise RequestError(f"{what} must be an integer")
    return value


def _boolean(data: dict, key: str, default: bool) -> bool:
    value = data.get(key, default)
    if not isinstance(value, bool):
        raise RequestError(f"'{key}' must be true or false")
    return value


def _string(data: dict, key: str, default: str) -> str:
    value = data.get(key, default)
    if not isinstance(value, str):
        raise RequestError(f"'{key}' must be a string")
    return value


def is_loopback(host: str) -> bool:
    if host in ("localhost",):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def host_port(host: str, port: int) -> str:
    """``host:port``, with an IPv6 address in brackets (``[::1]:8765``)."""
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"{host}:{port}"


def http_url(host: str, port: int, path: str = "") -> str:
    """``http://host:port/path``, with an IPv6 address in brackets."""
    return f"http://{host_port(host, port)}{path}"


def _error(exc: Exception) -> JSONResponse:
    status = 409 if isinstance(exc, (ConflictError, RobotError)) else 400
    if isinstance(exc, RequestError):
        status = exc.status
    return JSONResponse({"error": str(exc)}, status_code=status)


def create_app(session: Session, *, token: str | None = None, loopback_only: bool = True,
               max_fps: float = 20.0, history_db: str | None = None) -> Starlette:
    """The application for ``session``. ``token``: required on every state-changing request
    when set. ``loopback_only``: refuse requests whose Host header is not loopback.
    ``history_db``: the calibration history shown on ``/history`` (default: the default
    store, see viscal.history.store)."""

    if not max_fps > 0:  # also refuses NaN
        raise ViscalError(f"the live frame-rate cap must be positive (frames/s), got {max_fps}")
    closing = threading.Event()  # set by Server on exit: the event streams end

    def authorised(request: Request) -> JSONResponse | None:
        if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
            return JSONResponse({"error": "state-changing requests must be application/json"},
                                status_code=415)
        if token is not None:
            given = request.headers.get(TOKEN_HEADER, "")
            if not hmac.compare_digest(given.encode(), token.encode()):
                return JSONResponse({"error": "missing or wrong token (X-Viscal-Token)"},
                                    status_code=403)
        return None

    async def body(request: Request) -> dict:
        declared = request.headers.get("content-length", "")
        if declared.isdigit() and int(declared) > MAX_BODY:
            raise RequestError(f"the request body exceeds {MAX_BODY} bytes", 413)
        from starlette.requests import ClientDisconnect

        raw = bytearray()
        try:
            async for chunk in request.stream():  # read no more than the limit (and a byte)
                raw += chunk
                if len(raw) > MAX_BODY:
                    break
        except ClientDisconnect:  # closed before its announced body came: nobody to answer
            raise RequestError("the client went away before sending its whole body") from None
        return parse_body(bytes(raw))

    def post(fn):
        async def handler(request: Request):
            denied = authorised(request)
            if denied is not None:
                return denied
            try:
                data = await body(request)
                return JSONResponse(await fn(request, data))
            except ViscalError as exc:
                return _error(exc)
        return handler

    def get(fn):
        async def handler(request: Request):
            try:
                out = await fn(request)
            except ViscalError as exc:
                return _error(exc)
            return out if isinstance(out, Response) else JSONResponse(out)
        return handler

    def index(request: Request, n_key: str = "i") -> int:
        text = request.path_params.get(n_key, "")
        if not INDEX.fullmatch(text):
            raise RequestError("the sample index must be an integer")
        return int(text)

    # ----- pages and static files -----------------------------------------------------
    async def root(request):
        return RedirectResponse("/live")

    async def page(request):
        name = getattr(session, "pages", PAGES)[request.url.path.strip("/")]  # board: its own
        return FileResponse(STATIC / name, media_type="text/html",
                            headers={"Cache-Control": "no-store"})

    async def static(request):
        name = request.path_params["name"]
        if not STATIC_NAME.fullmatch(name):  # NUL, separators, dot files: never a file here
            return JSONResponse({"error": "not found"}, status_code=404)
        path = (STATIC / name).resolve()
        if path.parent != STATIC.resolve() or not path.is_file():
            return JSONResponse({"error": "not found"}, status_code=404)
        return FileResponse(path, headers={"Cache-Control": "no-store"})

    # ----- read-only API --------------------------------------------------------------
    @get
    async def state(request):
        return {**session.state(), "token_required": token is not None}

    @get
    async def frame(request):
        jpeg, info = await run_in_threadpool(session.live_frame)
        return Response(jpeg, media_type="image/jpeg",
                        headers={"Cache-Control": "no-store",
                                 "X-Viscal-Info": json.dumps(info, separators=(",", ":"))})

    async def live_stream(request: Request):
        period = 1.0 / max_fps

        async def events():
            session.live_client(+1)
            try:
                n = 0
                while not closing.is_set():
                    t0 = time.perf_counter()
                    try:
                        jpeg, info = await run_in_threadpool(session.live_frame)
                    except ViscalError as exc:
                        yield f"event: problem\ndata: {json.dumps({'error': str(exc)})}\n\n"
                        await asyncio.sleep(1.0)
                        continue
                    n += 1
                    info["frame"] = n
                    info["image"] = base64.b64encode(jpeg).decode("ascii")
                    yield f"data: {json.dumps(info, separators=(',', ':'))}\n\n"
                    await asyncio.sleep(max(0.0, period - (time.perf_counter() - t0)))
            finally:
                session.live_client(-1)
        return StreamingResponse(events(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})

    async def events_stream(request: Request):
        async def events():
            last = None
            while not closing.is_set():
                now = (session.set_version, session.model_version)
                if now != last:
                    last = now
                    data = {"set_version": now[0], "model_version": now[1],
                            "job": session.job.as_dict(), "updated_note": session.updated_note}
                    yield f"data: {json.dumps(data)}\n\n"
                await asyncio.sleep(0.2)
        return StreamingResponse(events(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store"})

    @get
    async def set_summary(request):
        return await run_in_threadpool(session.summary)

    @get
    async def sample(request):
        return await run_in_threadpool(session.sample, index(request))

    @get
    async def sample_image(request):
        jpeg = await run_in_threadpool(session.sample_image, index(request))
        return Response(jpeg, media_type="image/jpeg", headers={"Cache-Control": "no-store"})

    # ----- state-changing API ----------------------------------------------------------
    @post
    async def log(request, data):
        return await run_in_threadpool(session.log_sample)

    @post
    async def move(request, data):
        if "sample" in data and "q" in data:
            raise RequestError("give either 'q' or 'sample', not both")
        if "sample" in data:
            i = _integer(data["sample"], "'sample'")
            return await run_in_threadpool(session.move_to_sample, i)
        q = data.get("q")
        if isinstance(q, dict):
            q = {str(k): _number(v, f"'q' angle of {k!r} (rad)") for k, v in q.items()}
        elif isinstance(q, list):
            q = [_number(v, "each 'q' angle (rad)") for v in q]
        else:
            raise ViscalError("give 'q' (joint angles, rad) or 'sample' (an index)")
        return await run_in_threadpool(session.move, q)

    @post
    async def set_valid(request, data):
        if "valid" not in data:
            raise RequestError("'valid' must be true or false")
        valid = _boolean(data, "valid", False)
        return await run_in_threadpool(session.set_valid, index(request), valid,
                                       _string(data, "reason", ""))

    @post
    async def remeasure(request, data):
        return await run_in_threadpool(session.remeasure, index(request))

    @post
    async def start_collect(request, data):
        return await run_in_threadpool(session.start_collection,
                                       _boolean(data, "resume", False))

    @post
    async def live_target(request, data):
        return await run_in_threadpool(session.set_target, _string(data, "target", ""))

    @post
    async def calibrate(request, data):
        modes = getattr(session, "modes", ("daily", "full", "complete"))  # a board session's own
        mode = _string(data, "mode", modes[0])
        if mode not in modes:
            raise ViscalError(f"unknown mode {mode!r} ({', '.join(modes)})")
        return await run_in_threadpool(session.calibrate, mode)

    from viscal.ui.board_routes import routes as board_routes
    from viscal.ui.history_routes import routes as history_routes
    routes = [
        Route("/", root),
        *[Route(f"/{p}", page) for p in PAGES if p != "history"],
        *history_routes(history_db, page),
        Route("/static/{name}", static),
        Route("/api/state", state),
        Route("/api/live/frame.jpg", frame),
        Route("/api/live/stream", live_stream),
        Route("/api/events", events_stream),
        Route("/api/set", set_summary),
        Route("/api/set/{i}", sample),
        Route("/api/set/{i}/image.jpg", sample_image),
        Route("/api/live/log", log, methods=["POST"]),
        Route("/api/robot/move", move, methods=["POST"]),
        Route("/api/set/{i}/valid", set_valid, methods=["POST"]),
        Route("/api/set/{i}/remeasure", remeasure, methods=["POST"]),
        Route("/api/collect", start_collect, methods=["POST"]),
        Route("/api/calibrate", calibrate, methods=["POST"]),
        Route("/api/live/target", live_target, methods=["POST"]),
        *board_routes(session, get, index),
    ]
    app = Starlette(routes=routes)
    app.state.closing = closing
    if loopback_only:
        from starlette.middleware.trustedhost import TrustedHostMiddleware
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=["127.0.0.1", "localhost", "[::1]", "::1"])
    return app


def check_bind(host: str, token: str | None) -> None:
    """Binding anything but loopback needs a token."""
    if not is_loopback(host) and not token:
        raise ViscalError(f"binding {host} exposes the robot to the network: give --token "
                          "(every state-changing request must then carry it)")
    if token is not None and len(token) < 8:
        raise ViscalError("--token must be at least 8 characters")


class Server:
    """uvicorn in a background thread (tests, benchmarks): ``with Server(app) as s: s.url``."""

    def __init__(self, app, host: str = "127.0.0.1", port: int = 0):
        import socket

        import uvicorn

        self._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind((host.strip("[]"), port))
        except OSError as exc:
            self._sock.close()
            raise ViscalError(f"cannot listen on {host_port(host, port)}: "
                              f"{exc.strerror or exc}") from None
        self.port = self._sock.getsockname()[1]
        self.host = host
        self.url = http_url(host, self.port)
        config = uvicorn.Config(app, log_level="warning", lifespan="off",
                                timeout_graceful_shutdown=1)
        self.server = uvicorn.Server(config)
        self.app = app
        self._thread = None

    def __enter__(self):
        import threading

        self._thread = threading.Thread(target=self.server.run,
                                        kwargs={"sockets": [self._sock]}, daemon=True)
        self._thread.start()
        t0 = time.monotonic()
        while not self.server.started:
            if time.monotonic() - t0 > 10 or not self._thread.is_alive():
                raise RuntimeError("the server did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc):
        closing = getattr(getattr(self.app, "state", None), "closing", None)
        if closing is not None:
            closing.set()
            time.sleep(0.3)  # the event streams see it and end
        self.server.should_exit = True
        self._thread.join(timeout=10)
        self._sock.close()
