"""Limits of ``las2 serve`` and the check that its extra is installed (no web framework is imported here)."""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

from las2.errors import Las2Error

DEFAULT_MAX_UPLOAD_MB = 64.0
"""Largest request body (MB = 10^6 bytes, all uploaded files together) the server reads; larger ones get 413."""

DEFAULT_MAX_MEGAPIXELS = 9.0
"""Largest view (megapixels, width × height / 10^6; 3840×2160 fits) the server decodes; larger ones get 413."""

RESULT_SLOTS = 4
"""How many results of ``format=json`` requests stay downloadable under ``/api/result/ID/…`` (oldest dropped)."""

VIEW_POINTS = 200_000
"""Most points the page's 3-D view receives (the disparity map is subsampled on a regular grid above that)."""


@dataclass(frozen=True)
class ServeSettings:
    """What one server accepts and keeps.

    Attributes:
        max_upload_bytes: largest request body, bytes.
        max_pixels: largest view, pixels (width × height).
        result_slots: results kept for the page's downloads.
        view_points: most points sent to the 3-D view.
        concurrency: requests decoded and encoded at the same time (model calls run one at a time).
    """

    max_upload_bytes: int = int(DEFAULT_MAX_UPLOAD_MB * 1e6)
    max_pixels: int = int(DEFAULT_MAX_MEGAPIXELS * 1e6)
    result_slots: int = RESULT_SLOTS
    view_points: int = VIEW_POINTS
    concurrency: int = 2


def require_serve() -> tuple[ModuleType, ModuleType]:
    """Import FastAPI and uvicorn (and check python-multipart), or raise one :class:`Las2Error` naming the extra."""
    try:
        import fastapi
        import python_multipart  # noqa: F401  (FastAPI reads uploads with it)
        import uvicorn
    except ImportError as exc:
        raise Las2Error(
            f'las2 serve needs FastAPI, uvicorn and python-multipart ({exc.name} is missing): pip install "las2[serve]"'
        ) from None
    return fastapi, uvicorn
