"""Fixtures of the ``las2 serve`` tests: the shipped LAS2-S on small pairs, and the app over it."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from PIL import Image
from serve_helpers import serve_args, textured_pair


@pytest.fixture(scope="session")
def matcher():
    """The matcher ``las2 serve --model las2-s`` builds (shipped weights, CPU, default options)."""
    from las2.commands.common import build_matcher

    return build_matcher(serve_args("--model", "las2-s"))


@pytest.fixture(scope="session")
def pair_files(tmp_path_factory) -> tuple[Path, Path]:
    """``left.png`` and ``right.png`` of a 64×128 textured pair."""
    folder = tmp_path_factory.mktemp("pair")
    left, right = textured_pair()
    Image.fromarray(left).save(folder / "left.png")
    Image.fromarray(right).save(folder / "right.png")
    return folder / "left.png", folder / "right.png"


@pytest.fixture(scope="session")
def make_client(matcher) -> Iterator[Callable[..., object]]:
    """``make_client(**settings)``: FastAPI's test client over the app with those :class:`ServeSettings`."""
    import warnings

    pytest.importorskip("fastapi", reason="las2 serve needs the [serve] extra (FastAPI)")
    pytest.importorskip("httpx", reason="FastAPI's test client needs httpx")
    with warnings.catch_warnings():  # newer Starlette prefers httpx2 and warns about httpx, which it still runs
        warnings.filterwarnings("ignore", message=".*httpx")
        from fastapi.testclient import TestClient

    from las2.serve.app import create_app
    from las2.serve.settings import ServeSettings

    clients = []

    def make(**settings) -> TestClient:
        client = TestClient(create_app(matcher, ServeSettings(**settings)))
        client.__enter__()
        clients.append(client)
        return client

    yield make
    for client in clients:
        client.__exit__(None, None, None)


@pytest.fixture(scope="session")
def client(make_client):
    return make_client()
