import matplotlib.image as mpimg
import numpy as np

from teleop.plots import stability_map


def _rows():
    rows = []
    for delay in (0.0, 200.0):
        for rate in (250.0, 1000.0):
            for eps in (0.05, 1.0):
                unstable = rate == 250.0 and eps == 0.05
                rows.append({"status": "unstable" if unstable else "ok", "delay_ms": delay, "rate_hz": rate,
                             "eps": eps, "position_error_rms_m": None if unstable else eps * 1e-3})  # fmt: skip
    rows.append({"status": "pending", "delay_ms": 500.0, "rate_hz": 1000.0, "eps": 1.0})
    return rows


def test_map_marks_unstable_cells_red_and_has_a_panel_per_facet(tmp_path):
    png = stability_map(_rows(), "rate_hz", "eps", ["delay_ms"], tmp_path, "t")
    img = mpimg.imread(png)[..., :3]
    red = (img[..., 0] > 0.7) & (img[..., 1] < 0.1) & (img[..., 2] < 0.1)  # the X marks (#c00000)
    grey = np.all(np.abs(img - 0xDD / 255) < 0.02, axis=-1)  # not-run cells (#dddddd)
    assert red.sum() > 50 and grey.sum() > 500
    all_stable = [r for r in _rows() if r["status"] == "ok"]
    img2 = mpimg.imread(stability_map(all_stable, "rate_hz", "eps", ["delay_ms"], tmp_path, "t"))[..., :3]
    assert not ((img2[..., 0] > 0.7) & (img2[..., 1] < 0.1) & (img2[..., 2] < 0.1)).any()
