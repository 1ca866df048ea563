"""``las2 serve``'s HTTP API through FastAPI's test client: the same files as ``las2 predict``, the CLI's message
for every bad input (and the next request still answered), concurrent requests, the page's assets and the
command itself."""

from __future__ import annotations

import io
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from serve_helpers import png_bytes, serve_args, textured_pair

pytest.importorskip("fastapi", reason="las2 serve needs the [serve] extra (FastAPI)")

STATIC = Path(__file__).resolve().parents[2] / "las2" / "serve" / "static"


def pair_upload(left: np.ndarray, right: np.ndarray, names: tuple[str, str] = ("left.png", "right.png")) -> dict:
    return {"left": (names[0], png_bytes(left)), "right": (names[1], png_bytes(right))}


def test_png16_is_byte_for_byte_what_las2_predict_writes(client, pair_files, tmp_path: Path) -> None:
    from las2.cli import main

    left, right = pair_files
    out = tmp_path / "out"
    argv = ["predict", str(left), str(right), "-o", str(out), "--model", "las2-s", "--device", "cpu"]
    assert main([*argv, "--save", "png16"]) == 0
    expected = (out / "left_disp.png").read_bytes()
    files = {"left": ("left.png", left.read_bytes()), "right": ("right.png", right.read_bytes())}
    response = client.post("/api/disparity", files=files)  # png16 is the default format
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/png"
    assert 'filename="left_disp.png"' in response.headers["content-disposition"]
    assert response.content == expected
    # and the other files of las2 predict too
    assert main([*argv, "--save", "pfm,npy,color"]) == 0
    for kind, name in (("pfm", "left_disp.pfm"), ("npy", "left_disp.npy"), ("color", "left_color.png")):
        response = client.post(f"/api/disparity?format={kind}", files=files)
        assert response.status_code == 200 and response.content == (out / name).read_bytes(), kind


def test_json_gives_shape_range_timings_model_and_the_files(client, matcher) -> None:
    left, right = textured_pair(shift=5)
    response = client.post("/api/disparity?format=json&vmin=0&vmax=20", files=pair_upload(left, right))
    assert response.status_code == 200, response.text
    answer = response.json()
    assert answer["shape"] == [64, 128]
    assert 0 <= answer["range"]["min"] <= answer["range"]["max"] < 64
    assert answer["color_range"] == {"min": 0.0, "max": 20.0}
    assert set(answer["timings"]) == {"read_s", "model_s", "total_s"} and answer["timings"]["model_s"] > 0
    assert answer["model"]["name"] == matcher.model_name == "las2-s" and answer["model"]["device"] == "cpu"
    assert answer["ply"] is False and "intrinsics" in answer["ply_message"] and answer["intrinsics"] is None
    assert set(answer["files"]) == {"png16", "pfm", "npy", "color", "conf"}
    disparity = np.load(io.BytesIO(client.get(answer["files"]["npy"]).content))
    assert disparity.shape == (64, 128) and disparity.dtype == np.float32
    assert float(disparity.min()) == pytest.approx(answer["range"]["min"])
    assert float(np.median(disparity[:, 16:-16])) == pytest.approx(5.0, abs=1.0)  # a shift of 5 px
    confidence = np.asarray(Image.open(io.BytesIO(client.get(answer["files"]["conf"]).content)))
    assert confidence.shape == (64, 128) and confidence.dtype == np.uint8
    # the 3-D view: "L2PC", count, xyz float32, rgb uint8
    data = client.get(answer["points"]).content
    assert data[:4] == b"L2PC"
    count = int(np.frombuffer(data, "<u4", 1, 4)[0])
    assert 0.9 * 64 * 128 < count <= 64 * 128 and len(data) == 8 + 15 * count
    xyz = np.frombuffer(data, "<f4", 3 * count, 8).reshape(-1, 3)
    assert np.isfinite(xyz).all() and (xyz[:, 2] > 0).all()
    ply = client.get(f"/api/result/{answer['id']}/ply")
    assert ply.status_code == 400 and "needs camera intrinsics" in ply.json()["error"]
    assert client.get("/api/result/nope/png16").status_code == 404


