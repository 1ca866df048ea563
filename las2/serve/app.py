"""The FastAPI application of ``las2 serve``: the page, ``/api/health``, ``/api/disparity`` and stored results.

Build it with :func:`create_app` over one matcher (``las2 serve`` does, and the tests do with FastAPI's test
client). Bad input gets a 4xx answer ``{"error": "las2: error: …"}`` with the CLI's one-line message; the server
goes on serving. Model calls are serialised by one lock; at most ``settings.concurrency`` requests are read and
encoded at a time, so memory stays bounded under load.
"""

import tempfile
import threading
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import FastAPI, File, HTTPException, Query, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from las2.errors import Las2Error
from las2.serve.pairs import (
    FILE_NAMES,
    MEDIA_TYPES,
    Options,
    ResultStore,
    TooLarge,
    Uploads,
    describe_matcher,
    encode,
    predict_pair,
    summary,
    view_points,
)
from las2.serve.settings import ServeSettings

STATIC = Path(__file__).resolve().parent / "static"

Format = Literal["png16", "pfm", "npy", "color", "conf", "ply", "json"]
OutputKind = Literal["png16", "pfm", "npy", "color", "conf", "ply", "points"]


def error_response(status: int, message: str) -> JSONResponse:
    """``{"error": "las2: error: <message>"}``: the line the CLI prints, as the answer to a bad request."""
    return JSONResponse({"error": f"las2: error: {message}"}, status_code=status)


