"""The HTTP side: a Starlette (ASGI) app over a `Service`.

- ``GET /``: the page (``static/index.html``: plain HTML, CSS and JS, no build step, no CDN).
- ``GET /api/health``, ``/api/heads``, ``/api/voices``: JSON.
- ``POST /api/render``: JSON ``{"text": …}`` or a multipart form with an ``audio`` file and its
  ``transcript`` or ``alignment`` file → the whole mp4 (``Content-Disposition: attachment``).
- ``POST /api/stream``: the same inputs → fragmented mp4 (``jaxtalk.serve._stream``), sent as it
  is encoded; the page plays it through Media Source Extensions.

Both POSTs carry the utterance's phones, visemes and words in the ``X-Jaxtalk-Timeline`` header
(the JSON of `jaxtalk.speech.timeline`, ASCII). Errors are JSON ``{"error": message, "field":
name}``: 400 for a bad field, 413 for an upload over the limit, 415 for a body that is neither JSON
nor a form, 429 when the queue is full (with ``Retry-After``).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Awaitable, Callable

from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from jaxtalk._version import __version__
from jaxtalk.serve import _stream
from jaxtalk.serve._service import DEFAULT_RATE, DEFAULT_VOICE, RATES, Busy, FieldError, Service, Upload

#: A JSON body's limit (the text's own limit is the service's ``max_chars``).
MAX_JSON = 64 * 1024
#: Room for a multipart body's boundaries and headers, over the upload limit.
FORM_OVERHEAD = 64 * 1024

log = logging.getLogger("jaxtalk.serve")


class _TooLarge(Exception):
    pass


def _error(status: int, message: str, field: str | None = None, headers: dict | None = None) -> JSONResponse:
    return JSONResponse({"error": message, "field": field}, status_code=status, headers=headers)


def _too_large(max_upload: int) -> JSONResponse:
    return _error(413, f"audio: the upload is over the limit of {max_upload / 2**20:g} MB", "audio")


def _timeline_header(timeline: dict) -> str:
    return json.dumps(timeline, separators=(",", ":"), ensure_ascii=True)


def create_app(service: Service) -> Starlette:
    """The ASGI app serving `service`: the page, its files and the API."""
    from importlib import resources

    static = resources.files("jaxtalk.serve") / "static"

    def api(handler: Callable[[Request], Awaitable[Response]]):
        async def wrapped(request: Request) -> Response:
            try:
                return await handler(request)
            except FieldError as err:
                status = 415 if err.field == "content-type" else 400
                return _error(status, str(err), err.field)
            except _TooLarge:
                return _too_large(service.limits.max_upload)
            except Busy as err:
                return _error(429, str(err), None, {"Retry-After": "1"})
            except Exception as err:  # a bug or a failed engine: logged, and said in one line
                log.exception("request failed")
                return _error(500, f"internal error: {type(err).__name__}: {err}")

        return wrapped

    async def fields(request: Request) -> dict:
        ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
        if ctype == "application/json":
            body = await request.body()
            if len(body) > MAX_JSON:
                raise FieldError("body", f"body: expected at most {MAX_JSON} bytes of JSON, got {len(body)}")
            try:
                data = json.loads(body)
            except (UnicodeDecodeError, json.JSONDecodeError) as err:
                raise FieldError("body", f"body: not valid JSON ({err})") from None
            if not isinstance(data, dict):
                raise FieldError("body", f"body: expected a JSON object, got {type(data).__name__}")
            return data
        if ctype in ("multipart/form-data", "application/x-www-form-urlencoded"):
            try:
                form = await request.form(max_files=2, max_fields=16, max_part_size=MAX_JSON)
            except HTTPException as err:
                raise FieldError("body", f"body: {err.detail}") from None
            out: dict = {}
            try:
                for key, value in form.multi_items():
                    if key in out:
                        raise FieldError(key, f"{key}: given more than once")
                    if isinstance(value, str):
                        out[key] = value
                    else:
                        out[key] = Upload(value.filename or key, await value.read())
            finally:
                await form.close()
            return out
        raise FieldError(
            "content-type",
            f"content-type: expected application/json or multipart/form-data, got {ctype or 'none'!r}",
        )

    async def index(request: Request) -> Response:
        return FileResponse(str(static / "index.html"), media_type="text/html; charset=utf-8")

    @api
    async def health(request: Request) -> Response:
        return JSONResponse({**service.health(), "version": __version__})

    @api
    async def heads(request: Request) -> Response:
        return JSONResponse(service.describe_heads())

    @api
    async def voices(request: Request) -> Response:
        limits = service.limits
        rate = {"min": RATES[0], "max": RATES[1], "default": DEFAULT_RATE}
        return JSONResponse({"voices": service.voices, "default": DEFAULT_VOICE, "rate": rate,
                             "max_chars": limits.max_chars, "max_upload": limits.max_upload})  # fmt: skip

    @api
    async def render(request: Request) -> Response:
        req = service.check(await fields(request))
        data, timeline = await service.render(req)
        headers = {"Content-Disposition": 'attachment; filename="jaxtalk.mp4"',
                   "X-Jaxtalk-Timeline": _timeline_header(timeline), "Cache-Control": "no-store"}  # fmt: skip
        return Response(data, media_type="video/mp4", headers=headers)

    @api
    async def stream(request: Request) -> Response:
        req = service.check(await fields(request))
        timeline, body = await service.stream(req)
        headers = {"X-Jaxtalk-Timeline": _timeline_header(timeline), "X-Jaxtalk-Mime": _stream.MIME,
                   "Cache-Control": "no-store"}  # fmt: skip
        return StreamingResponse(body, media_type="video/mp4", headers=headers)

    async def not_found(request: Request, exc: HTTPException) -> Response:
        if request.url.path.startswith("/api/"):
            return _error(exc.status_code, f"{request.method} {request.url.path}: {exc.detail}")
        return Response(exc.detail, status_code=exc.status_code, media_type="text/plain")

    routes = [
        Route("/", index),
        Route("/api/health", health),
        Route("/api/heads", heads),
        Route("/api/voices", voices),
        Route("/api/render", render, methods=["POST"]),
        Route("/api/stream", stream, methods=["POST"]),
        Mount("/static", StaticFiles(directory=str(static)), name="static"),
    ]
    app = Starlette(routes=routes, exception_handlers={HTTPException: not_found})
    return _limit_body(app, service.limits.max_upload)


def _limit_body(app, max_upload: int):
    """ASGI middleware: a body over `max_upload` bytes (and room for a form's headers) is refused
    with 413, by its Content-Length at once, or while it arrives when it has none."""

    limit = max_upload + FORM_OVERHEAD

    async def limited(scope, receive, send):
        if scope["type"] != "http":
            return await app(scope, receive, send)
        length = dict(scope.get("headers", [])).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > limit:
            return await _too_large(max_upload)(scope, receive, send)
        seen = 0

        async def counted():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise _TooLarge
            return message

        return await app(scope, counted, send)

    limited.app = app  # the Starlette app, for whoever wants its routes
    return limited