def test_point_clouds_from_intrinsics_or_an_uploaded_calibration(client, tmp_path: Path) -> None:
    from las2.outputs import read_ply

    left, right = textured_pair(shift=4)
    response = client.post(
        "/api/disparity?format=ply&fx=100&cx=63.5&cy=31.5&baseline=0.2&max_depth=50", files=pair_upload(left, right)
    )
    assert response.status_code == 200, response.text
    (tmp_path / "a.ply").write_bytes(response.content)
    points, colors = read_ply(tmp_path / "a.ply")
    assert len(points) > 1000 and colors.shape == points.shape
    assert np.median(points[:, 2]) == pytest.approx(100 * 0.2 / 4, rel=0.25)  # Z = fx·B/d
    calib = "cam0=[100 0 63.5; 0 100 31.5; 0 0 1]\ncam1=[100 0 63.5; 0 100 31.5; 0 0 1]\ndoffs=0\nbaseline=200\n"
    files = {**pair_upload(left, right), "calib": ("calib.txt", (calib + "width=128\nheight=64\n").encode())}
    answer = client.post("/api/disparity?format=json", files=files).json()
    assert answer["ply"] is True and answer["intrinsics"]["baseline_m"] == pytest.approx(0.2)
    (tmp_path / "b.ply").write_bytes(client.get(answer["files"]["ply"]).content)
    assert len(read_ply(tmp_path / "b.ply")[0]) > 1000
    # a calibration for another image size is refused with the CLI's message, naming the uploaded file
    files["calib"] = ("calib.txt", (calib + "width=640\nheight=480\n").encode())
    refused = client.post("/api/disparity?format=json", files=files)
    assert refused.status_code == 400
    assert refused.json()["error"] == (
        "las2: error: calib.txt is for 640×480 images but the image is 128×64 (width×height); "
        "use the calibration of this resolution"
    )


def test_side_by_side_frame_gives_the_pair_s_disparity(client) -> None:
    left, right = textured_pair(shift=3)
    frame = np.concatenate([left, right], axis=1)
    sbs = client.post("/api/disparity?format=npy", files={"sbs": ("frame.png", png_bytes(frame))})
    pair = client.post("/api/disparity?format=npy", files=pair_upload(left, right))
    assert sbs.status_code == 200 and pair.status_code == 200
    np.testing.assert_allclose(np.load(io.BytesIO(sbs.content)), np.load(io.BytesIO(pair.content)), atol=1e-3)
    assert 'filename="frame_disp.npy"' in sbs.headers["content-disposition"]


