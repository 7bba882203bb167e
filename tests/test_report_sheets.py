"""The report's contact sheets: what a cell would reject is drawn faint, each kind counted, every view
also at full size."""

from __future__ import annotations

import cv2
import numpy as np
from synthetic_bop import make_dataset

from binsight.estimate.part import load_object
from binsight.io.bop_scene import load_scene
from binsight.pose.fusion import Estimate
from binsight.report.report import contact_sheet, sheet_html


def test_estimates_below_the_accept_confidence_are_faint_counted_and_every_view_is_written_full_size(tmp_path):
    data = make_dataset(tmp_path / "d", n_scenes=1, n_views=2, split="test", n_instances=2)
    sd = data / "test" / "000000"
    scene, obj = load_scene(sd), load_object(data, 1, None, "auto")

    def at(g: int, conf: float) -> Estimate:
        return Estimate(scene.R_m2w[g], scene.t_m2w[g], conf, 0.1, 0.1, 1.0, [0, 1])

    def sheet(estimates, outcomes, name, threshold):
        return contact_sheet(sd, 0, estimates, outcomes, obj, tmp_path / name, threshold)

    plain = cv2.imread(str(tmp_path / sheet([], [], "none.png", None)[1][0]))
    name, views, counts = sheet([at(0, 0.9), at(1, 0.2)], ["green", "green"], "s.png", 0.5)
    assert counts == {"green": 1, "yellow": 0, "red": 0, "below": 1, "ignored": 0}
    assert views == ["s_view00.png", "s_view01.png"]
    full = cv2.imread(str(tmp_path / views[0]))
    assert full.shape[:2] == (scene.height, scene.width)
    only_strong = cv2.imread(str(tmp_path / sheet([at(0, 0.9)], ["green"], "a.png", 0.5)[1][0]))
    both_strong = cv2.imread(str(tmp_path / sheet([at(0, 0.9), at(1, 0.9)], ["green"] * 2, "b.png", 0.5)[1][0]))
    # The faint outline changes the image less than the same outline drawn at full strength.
    faint_change = np.abs(full.astype(int) - only_strong).sum()
    strong_change = np.abs(both_strong.astype(int) - only_strong).sum()
    assert 0 < faint_change < 0.6 * strong_change
    assert np.abs(only_strong.astype(int) - plain).sum() > 0
    html = sheet_html(name, views, counts)
    assert "1 green, 1 below" in html and 'href="s_view01.png"' in html
