"""Variations explore each direction to the edge of the similarity criterion (Figure 10), and
the palette shows nine different speeds, not nine copies of the nominal."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from posecontrol.core.problem import Problem
from posecontrol.core.variations import (
    DISTINCT,
    STEPS,
    Similarity,
    Variation,
    _choose,
    contact_sheet,
    explore,
    measure,
)

# How close to the first dissimilar distance bisection lands: five halvings of the log gap
# between two steps.
EDGE_GAP = (STEPS[1] / STEPS[0]) ** (1 / 2**5)


@pytest.fixture(scope="module")
def palette(hop):
    """Nine variations of the Luxo hop (the shared fixture), from a seed the method was not
    tuned on."""
    return explore(hop, count=9, seed=3)


def _problem(controller):
    return Problem(controller.creature, controller.graph, controller.objective,
                   controller.horizon, controller.start, threads=1)


def test_each_variation_sits_at_the_edge_of_its_direction(palette):
    """Just inside the criterion, and a hair further out along the same direction it fails."""
    problem = _problem(palette.nominal)
    try:
        ray = np.array([v.direction * palette.sensitivity.scale for v in palette.variations])
        for v, r in zip(palette.variations, ray):
            assert v.edge in ("band", "fell", "range"), v.edge
            assert v.reach > 0
            assert np.allclose(problem.space.clip(palette.nominal_vector + v.reach * r),
                               v.vector)
        ended = [v for v in palette.variations if v.edge != "range"]
        assert ended, "every direction stayed similar out to the largest step"
        for v in ended:
            assert v.failed_at / v.reach <= EDGE_GAP * (1 + 1e-9)
        inside = np.array([v.vector for v in ended])
        beyond = problem.space.clip(palette.nominal_vector
                                    + np.array([v.failed_at for v in ended])[:, None]
                                    * ray[[palette.variations.index(v) for v in ended]])
        values, fell = measure(problem, np.vstack([inside, beyond]), "speed")
    finally:
        problem.close()
    ok = palette.similarity.accepts(values, fell, palette.nominal_value)
    n = len(ended)
    assert ok[:n].all(), "a variation does not meet the criterion it was explored under"
    assert not ok[n:].any(), "a direction still met the criterion just beyond its variation"
    lo, hi = palette.similarity.band(palette.nominal_value)
    for v, value, f in zip(ended, values[n:], fell[n:]):
        if v.edge == "fell":
            assert f, "named a fall, but the trial beyond stands"
        else:  # "band": it stands, at a speed outside the band
            assert not f and not lo <= value <= hi


def test_the_palette_shows_speeds_an_animator_tells_apart(palette):
    ratios = np.array([v.value for v in palette.variations]) / palette.nominal_value
    assert len(ratios) == 9
    assert np.all(np.diff(ratios) >= 0), "the palette is not ordered slow to fast"
    assert np.sum(np.abs(ratios - 1) >= DISTINCT) >= 6, ratios
    assert np.all(np.abs(ratios - 1) <= palette.similarity.tolerance + 1e-9)


def test_the_palette_takes_faster_and_slower_ones_when_both_were_found():
    """Around an optimized nominal most directions slow it down; the few that speed it up
    must still reach the palette, and the speeds are spread, not nine at the band's edge."""
    def member(value):
        return Variation(None, np.zeros(1), np.zeros(1), 1.0, value, False, "band")

    slow = [member(0.70 + 0.002 * i) for i in range(20)] + [member(0.85), member(0.88)]
    fast = [member(1.12), member(1.2)]
    near = [member(0.97), member(1.02)]
    chosen = _choose(slow + near + fast, 9, 1.0)
    values = [v.value for v in chosen]
    assert values == sorted(values)
    assert {1.12, 1.2} <= set(values)
    assert not set(values) & {0.97, 1.02}, "a near copy was taken over a distinct member"
    assert max(v for v in values if v < 1) >= 0.85, "slower ones all bunched at the edge"
    only_near = _choose(slow[:3] + near, 5, 1.0)
    assert sorted(v.value for v in only_near) == [0.7, 0.702, 0.704, 0.97, 1.02]


def test_contact_sheet_is_drawn_for_the_palette(palette, tmp_path):
    small = replace(palette, variations=palette.variations[:2])
    path = contact_sheet(small, tmp_path / "sheet.png")
    assert path.stat().st_size > 10_000


def test_without_upright_a_member_may_fall_and_says_so(hop):
    palette = explore(hop, count=3, seed=4, rounds=1,
                      similarity=Similarity("speed", 0.3, upright=False))
    problem = _problem(hop)
    try:
        values, fell = measure(problem, np.array([v.vector for v in palette.variations]),
                               "speed")
    finally:
        problem.close()
    assert [v.fell for v in palette.variations] == list(fell)
    assert np.allclose([v.value for v in palette.variations], values)
    assert all(v.edge in ("band", "range") for v in palette.variations)
