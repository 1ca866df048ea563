"""Helpers of the ``las2 serve`` tests (an importable module: test modules cannot import conftest)."""

from __future__ import annotations

import argparse
import io

import numpy as np
from PIL import Image


def serve_args(*argv: str) -> argparse.Namespace:
    """``las2 serve`` arguments parsed by the real CLI parser."""
    from las2.cli import build_parser

    return build_parser().parse_args(["serve", "--device", "cpu", *argv])


def textured_pair(height: int = 64, width: int = 128, shift: int = 4, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A random-texture pair whose right view is the left shifted by ``shift`` px (disparity ≈ shift)."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, (height // 4 + 1, width // 4 + 2, 3), dtype=np.uint8)
    left = np.asarray(Image.fromarray(coarse).resize((width + 8, height + 4), Image.BILINEAR))[:height]
    noise = rng.integers(-20, 21, left.shape)
    left = np.clip(left.astype(int) + noise, 0, 255).astype(np.uint8)
    right = np.roll(left, -shift, axis=1)
    return np.ascontiguousarray(left[:, :width]), np.ascontiguousarray(right[:, :width])


def png_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


class ServerThread:
    """``las2 serve``'s app on a free localhost port, run by uvicorn in a background thread (a context manager;
    ``url`` is ``http://127.0.0.1:PORT``)."""

    def __init__(self, app) -> None:
        import socket

        import uvicorn

        self.socket = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.socket.bind(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.socket.getsockname()[1]}"
        self.server = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
        self.thread = None

    def __enter__(self) -> ServerThread:
        import threading
        import time

        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.socket]}, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("the test server did not start")
            time.sleep(0.05)
        return self

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)
        self.socket.close()
