"""Zero-shot evaluation protocols: which pixels are scored, which metrics and how they are aggregated.

The protocols follow the LAS evaluation script, the reference the paper's numbers come from (see
``docs/datasets.md`` §7 of the shared documentation):

- KITTI 2012 / 2015: pixels with 0 < d_gt < max_disp on the ``disp_occ`` maps (all measured pixels);
  headline D1 (error > 3 px and > 5 % of d_gt) pooled over all pixels of all images; EPE as the mean of
  per-image EPEs.
- ETH3D two-view: finite d_gt < max_disp and ``mask0nocc == 255``; bad 1.0 and EPE, means of per-image values.
- Middlebury (F/H/Q): finite d_gt < max_disp and ``mask0nocc == 255``; bad 2.0 and EPE, means of per-image
  values.
- DrivingStereo weather: 0 < d_gt < max_disp at full resolution; D1 pooled, EPE per-image mean; per weather
  and overall.
- ``real-mix`` (this project's sanity suite, not a paper benchmark): the MiddEval3 quarter-resolution, ETH3D
  two-view and KITTI 2015 training pairs found under one root plus scikit-image's Motorcycle, all scored with
  one metric pair: bad 2.0 and EPE on non-occluded pixels where the sample has a non-occlusion mask, else on all
  pixels with ground truth; means of per-image values.
- ``folder`` (a user's own pairs with ground truth, :class:`las2.data.readers.folder.FolderDataset` layouts):
  scored like ``real-mix``.

``max_disp`` is 192 px by default, as in the reference. Predictions are not clipped. Both aggregations
of every metric are still written to the JSON output, so numbers of other conventions can be read off.
"""

from __future__ import annotations

from dataclasses import dataclass

from las2.errors import InputError

POOLED = "pooled"  # metric computed over the pixels of all images together
IMAGE_MEAN = "image_mean"  # metric computed per image, then averaged over images


@dataclass(frozen=True)
class Protocol:
    """How one benchmark is scored.

    ``metrics`` are metric keys (``"d1"``, ``"epe"``, ``"bad1.0"``, ...), headline first; ``aggregation``
    maps each to :data:`POOLED` or :data:`IMAGE_MEAN`; ``use_nonocc`` restricts scoring to non-occluded
    pixels; ``group_by`` names the ``meta`` key whose value splits results into groups (DrivingStereo weather).
    """

    name: str
    title: str
    metrics: tuple[str, ...]
    aggregation: dict[str, str]
    use_nonocc: bool = False
    max_disp: float = 192.0
    group_by: str | None = None

    @property
    def headline(self) -> str:
        return self.metrics[0]

    @property
    def thresholds(self) -> tuple[float, ...]:
        """bad-X thresholds (px) computed for this protocol: 1, 2, 3 always, plus those it reports."""
        extra = {float(m[3:]) for m in self.metrics if m.startswith("bad")}
        return tuple(sorted({1.0, 2.0, 3.0} | extra))


def _kitti(name: str, title: str) -> Protocol:
    return Protocol(name, title, ("d1", "epe"), {"d1": POOLED, "epe": IMAGE_MEAN})


def _bad2(name: str, title: str) -> Protocol:
    """Bad 2.0 and EPE, means over images, non-occluded pixels where the sample has a mask."""
    return Protocol(name, title, ("bad2.0", "epe"), {"bad2.0": IMAGE_MEAN, "epe": IMAGE_MEAN}, use_nonocc=True)


PROTOCOLS: dict[str, Protocol] = {
    "kitti2012": _kitti("kitti2012", "KITTI 2012"),
    "kitti2015": _kitti("kitti2015", "KITTI 2015"),
    "eth3d": Protocol("eth3d", "ETH3D", ("bad1.0", "epe"), {"bad1.0": IMAGE_MEAN, "epe": IMAGE_MEAN}, use_nonocc=True),
    **{f"middlebury-{r}": _bad2(f"middlebury-{r}", f"Middlebury ({r.upper()})") for r in ("f", "h", "q")},
    "real-mix": _bad2("real-mix", "Real pairs (MiddEval3 Q, ETH3D, KITTI 2015, scikit-image Motorcycle)"),
    "folder": _bad2("folder", "your own pairs (folder layout)"),
    "drivingstereo-weather": Protocol(
        "drivingstereo-weather",
        "DrivingStereo weather",
        ("d1", "epe"),
        {"d1": POOLED, "epe": IMAGE_MEAN},
        group_by="weather",
    ),
}


def get_protocol(name: str, max_disp: float | None = None) -> Protocol:
    """Return the protocol of benchmark ``name`` (a key of :data:`PROTOCOLS`), optionally with another cap."""
    try:
        proto = PROTOCOLS[name]
    except KeyError:
        raise InputError(f"unknown benchmark {name!r}; choose one of: {', '.join(PROTOCOLS)}") from None
    if max_disp is not None:
        if max_disp <= 0:
            raise InputError(f"max_disp must be positive, got {max_disp}")
        proto = Protocol(**{**proto.__dict__, "max_disp": float(max_disp)})
    return proto


def metric_label(key: str) -> str:
    """Human label of a metric key: ``d1`` → ``D1 (%)``, ``bad2.0`` → ``Bad 2.0 (%)``, ``epe`` → ``EPE (px)``."""
    if key.startswith("band_"):
        from las2.eval.metrics import BAND_RADIUS_PX

        return f"{metric_label(key.removeprefix('band_'))} within {BAND_RADIUS_PX} px of a depth edge"
    if key == "d1":
        return "D1 (%)"
    if key == "epe":
        return "EPE (px)"
    if key.startswith("bad"):
        return f"Bad {key[3:]} (%)"
    return key
