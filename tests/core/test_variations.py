"""Variations explore each direction to the edge of the similarity criterion (Figure 10), and
the palette shows nine different speeds, not nine copies of the nominal."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from posecontrol.core.problem import Problem
from posecontrol.core.variations import (
    DISTINCT,
    STEPS,
    Palette,
    Sensitivity,
    Similarity,
    Variation,
    _choose,
    _leaning,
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
            assert v.edge in ("band", "fell", "gait", "range"), v.edge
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
        passes_beyond = [problem.robustness(x)["passed"] for x in beyond]
    finally:
        problem.close()
    ok = palette.similarity.accepts(values, fell, palette.nominal_value)
    n = len(ended)
    assert ok[:n].all(), "a variation does not meet the criterion it was explored under"
    lo, hi = palette.similarity.band(palette.nominal_value)
    for v, value, f, similar, passes in zip(ended, values[n:], fell[n:], ok[n:],
                                            passes_beyond):
        if v.edge == "fell":
            assert f, "named a fall, but the trial beyond stands"
        elif v.edge == "band":  # it stands, at a speed outside the band
            assert not f and not lo <= value <= hi
        else:  # "gait": beyond it the gait check fails (or the criterion already does)
            assert not (similar and passes), "a direction still passed just beyond its edge"


def test_every_member_of_a_gait_palette_passes_the_gait_check(palette):
    """At the edge of a fall many gaits stand for the horizon only: such a member is pulled
    back along its direction until it passes; the hop's palette needs none that fail."""
    assert all(v.gait_check is not None and v.gait_check["passed"]
               for v in palette.variations)
    assert palette.summary()["gait_check_passed"] == len(palette.variations)


def test_directions_lean_toward_faster_and_slower_alike():
    """Half of each round's directions lean toward the metric's gradient, their opposites
    away from it, at the cosine asked for; without a gradient they are the draws."""
    rng = np.random.default_rng(0)
    scale = np.array([1.0, 2.0, 0.5, 1.0, 1.0])
    gradient = np.array([0.3, -0.1, 0.0, 0.2, 0.05])
    sens = Sensitivity(tuple("abcde"), np.abs(gradient), scale, 1.0, gradient)
    dirs = _leaning(rng.standard_normal((6, 5)), sens, 0.5)
    along = gradient * scale / np.linalg.norm(gradient * scale)
    assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0)
    assert np.allclose(dirs @ along, 0.5)
    draws = rng.standard_normal((3, 5))
    flat = _leaning(draws, replace(sens, gradient=np.zeros(5)), 0.5)
    assert np.allclose(flat, draws / np.linalg.norm(draws, axis=1, keepdims=True))


def _ratios(palette):
    ratios = np.array([v.value for v in palette.variations]) / palette.nominal_value
    assert len(ratios) == 9
    assert np.all(np.diff(ratios) >= 0), "the palette is not ordered slow to fast"
    assert np.all(np.abs(ratios - 1) <= palette.similarity.tolerance + 1e-9)
    return ratios


def test_the_hops_palette_spreads_below_its_speed_maximum(palette):
    """The hop is searched for the most distance in 8 s and sits at that maximum: no
    direction leads to a much faster hop that stays up (README, "Parameterized motions"), so
    the nine are slower, at least six of them by 10 % or more, an animator tells them apart,
    and every one passes the gait check."""
    ratios = _ratios(palette)
    assert np.sum(ratios <= 1 - DISTINCT) >= 6, ratios
    assert palette.summary()["gait_check_passed"] == 9
    assert palette.summary()["distinct"] >= 6 and palette.summary()["warnings"] == []


def test_a_mid_speed_walk_gets_a_palette_of_speeds_an_animator_tells_apart(walker_family):
    """Figure 11's palette around a walk from the middle of the speed family: at least six of
    the nine differ from it by 10 % or more, faster and slower ones among them, every one
    passing the gait check (palette seed 5; README, "Parameterized motions")."""
    nominal = walker_family.controller_at(walker_family.solve(0.95).t)
    palette = explore(nominal, count=9, seed=5)
    ratios = _ratios(palette)
    assert np.sum(np.abs(ratios - 1) >= DISTINCT) >= 6, ratios
    assert (ratios <= 1 - DISTINCT).any() and (ratios >= 1 + DISTINCT).any(), ratios
    assert palette.summary()["gait_check_passed"] == 9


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


def test_a_palette_of_near_copies_says_its_nominal_has_no_room_to_vary():
    """A nominal at a sharp maximum falls a step off it in every direction: nine members
    within a few % of its speed, which the summary and the warning must say, not hide."""
    def palette(values):
        members = [Variation(None, np.zeros(1), np.zeros(1), 1.0, v, False, "fell")
                   for v in values]
        return Palette(SimpleNamespace(recipe="hop"), np.zeros(1), 1.0, members, None,
                       Similarity(), 3, 100, 12)

    copies = palette([0.995, 0.996, 0.997, 0.998, 0.999, 1.0, 1.001, 1.002, 1.004])
    summary = copies.summary()
    assert summary["distinct"] == 0
    (warning,) = summary["warnings"]
    assert "only 0 of the 9 variations differ" in warning and "0.5%; 9 end where" in warning
    assert "room to vary" in warning
    two = palette([0.8, 0.85, 0.99, 0.995, 1.0, 1.0, 1.001, 1.002, 1.004])
    assert two.distinct() == 2 and two.warnings()
    spread = palette([0.7, 0.75, 0.8, 0.85, 0.99, 1.0, 1.01, 1.12, 1.2])
    assert spread.distinct() == 6 and spread.warnings() == []


def test_members_that_fail_the_gait_check_only_fill_a_palette_too_few_pass_for():
    def member(value, passed):
        return Variation(None, np.zeros(1), np.zeros(1), 1.0, value, False, "gait",
                         gait_check={"passed": passed})

    passing = [member(0.8, True), member(0.97, True), member(1.15, True)]
    failing = [member(0.7, False), member(1.25, False), member(1.3, False)]
    chosen = _choose(passing + failing, 4, 1.0)
    assert len(chosen) == 4 and all(any(v is c for c in chosen) for v in passing), \
        "a passing member (even a near copy) was left out for one that fails"
    assert [v.value for v in _choose(passing + failing, 3, 1.0)] == [0.8, 0.97, 1.15]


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
