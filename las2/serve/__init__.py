"""``las2 serve``: a local web page and HTTP API over one loaded model (needs ``pip install "las2[serve]"``).

- :mod:`las2.serve.settings`: the server's limits (upload size, pixels per view, stored results) and the check
  that the extra is installed; imports nothing heavy;
- :mod:`las2.serve.pairs`: one request's pair → prediction → output files, through the same readers, checks and
  writers as ``las2 predict`` (no web framework);
- :mod:`las2.serve.app`: the FastAPI application (``GET /``, ``GET /api/health``, ``POST /api/disparity``);
- ``static/``: the page, its script (with the point-cloud viewer) and style; nothing is loaded from elsewhere.
"""
