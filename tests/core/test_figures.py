"""Pictures an animator reads: Figure 12's strobes show a motion's ground flaws, a palette's
contact sheet which members fail their gait check."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from matplotlib.image import imread

from posecontrol.core.blend import ControllerSpace
from posecontrol.core.figures import contact_sheet, strobe_rows
from posecontrol.core.variations import explore


def _red_pixels(image: np.ndarray) -> int:
    """Pixels of matplotlib's tab:red (0.84, 0.15, 0.16), the below-the-ground markers."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return int(np.sum((r > 0.7) & (g < 0.3) & (b < 0.3)))


def test_strobe_rows_marks_a_motion_that_sinks_into_the_ground(hop, tmp_path):
    with ControllerSpace(hop) as cs:
        trials = cs.simulate([hop])
        cm = cs.problem.cm
    ends, com = trials.endpoints[0], trials.com[0]
    lowest = float(np.min(ends[..., 2] - cm.radii[:, None]))
    lift = np.array([0.0, 0.0, 0.01 - lowest])  # clear of the ground everywhere
    sink = np.array([0.0, 0.0, -0.03 - lowest])  # 3 cm into it at its lowest
    dt = float(trials.times[1] - trials.times[0])
    path = strobe_rows([("above", ends + lift, com + lift), ("sunk", ends + sink, com + sink)],
                       cm, dt, tmp_path / "rows.png")
    image = imread(path)
    half = image.shape[0] // 2
    assert _red_pixels(image[:half]) == 0, "a motion clear of the ground is marked as sinking"
    assert _red_pixels(image[half:]) > 20, "the sunk motion's penetration is not marked"


def test_the_contact_sheet_titles_in_red_a_member_that_fails_its_gait_check(hop, tmp_path):
    palette = explore(hop, count=2, seed=3, rounds=1)
    assert all(v.gait_check["passed"] for v in palette.variations)
    passing = imread(contact_sheet(palette, tmp_path / "passing.png"))
    failed = {**palette.variations[0].gait_check, "passed": False}
    palette.variations[0] = replace(palette.variations[0], gait_check=failed)
    marked = imread(contact_sheet(palette, tmp_path / "marked.png"))
    assert passing.shape == marked.shape and passing.shape[1] >= 800
    assert _red_pixels(marked) > _red_pixels(passing) + 20, "the failing member is not marked"
