"""A bounded load run of ``las2 serve`` on localhost, and the time the page takes to show a pair.

Load (default): starts ``las2 serve`` as its own process on a free port, sends ``--warmup`` requests (not
counted, at the same concurrency), then ``--requests`` requests of ``POST /api/disparity?format=png16``,
``--concurrency`` at a time, each with the same pair (scikit-image's Motorcycle resized and cropped to ``--size``).
Reported: p50 / p95 / max latency (seconds a request), requests per second, errors (any answer but 200 with the
expected bytes; goal 0) and the server's resident memory (VmRSS, MB) after start-up, after the warm-up, every 25
requests and at the end (goal: flat).

Page (``--browser``): the page in headless Chromium (Playwright driving the system's ``chromium``), a pair of
``--size`` uploaded ``--page-runs`` times; reported: seconds from pressing the button to the disparity, confidence
and 3-D view shown (the page's own clock), the first run included (the first call at a size builds the model's
kernels for it).

Usage::

    python benchmarks/serve_load.py                                     # 200 requests, 4 at a time, 640x360
    python benchmarks/serve_load.py --requests 200 --concurrency 4 --size 1280x720 --json load.json
    python benchmarks/serve_load.py --browser --size 1280x720 --page-runs 3
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np


def motorcycle(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """scikit-image's Motorcycle pair scaled to cover width×height, then centre-cropped (uint8 RGB)."""
    from PIL import Image
    from skimage.data import stereo_motorcycle

    left, right, _ = stereo_motorcycle()
    factor = max(width / left.shape[1], height / left.shape[0])
    size = (round(left.shape[1] * factor), round(left.shape[0] * factor))
    views = []
    for view in (left, right):
        image = np.asarray(Image.fromarray(view).resize(size, Image.BICUBIC))
        top, lft = (image.shape[0] - height) // 2, (image.shape[1] - width) // 2
        views.append(np.ascontiguousarray(image[top : top + height, lft : lft + width]))
    return views[0], views[1]


def png(array: np.ndarray) -> bytes:
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


def multipart(files: dict[str, tuple[str, bytes]]) -> tuple[bytes, str]:
    """A multipart/form-data body of ``files`` (field → (file name, bytes)) and its content type."""
    boundary = uuid.uuid4().hex
    parts = []
    for field, (name, data) in files.items():
        head = f'--{boundary}\r\nContent-Disposition: form-data; name="{field}"; filename="{name}"\r\n'
        parts.append(head.encode() + b"Content-Type: image/png\r\n\r\n" + data + b"\r\n")
    return b"".join(parts) + f"--{boundary}--\r\n".encode(), f"multipart/form-data; boundary={boundary}"


