import pytest

from las2.errors import InputError
from las2.eval.protocol import IMAGE_MEAN, POOLED, PROTOCOLS, get_protocol, metric_label


def test_reference_protocols():
    for name in ("kitti2012", "kitti2015", "drivingstereo-weather"):
        p = PROTOCOLS[name]
        assert p.headline == "d1" and p.aggregation == {"d1": POOLED, "epe": IMAGE_MEAN} and not p.use_nonocc
    eth = PROTOCOLS["eth3d"]
    assert eth.headline == "bad1.0" and eth.use_nonocc and eth.aggregation["bad1.0"] == IMAGE_MEAN
    for r in "fhq":
        mb = PROTOCOLS[f"middlebury-{r}"]
        assert mb.headline == "bad2.0" and mb.use_nonocc and mb.aggregation["bad2.0"] == IMAGE_MEAN
    assert all(p.max_disp == 192.0 for p in PROTOCOLS.values())
    assert PROTOCOLS["drivingstereo-weather"].group_by == "weather"


def test_get_protocol_overrides_and_errors():
    assert get_protocol("eth3d", max_disp=256).max_disp == 256.0
    assert PROTOCOLS["eth3d"].max_disp == 192.0  # the registry entry is unchanged
    with pytest.raises(InputError, match="unknown benchmark"):
        get_protocol("kitti")
    with pytest.raises(InputError):
        get_protocol("eth3d", max_disp=0)


def test_labels_and_thresholds():
    assert metric_label("d1") == "D1 (%)" and metric_label("bad2.0") == "Bad 2.0 (%)"
    assert metric_label("epe") == "EPE (px)"
    assert PROTOCOLS["eth3d"].thresholds == (1.0, 2.0, 3.0)