class BodyLimit:
    """ASGI middleware: a request body over ``max_bytes`` gets 413 (by its Content-Length, or while it streams)."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    def message(self) -> str:
        return (
            f"the upload is larger than this server's limit of {self.max_bytes / 1e6:g} MB (las2 serve --max-upload-mb)"
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.max_bytes:
            await error_response(413, self.message())(scope, receive, send)
            return
        seen = 0
        started = False

        async def counted() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:  # an HTTPException: FastAPI passes it on while it reads the form
                    raise HTTPException(413, self.message())
            return message

        async def tracked(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted, tracked)
        except HTTPException as exc:
            if started:
                raise
            await error_response(exc.status_code, str(exc.detail))(scope, receive, send)


def _validation_message(exc: RequestValidationError) -> str:
    """One line for FastAPI's validation errors: ``name: what is wrong`` for each."""
    parts = []
    for error in exc.errors():
        location = [str(p) for p in error.get("loc", ()) if p not in ("query", "body")]
        parts.append(f"{'.'.join(location) or 'request'}: {error.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid request"


def create_app(matcher: Any, settings: ServeSettings | None = None) -> FastAPI:
    """The application over ``matcher`` (a :class:`las2.StereoMatcher` or anything with its ``predict``)."""
    settings = settings or ServeSettings()
    model_lock = threading.Lock()
    slots = threading.BoundedSemaphore(max(1, settings.concurrency))
    store = ResultStore(settings.result_slots)
    app = FastAPI(  # no /docs or /redoc pages: they load their scripts from a CDN; /openapi.json stays
        docs_url=None,
        redoc_url=None,
        title="las2 serve",
        version=describe_matcher(matcher)["version"],
        description=(
            "Disparity from rectified stereo pairs with one loaded LAS2 model. Bad input gets a 4xx answer "
            '`{"error": "las2: error: …"}` with the message `las2 predict` prints.'
        ),
    )
    app.add_middleware(BodyLimit, max_bytes=settings.max_upload_bytes)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.exception_handler(Las2Error)
    async def las2_error(_request: Request, exc: Las2Error) -> JSONResponse:
        return error_response(413 if isinstance(exc, TooLarge) else 400, str(exc))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return error_response(exc.status_code, str(exc.detail))

    @app.exception_handler(RequestValidationError)
    async def invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        return error_response(400, _validation_message(exc))

    @app.get("/", include_in_schema=False)
    def page() -> FileResponse:
        return FileResponse(STATIC / "index.html", media_type="text/html")

    @app.get("/api/health", summary="The model this server runs")
    def health() -> dict[str, Any]:
        """Model name, weights, device, precision and the las2 version, with the server's upload limits."""
        return {
            "status": "ok",
            **describe_matcher(matcher),
            "max_upload_mb": settings.max_upload_bytes / 1e6,
            "max_megapixels": settings.max_pixels / 1e6,
        }

    @app.get("/api/colorbar.png", summary="The colour map of the colour outputs", include_in_schema=False)
    def colorbar() -> Response:
        from io import BytesIO

        from PIL import Image

        from las2.outputs import turbo

        buffer = BytesIO()
        Image.fromarray(turbo(np.linspace(0.0, 1.0, 256))[None]).save(buffer, format="PNG")
        return Response(buffer.getvalue(), media_type="image/png", headers={"Cache-Control": "max-age=3600"})

    @app.post("/api/disparity", summary="Disparity of one stereo pair")
    def disparity(
        left: Annotated[UploadFile | None, File(description="left view (PNG, JPEG, WebP, PPM, BMP, TIFF)")] = None,
        right: Annotated[UploadFile | None, File(description="right view, the size of the left")] = None,
        sbs: Annotated[UploadFile | None, File(description="one side-by-side frame instead of left and right")] = None,
        calib: Annotated[
            UploadFile | None, File(description="rectified camera for ply: Middlebury/ETH3D calib.txt or KITTI calib")
        ] = None,
        rectify: Annotated[
            list[UploadFile] | None,
            File(description="calibration of an unrectified rig (OpenCV YAML/JSON, ROS camera_info, KITTI raw)"),
        ] = None,
        format: Annotated[Format, Query(description="what to return")] = "png16",
        max_disp: Annotated[float | None, Query(description="largest disparity in the scene (px); picks scale")] = None,
        scale: Annotated[float | None, Query(description="run on the pair resized by this factor (1/16..1)")] = None,
        fx: Annotated[float | None, Query(description="focal length x (px)")] = None,
        fy: Annotated[float | None, Query(description="focal length y (px; default fx)")] = None,
        cx: Annotated[float | None, Query(description="principal point x (px)")] = None,
        cy: Annotated[float | None, Query(description="principal point y (px)")] = None,
        baseline: Annotated[float | None, Query(description="baseline (metres)")] = None,
        doffs: Annotated[float, Query(description="cx_right - cx_left (px)")] = 0.0,
        max_depth: Annotated[float | None, Query(description="drop points farther than this (metres)")] = None,
        vmin: Annotated[float | None, Query(description="disparity of the coldest colour (px)")] = None,
        vmax: Annotated[float | None, Query(description="disparity of the hottest colour (px)")] = None,
        alpha: Annotated[float, Query(description="rectification scaling, as las2 predict --alpha")] = 0.0,
        calib_units: Annotated[Literal["m", "cm", "mm"], Query(description="unit of T in a rectify file")] = "m",
    ) -> Response:
        """Multipart ``left`` and ``right`` (or ``sbs``); returns the ``format`` file of ``las2 predict``
        (``png16`` has the same bytes) or, for ``json``, the shape, range, timings and model, with an ``id``
        whose files stay downloadable under ``/api/result/ID/KIND`` for a while."""
        options = Options(max_disp, scale, fx, fy, cx, cy, baseline, doffs, max_depth, vmin, vmax, alpha, calib_units)
        with slots, tempfile.TemporaryDirectory(prefix="las2-serve-") as folder:
            uploads = Uploads(Path(folder))
            given = {"left": [left], "right": [right], "sbs": [sbs], "calib": [calib], "rectify": rectify or []}
            for name, files in given.items():
                for upload in files:
                    if upload is not None and (upload.filename or upload.size):
                        uploads.save(name, upload.filename, upload.file)
            try:
                result = predict_pair(matcher, uploads, options, format, settings.max_pixels, model_lock)
                if format == "json":
                    return JSONResponse(summary(result, matcher, store.add(result)))
                data = encode(result, format)
            except Las2Error as exc:
                exc.args = (uploads.clean(str(exc)),)
                raise
        name = FILE_NAMES[format].format(stem=result.stem)
        return Response(
            data,
            media_type=MEDIA_TYPES.get(format, "application/octet-stream"),
            headers={
                "Content-Disposition": f'attachment; filename="{name}"',
                "X-Las2-Timings": ",".join(f"{k}={v:.4f}" for k, v in result.timings.items()),
            },
        )

    @app.get("/api/result/{key}/{kind}", summary="A file of a stored json result")
    def stored(key: str, kind: OutputKind) -> Response:
        """One output of a ``format=json`` result (the last few are kept); ``points`` is the page's point cloud."""
        result = store.get(key)
        if result is None:
            return error_response(404, "no such result (the server keeps only the last few): predict the pair again")
        if kind == "points":
            data, metric = view_points(result, settings.view_points)
            return Response(data, media_type="application/octet-stream", headers={"X-Las2-Metric": str(metric)})
        with slots:
            data = encode(result, kind)
        name = FILE_NAMES[kind].format(stem=result.stem)
        disposition = "inline" if kind in ("color", "conf") else "attachment"
        return Response(
            data,
            media_type=MEDIA_TYPES.get(kind, "application/octet-stream"),
            headers={"Content-Disposition": f'{disposition}; filename="{name}"'},
        )

    app.state.store = store
    app.state.settings = settings
    return app
