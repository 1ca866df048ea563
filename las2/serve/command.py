"""``las2 serve``: a local web page and HTTP API over one loaded model (FastAPI + uvicorn, ``las2[serve]``)."""

from __future__ import annotations

import argparse
import sys

from las2.commands.common import add_model_arguments, check_number
from las2.serve.settings import DEFAULT_MAX_MEGAPIXELS, DEFAULT_MAX_UPLOAD_MB, RESULT_SLOTS

NAME = "serve"
HELP = "a web page and an HTTP API for disparity on this machine, over one loaded model (needs las2[serve])"
DESCRIPTION = f"""\
Serve one loaded model: a page at http://HOST:PORT/ to drop in a stereo pair (or one side-by-side image) and look
at its disparity, confidence and 3-D point cloud, and an HTTP API for programs:

  POST /api/disparity   multipart left + right (or sbs); ?format=png16|pfm|npy|color|conf|ply|json,
                        max_disp, scale, fx/fy/cx/cy/baseline/doffs (or a calib upload) for ply
  GET  /api/health      model, weights, device, precision, version
  GET  /openapi.json    the OpenAPI schema: every field and option

Binds to 127.0.0.1 (this machine only) unless --host is given. Uploads are bounded: at most --max-upload-mb
(default {DEFAULT_MAX_UPLOAD_MB:g} MB) a request and --max-megapixels (default {DEFAULT_MAX_MEGAPIXELS:g} MP) a
view; larger ones get HTTP 413. Bad input gets HTTP 400 with the one-line message of `las2 predict`. The page needs
nothing from the internet. The last {RESULT_SLOTS} results of the page stay downloadable.

examples:
  las2 serve
  las2 serve --weights LAS2_M.pth --port 8080
  las2 serve --host 0.0.0.0          # reachable from other machines: anyone who can connect may use it
  curl -F left=@left.png -F right=@right.png "http://127.0.0.1:8000/api/disparity?format=png16" -o disp.png
"""

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_model_arguments(parser)
    server = parser.add_argument_group("server")
    server.add_argument(
        "--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)"
    )
    server.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    server.add_argument(
        "--max-upload-mb",
        type=float,
        default=DEFAULT_MAX_UPLOAD_MB,
        help=f"largest request body in MB, all files together (default {DEFAULT_MAX_UPLOAD_MB:g}); larger: HTTP 413",
    )
    server.add_argument(
        "--max-megapixels",
        type=float,
        default=DEFAULT_MAX_MEGAPIXELS,
        help=f"largest view in megapixels (default {DEFAULT_MAX_MEGAPIXELS:g}, e.g. 3840x2160); larger: HTTP 413",
    )


def run(args: argparse.Namespace) -> int:
    from las2.commands.common import build_matcher, check_model_options
    from las2.serve.settings import ServeSettings, require_serve

    check_model_options(args)
    check_number(args.port, "--port", ge=0, le=65535)
    check_number(args.max_upload_mb, "--max-upload-mb", gt=0, unit="MB")
    check_number(args.max_megapixels, "--max-megapixels", gt=0, unit="MP")
    _fastapi, uvicorn = require_serve()  # before the model loads: a missing extra fails at once
    from las2.serve.app import create_app

    matcher = build_matcher(args)
    settings = ServeSettings(max_upload_bytes=int(args.max_upload_mb * 1e6), max_pixels=int(args.max_megapixels * 1e6))
    app = create_app(matcher, settings)
    print(banner(args.host, args.port, matcher), file=sys.stderr, flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning")
    return 0


def banner(host: str, port: int, matcher: object) -> str:
    """The start-up lines: where the server listens, whether other machines can reach it, and the model."""
    shown = f"[{host}]" if ":" in host else host
    reach = (
        "reachable from this machine only; give --host to listen elsewhere"
        if host in LOCAL_HOSTS
        else "reachable from other machines too: anyone who can connect can use it"
    )
    return (
        f"las2 serve: model {getattr(matcher, 'model_name', '?')} on {getattr(matcher, 'device', '?')} "
        f"({getattr(matcher, 'precision', 'fp32')}), weights: {getattr(matcher, 'weights_description', '-')}\n"
        f"las2 serve: listening on http://{shown}:{port}/ ({reach}); Ctrl+C stops it"
    )