def rss_mb(pid: int) -> float:
    """Resident set size (MB) of process ``pid``, from /proc."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(args: argparse.Namespace) -> tuple[subprocess.Popen, str]:
    """``las2 serve`` in its own process; returns it and its URL once ``/api/health`` answers."""
    port = free_port()
    command = [sys.executable, "-m", "las2.cli", "serve", "--port", str(port), "--device", args.device]
    command += ["--weights", args.weights] + (["--model", args.model] if args.model else [])
    command += ["--threads", str(args.threads)] if args.threads else []
    server = subprocess.Popen(command)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 300
    while True:
        try:
            with urllib.request.urlopen(url + "/api/health", timeout=5) as answer:
                print("server:", json.loads(answer.read()), file=sys.stderr)
                return server, url
        except OSError:
            if server.poll() is not None or time.monotonic() > deadline:
                server.kill()
                raise SystemExit("las2 serve did not start") from None
            time.sleep(0.5)


def post(url: str, body: bytes, content_type: str) -> tuple[int, bytes, float]:
    start = time.perf_counter()
    request = urllib.request.Request(url, data=body, method="POST", headers={"Content-Type": content_type})
    try:
        with urllib.request.urlopen(request, timeout=600) as answer:
            return answer.status, answer.read(), time.perf_counter() - start
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read(), time.perf_counter() - start
    except OSError as exc:
        return -1, str(exc).encode(), time.perf_counter() - start


def load_run(args: argparse.Namespace, server: subprocess.Popen, url: str) -> dict:
    width, height = args.width, args.height
    body, content_type = multipart({"left": ("left.png", png(args.left)), "right": ("right.png", png(args.right))})
    endpoint = url + "/api/disparity?format=png16"
    rss = {"after_start": rss_mb(server.pid)}
    status, expected, _ = post(endpoint, body, content_type)
    if status != 200:
        raise SystemExit(f"the first request failed ({status}): {expected[:300]!r}")
    with ThreadPoolExecutor(args.concurrency) as pool:  # at the measured concurrency: its buffers and threads
        list(pool.map(lambda _: post(endpoint, body, content_type), range(max(0, args.warmup - 1))))
    rss["after_warmup"] = rss_mb(server.pid)
    errors, latencies, samples = 0, [], []
    start = time.perf_counter()

    def one(i: int) -> tuple[int, bytes, float]:
        result = post(endpoint, body, content_type)
        if i % 25 == 0:
            samples.append((i, rss_mb(server.pid)))
        return result

    with ThreadPoolExecutor(args.concurrency) as pool:
        for status, data, seconds in pool.map(one, range(args.requests)):
            latencies.append(seconds)
            if status != 200 or data != expected:
                errors += 1
                print(f"error: {status} {data[:200]!r}", file=sys.stderr)
    wall = time.perf_counter() - start
    rss["end"] = rss_mb(server.pid)
    lat = np.asarray(latencies)
    return {
        "size": f"{width}x{height}",
        "requests": args.requests,
        "concurrency": args.concurrency,
        "p50_s": float(np.percentile(lat, 50)),
        "p95_s": float(np.percentile(lat, 95)),
        "max_s": float(lat.max()),
        "requests_per_s": args.requests / wall,
        "errors": errors,
        "rss_mb": rss,
        "rss_samples_mb": [round(v, 1) for _, v in sorted(samples)],
    }


def page_run(args: argparse.Namespace, url: str) -> dict:
    import shutil

    from PIL import Image
    from playwright.sync_api import sync_playwright

    executable = shutil.which("chromium") or shutil.which("chromium-browser")
    if executable is None:
        raise SystemExit("no chromium on PATH (apt-get install chromium)")
    seconds = []
    with tempfile.TemporaryDirectory() as folder, sync_playwright() as p:
        for name, view in (("left.png", args.left), ("right.png", args.right)):
            Image.fromarray(view).save(Path(folder) / name)
        browser = p.chromium.launch(executable_path=executable, headless=True, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.goto(url + "/")
        page.set_input_files("#left-file", str(Path(folder) / "left.png"))
        page.set_input_files("#right-file", str(Path(folder) / "right.png"))
        for _ in range(args.page_runs):
            page.click("#run")
            page.wait_for_selector("#results[data-shown]", state="attached", timeout=600_000)
            seconds.append(float(page.get_attribute("#results", "data-seconds")))
            print(f"page: shown in {seconds[-1]:.2f} s ({page.text_content('#timing')})", file=sys.stderr)
        browser.close()
    return {"size": f"{args.width}x{args.height}", "page_seconds": seconds}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=200)
    parser.add_argument("--concurrency", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=20, help="requests before the measured ones (default 20)")
    parser.add_argument("--size", default="640x360", help="WxH of the pair (default 640x360)")
    parser.add_argument("--model", default=None)
    parser.add_argument("--weights", default="default")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--browser", action="store_true", help="time the page in headless Chromium instead")
    parser.add_argument("--page-runs", type=int, default=3)
    parser.add_argument("--json", default=None, help="also write the numbers to this file")
    args = parser.parse_args()
    if args.requests > 10_000 or args.concurrency > 64:
        raise SystemExit("a bounded run: at most 10000 requests, 64 at a time")
    args.width, args.height = (int(v) for v in args.size.lower().split("x"))
    args.left, args.right = motorcycle(args.width, args.height)
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), "?")
    server, url = start_server(args)
    try:
        report = page_run(args, url) if args.browser else load_run(args, server, url)
    finally:
        server.terminate()
        server.wait(timeout=30)
    report["cpu"] = cpu
    print(json.dumps(report, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
