"""The square spiral both rescue baselines sweep along (sim.spiral)."""

from __future__ import annotations

from sim.spiral import square_spiral


def test_legs_turn_left_grow_every_second_leg_and_stay_on_the_axes() -> None:
    pts = square_spiral(10.0, 10.0, legs=6, origin=(5.0, 7.0))
    # legs 1, 1, 2, 2, 3, 3 x 10 m, one point every 10 m: east, north, west, west, south, south, ...
    assert pts == [(15.0, 7.0), (15.0, 17.0), (5.0, 17.0), (-5.0, 17.0), (-5.0, 7.0), (-5.0, -3.0),
                   (5.0, -3.0), (15.0, -3.0), (25.0, -3.0), (25.0, 7.0), (25.0, 17.0), (25.0, 27.0)]


def test_neighbouring_lanes_are_one_spacing_apart() -> None:
    pts = [(0.0, 0.0), *square_spiral(12.0, 4.0, legs=40)]
    # the y of every east/west leg (consecutive points with the same y), sorted: 12 m apart, no gaps
    lanes = sorted({a[1] for a, b in zip(pts, pts[1:], strict=False) if a[1] == b[1]})
    assert len(lanes) == 20
    assert all(b - a == 12.0 for a, b in zip(lanes, lanes[1:], strict=False))
