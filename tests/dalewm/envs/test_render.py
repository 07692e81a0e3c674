"""The anti-aliased rasteriser: coverage is analytic (areas come out right), edges are soft, shapes
are drawn straight at any resolution, and static layers are cached read-only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dalewm.envs import render as rz


def _coverage_area(draw, resolution: int, world: float) -> float:
    """Area (in pixels) painted by ``draw`` in white on black."""
    raster = rz.Raster(resolution, world)
    img = rz.blank(raster, (0.0, 0.0, 0.0))
    draw(img, raster)
    return float(img[:, :, 0].sum() / 255.0)


@pytest.mark.parametrize("resolution", [8, 32, 64, 96, 100, 224])
def test_circle_area_matches_analytic_coverage(resolution):
    world = 100.0
    r = 17.3
    area = _coverage_area(lambda img, ra: rz.draw_circle(img, ra, 41.2, 57.9, r, (255, 255, 255)), resolution, world)
    expected = math.pi * (r * resolution / world) ** 2
    assert area == pytest.approx(expected, rel=0.02, abs=0.5)


@pytest.mark.parametrize("resolution", [32, 64, 224])
def test_rotated_square_area_and_winding(resolution):
    world = 512.0
    c, s = math.cos(0.4), math.sin(0.4)
    sq = np.array([[-50, -50], [50, -50], [50, 50], [-50, 50]], dtype=float) @ np.array([[c, s], [-s, c]]) + 256.0
    draw_ccw = lambda img, ra: rz.draw_polygons(img, ra, [sq], (255, 255, 255))
    draw_cw = lambda img, ra: rz.draw_polygons(img, ra, [sq[::-1]], (255, 255, 255))
    area = _coverage_area(draw_ccw, resolution, world)
    assert area == pytest.approx(100.0 * 100.0 * (resolution / world) ** 2, rel=0.02)
    raster = rz.Raster(resolution, world)
    a, b = rz.blank(raster, (0, 0, 0)), rz.blank(raster, (0, 0, 0))
    draw_ccw(a, raster)
    draw_cw(b, raster)
    np.testing.assert_array_equal(a, b)


def test_overlapping_union_has_no_seam_and_no_double_count():
    """Two overlapping rectangles drawn as one union: area of the union, full coverage on the join."""
    world, res = 64.0, 64
    left = np.array([[10, 20], [34, 20], [34, 40], [10, 40]], dtype=float)
    right = np.array([[30, 20], [54, 20], [54, 40], [30, 40]], dtype=float)
    raster = rz.Raster(res, world)
    img = rz.blank(raster, (0, 0, 0))
    rz.draw_polygons(img, raster, [left, right], (255, 255, 255))
    assert img[:, :, 0].sum() / 255.0 == pytest.approx(44 * 20, rel=1e-3)
    assert np.all(img[22:38, 12:52, 0] == 255.0)


def test_edges_are_anti_aliased_and_interior_is_solid():
    raster = rz.Raster(64, 64.0)
    img = rz.blank(raster, (0, 0, 0))
    rz.draw_circle(img, raster, 32.0, 32.0, 10.3, (255, 255, 255))
    v = img[:, :, 0]
    assert v[32, 32] == 255.0 and v[0, 0] == 0.0
    partial = (v > 0) & (v < 255)
    assert partial.sum() >= 40  # a ring of partially covered pixels around the disc
    # An axis-aligned edge half way through a pixel column covers it by half.
    img2 = rz.blank(raster, (0, 0, 0))
    rz.draw_rect(img2, raster, 10.0, 10.0, 20.5, 30.0, (255, 255, 255))
    assert img2[20, 20, 0] == pytest.approx(127.5)
    assert img2[20, 19, 0] == 255.0 and img2[20, 21, 0] == 0.0


def test_uint8_blend_matches_float_blend_rounded():
    raster = rz.Raster(96, 512.0)
    f = rz.blank(raster, (255, 255, 255))
    u = rz.to_uint8(f)
    for img in (f, u):
        rz.draw_circle(img, raster, 200.0, 300.0, 40.0, (65, 105, 225))
    np.testing.assert_array_equal(rz.to_uint8(f), u)


def test_shapes_outside_or_partly_outside_the_image():
    raster = rz.Raster(32, 100.0)
    img = rz.blank(raster, (0, 0, 0))
    rz.draw_circle(img, raster, -50.0, -50.0, 5.0, (255, 255, 255))  # fully outside: nothing
    assert img.sum() == 0
    rz.draw_circle(img, raster, 0.0, 50.0, 10.0, (255, 255, 255))  # half outside: half a disc
    assert img[:, :, 0].sum() / 255.0 == pytest.approx(0.5 * math.pi * (10 * 0.32) ** 2, rel=0.05)


def test_drawing_touches_only_the_bounding_box():
    raster = rz.Raster(224, 224.0)
    img = rz.blank(raster, (10, 20, 30))
    before = img.copy()
    rz.draw_circle(img, raster, 50.0, 60.0, 7.0, (200, 0, 0))
    changed = np.argwhere(np.any(img != before, axis=2))
    assert changed[:, 0].min() >= 60 - 9 and changed[:, 0].max() <= 60 + 9
    assert changed[:, 1].min() >= 50 - 9 and changed[:, 1].max() <= 50 + 9


def test_bad_resolution_and_polygon():
    for bad in (7, 0, 64.0, "64"):
        with pytest.raises(ValueError):
            rz.Raster(bad, 100.0)
    raster = rz.Raster(32, 32.0)
    with pytest.raises(ValueError):
        rz.draw_polygons(rz.blank(raster, (0, 0, 0)), raster, [np.zeros((2, 2))], (1, 1, 1))


def test_cached_layer_builds_once_and_is_read_only():
    calls = []

    def build():
        calls.append(1)
        return rz.blank(rz.Raster(16, 16.0), (1.4, 2.6, 255.0))

    key = ("test_render", 16, object())
    a = rz.cached_layer(key, build)
    b = rz.cached_layer(key, build)
    assert a is b and len(calls) == 1
    assert a.dtype == np.uint8 and a.shape == (16, 16, 3)
    assert tuple(a[0, 0]) == (1, 3, 255)
    with pytest.raises(ValueError):
        a[0, 0, 0] = 7