def _truncated_png() -> bytes:
    data = png_bytes(textured_pair()[0])
    return data[: len(data) // 2]


GOOD = textured_pair(seed=7)
BAD_INPUTS = {
    "sizes differ": (
        "",
        pair_upload(GOOD[0], GOOD[1][:, :100]),
        400,
        "left and right images differ in size: 128×64 vs 100×64 (width×height); a rectified pair has equal sizes",
    ),
    "not an image": (
        "",
        {**pair_upload(*GOOD), "left": ("notes.txt", b"just text")},
        400,
        "not an image file: notes.txt",
    ),
    "truncated": ("", {**pair_upload(*GOOD), "right": ("r.png", _truncated_png())}, 400, "cannot read image r.png"),
    "too small": ("", pair_upload(GOOD[0][:16, :16], GOOD[1][:16, :16]), 400, "LAS2 needs at least 32 px"),
    "no right": ("", {"left": ("l.png", png_bytes(GOOD[0]))}, 400, "missing field(s) right"),
    "no fields": ("", {"other": ("x.png", b"x")}, 400, "missing field(s) left and right"),
    "pair and sbs": ("", {**pair_upload(*GOOD), "sbs": ("s.png", png_bytes(GOOD[0]))}, 400, "not both"),
    "odd sbs width": ("", {"sbs": ("s.png", png_bytes(GOOD[0][:, :65]))}, 400, "even width, got 65 px"),
    "too large upload": ("", pair_upload(*textured_pair(256, 320, seed=3)), 413, "larger than this server's limit"),
    "too many pixels": ("", pair_upload(*textured_pair(96, 160, seed=4)), 413, "at most 0.01 MP a view"),
    "unknown format": ("format=tiff", pair_upload(*GOOD), 400, "format: Input should be"),
    "max_disp not a number": ("max_disp=far", pair_upload(*GOOD), 400, "max_disp: Input should be a valid number"),
    "negative max_disp": ("max_disp=-3", pair_upload(*GOOD), 400, "--max-disp must be > 0"),
    "scale and max_disp": ("scale=0.5&max_disp=300", pair_upload(*GOOD), 400, "give --scale or --max-disp, not both"),
    "scale too small": ("scale=0.01", pair_upload(*GOOD), 400, "--scale must be between 0.0625 and 1"),
    "ply without camera": ("format=ply", pair_upload(*GOOD), 400, "--save ply needs camera intrinsics"),
    "half a camera": ("format=ply&fx=100", pair_upload(*GOOD), 400, "(missing: --cx, --cy, --baseline)"),
    "bad calibration": (
        "format=ply",
        {**pair_upload(*GOOD), "calib": ("calib.txt", b"nothing useful")},
        400,
        "calib.txt is neither a Middlebury calib.txt",
    ),
    "bad rig calibration": (
        "",
        {**pair_upload(*GOOD), "rectify": ("rig.yaml", b"K1: [1, 2]\n")},
        400,
        "rig.yaml",
    ),
}


@pytest.mark.parametrize("name", list(BAD_INPUTS))
def test_bad_input_gets_4xx_with_the_cli_message_and_the_next_request_succeeds(make_client, name: str) -> None:
    client = _small_client(make_client)
    query, files, status, message = BAD_INPUTS[name]
    response = client.post(f"/api/disparity?{query}", files=files)
    assert response.status_code == status, response.text
    error = response.json()["error"]
    assert error.startswith("las2: error: ") and "\n" not in error
    assert message in error
    assert "las2-serve-" not in error  # no server-side temporary path in the message
    after = client.post("/api/disparity", files=pair_upload(*GOOD))
    assert after.status_code == 200 and after.content[:8] == b"\x89PNG\r\n\x1a\n"


_SMALL: dict = {}


def _small_client(make_client):
    """A client over an app with small bounds (200 kB a request, 0.01 MP a view), made once."""
    if "client" not in _SMALL:
        _SMALL["client"] = make_client(max_upload_bytes=200_000, max_pixels=10_000)
    return _SMALL["client"]


def test_a_body_without_content_length_is_bounded_too(make_client) -> None:
    client = _small_client(make_client)

    def chunks():  # the start of a valid upload, then more bytes than the bound, sent without a length
        yield b'--zz\r\nContent-Disposition: form-data; name="left"; filename="l.png"\r\n\r\n'
        for _ in range(30):
            yield b"x" * 10_000

    response = client.post(
        "/api/disparity", content=chunks(), headers={"content-type": "multipart/form-data; boundary=zz"}
    )
    assert response.status_code == 413 and "larger than this server's limit" in response.json()["error"]
    assert client.post("/api/disparity", files=pair_upload(*GOOD)).status_code == 200


def test_eight_concurrent_requests_give_eight_correct_answers(client) -> None:
    pairs = [textured_pair(shift=2 + i % 4, seed=20 + i) for i in range(8)]
    expected = [client.post("/api/disparity", files=pair_upload(*p)).content for p in pairs]
    assert len(set(expected)) == 8  # distinct pairs, distinct answers

    def ask(i: int) -> bytes:
        response = client.post("/api/disparity", files=pair_upload(*pairs[i]))
        assert response.status_code == 200, response.text
        return response.content

    with ThreadPoolExecutor(8) as pool:
        answers = list(pool.map(ask, range(8)))
    assert answers == expected


def test_health_names_model_device_precision_and_version(client) -> None:
    import las2

    health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["name"] == "las2-s" and health["device"] == "cpu"
    assert health["precision"] == "fp32" and health["version"] == las2.__version__
    assert "shipped" in health["weights"] and health["max_upload_mb"] == 64.0


def test_page_and_its_assets_ship_in_the_package_and_need_no_internet(client) -> None:
    page = client.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    html = page.text
    for element in ('id="left-file"', 'id="right-file"', 'id="sbs-file"', 'id="cloud"', 'id="disparity-img"'):
        assert element in html
    references = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert references and all(ref.startswith(("/", "data:")) for ref in references), references
    for ref in references:
        if ref.startswith("/"):
            assert client.get(ref).status_code == 200, ref
    for path in STATIC.iterdir():
        text = path.read_text()
        assert "http://" not in text and "https://" not in text and "@import" not in text, path.name
    assert client.get("/api/colorbar.png").content[:8] == b"\x89PNG\r\n\x1a\n"


def test_openapi_schema_documents_the_api(client) -> None:
    schema = client.get("/openapi.json").json()
    assert {"/api/disparity", "/api/health"} <= set(schema["paths"])
    parameters = {p["name"] for p in schema["paths"]["/api/disparity"]["post"]["parameters"]}
    assert {"format", "max_disp", "scale", "fx", "baseline"} <= parameters


def test_the_cli_starts_without_the_web_framework() -> None:
    code = (
        "import sys, las2.cli; las2.cli.build_parser(); "
        "print(sorted(m for m in ('fastapi', 'starlette', 'uvicorn', 'torch') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_missing_extra_is_one_clear_line(monkeypatch, capsys) -> None:
    from las2.cli import main

    monkeypatch.setitem(sys.modules, "uvicorn", None)  # as if not installed
    assert main(["serve", "--model", "las2-s", "--weights", "random"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("las2: error: las2 serve needs") and 'pip install "las2[serve]"' in line


@pytest.mark.parametrize(
    "argv, url, reach",
    [
        ([], "http://127.0.0.1:8000/", "this machine only"),
        (["--host", "0.0.0.0", "--port", "9001"], "http://0.0.0.0:9001/", "other machines"),
    ],
)
def test_serve_binds_to_localhost_unless_told_and_says_so(monkeypatch, capsys, matcher, argv, url, reach) -> None:
    import uvicorn

    import las2.commands.common as common
    from las2.serve import command as serve

    calls = []
    monkeypatch.setattr(common, "build_matcher", lambda args: matcher)
    monkeypatch.setattr(uvicorn, "run", lambda app, host, port, **kw: calls.append((app, host, port)))
    assert serve.run(serve_args(*argv)) == 0
    (app, host, port) = calls[0]
    assert f"http://{host}:{port}/" == url
    err = capsys.readouterr().err
    assert url in err and reach in err and "las2-s" in err


def test_help_states_the_upload_bounds(capsys) -> None:
    from las2.cli import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["serve", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--max-upload-mb" in text and "default 64 MB" in text and "HTTP 413" in text
    assert "--max-megapixels" in text and "127.0.0.1" in text


def test_the_page_ships_as_package_data() -> None:
    import fnmatch
    import tomllib

    pyproject = tomllib.loads((STATIC.parents[2] / "pyproject.toml").read_text())
    patterns = pyproject["tool"]["setuptools"]["package-data"]["las2"]
    assert "serve/static/*" in patterns
    shipped = [p for p in STATIC.rglob("*") if p.is_file()]
    assert {p.name for p in shipped} >= {"index.html", "app.js", "cloud.js", "style.css"}
    for path in shipped:
        relative = str(path.relative_to(STATIC.parent.parent))
        assert any(fnmatch.fnmatch(relative, pattern) for pattern in patterns), relative
    extras = pyproject["project"]["optional-dependencies"]
    assert {"fastapi", "uvicorn", "python-multipart"} <= {re.split(r"[<>=\[ ]", d)[0] for d in extras["serve"]}


def test_an_unrectified_rig_is_rectified_first_as_by_las2_predict(client, tmp_path: Path) -> None:
    cv2 = pytest.importorskip("cv2", reason="rectification needs OpenCV (las2[rig])")
    from las2.cli import main
    from las2.rig.unrectified import make_rig, unrectify_pair

    rng = np.random.default_rng(0)
    texture = cv2.resize(rng.integers(0, 255, (48, 72, 3), dtype=np.uint8), (148, 96), interpolation=cv2.INTER_CUBIC)
    rig = make_rig(128, 96, focal=120.0, baseline=0.1)
    raw = unrectify_pair(np.ascontiguousarray(texture[:, 14:142]), np.ascontiguousarray(texture[:, 4:132]), rig)
    Image.fromarray(np.concatenate([raw["left"], raw["right"]], axis=1)).save(tmp_path / "frame.png")
    (tmp_path / "rig.yaml").write_text(rig.to_opencv_yaml())
    argv = ["predict", "--sbs", str(tmp_path / "frame.png"), "--rectify", str(tmp_path / "rig.yaml")]
    assert main([*argv, "-o", str(tmp_path / "out"), "--save", "png16", "--model", "las2-s", "--device", "cpu"]) == 0
    files = {
        "sbs": ("frame.png", (tmp_path / "frame.png").read_bytes()),
        "rectify": ("rig.yaml", (tmp_path / "rig.yaml").read_bytes()),
    }
    response = client.post("/api/disparity", files=files)
    assert response.status_code == 200, response.text
    assert response.content == (tmp_path / "out" / "frame_disp.png").read_bytes()
    answer = client.post("/api/disparity?format=json", files=files).json()
    assert answer["ply"] is True and answer["intrinsics"]["baseline_m"] == pytest.approx(0.1, rel=0.05)
