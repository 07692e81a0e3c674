"""Anti-aliased numpy rasteriser that draws 2-D scenes directly at the target resolution.

Why: the tasks render hundreds of thousands of frames for datasets and evaluation, at 32-224 px.
Drawing at 512 px and downscaling (or supersampling) costs a full-size image per frame; here every
shape is drawn straight into the small image with analytic coverage
``clip(0.5 - signed_distance_in_pixels, 0, 1)``, evaluated only inside the shape's bounding box.

Conventions: a square world of side ``world_size`` maps onto a ``resolution`` x ``resolution`` image;
world x grows to the right (image column) and world y grows downwards (image row), as in pygame /
gym-pusht. Pixel (row i, column j) samples the world at its centre ((j + 0.5) / scale,
(i + 0.5) / scale) with ``scale = resolution / world_size`` pixels per world unit.

Static layers (background, walls, goal marker) are drawn once per resolution in float32 and cached
rounded to uint8 (``cached_layer``): a frame is a copy of that layer (a quarter of the bytes of a
float copy, and no full-frame conversion) with the moving shapes composited on top, each touching
only its bounding box. Shapes are evaluated in float32 on precomputed pixel-centre coordinates.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

Colour = Sequence[float]


class Raster:
    """The pixel-centre grid of one resolution over a square world (precomputed once per resolution)."""

    def __init__(self, resolution: int, world_size: float):
        if not isinstance(resolution, (int, np.integer)) or resolution < 8:
            raise ValueError(f"resolution must be an integer >= 8, got {resolution!r}")
        self.resolution = int(resolution)
        self.world_size = float(world_size)
        self.scale = self.resolution / self.world_size  # pixels per world unit
        centres = ((np.arange(self.resolution, dtype=np.float64) + 0.5) / self.scale).astype(np.float32)
        self.xs = centres  # world x of each column centre (float32: half the memory traffic)
        self.ys = centres  # world y of each row centre

    def box(self, xmin: float, ymin: float, xmax: float, ymax: float) -> tuple[int, int, int, int] | None:
        """Rows r0:r1 and columns c0:c1 of the pixels whose coverage can be non-zero for a world box.

        A pixel is touched when its centre lies within half a pixel of the box; one pixel of slack is
        added on each side. Returns None when the box lies outside the image.
        """
        s, n = self.scale, self.resolution
        c0 = max(math.floor(xmin * s - 1.0), 0)
        c1 = min(math.ceil(xmax * s + 1.0), n)
        r0 = max(math.floor(ymin * s - 1.0), 0)
        r1 = min(math.ceil(ymax * s + 1.0), n)
        if c0 >= c1 or r0 >= r1:
            return None
        return r0, r1, c0, c1


def _edge_planes(vertices) -> list[tuple[float, float, float]]:
    """Outward unit normals and offsets (nx, ny, d) of a convex polygon's edges, any winding.

    Plain Python: for the 4-8 vertices of a shape this is several times cheaper than numpy.
    """
    shape = np.shape(vertices)
    if len(shape) != 2 or shape[1] != 2 or shape[0] < 3:
        raise ValueError(f"a polygon needs (k >= 3, 2) vertices, got shape {shape}")
    v = [(float(x), float(y)) for x, y in vertices]
    k = len(v)
    area2 = sum(v[i][0] * v[(i + 1) % k][1] - v[(i + 1) % k][0] * v[i][1] for i in range(k))
    sign = 1.0 if area2 > 0 else -1.0  # area2 > 0: counter-clockwise in (x, y)
    planes = []
    for i in range(k):
        (x0, y0), (x1, y1) = v[i], v[(i + 1) % k]
        nx, ny = sign * (y1 - y0), -sign * (x1 - x0)
        norm = math.hypot(nx, ny)
        nx, ny = nx / norm, ny / norm
        planes.append((nx, ny, nx * x0 + ny * y0))
    return planes


def _blend(img: np.ndarray, box: tuple[int, int, int, int], cov: np.ndarray, colour: Colour) -> None:
    """Composite ``colour`` over ``img[box]`` with per-pixel coverage (float32 or uint8 images)."""
    r0, r1, c0, c1 = box
    col = np.asarray(colour, dtype=np.float32)
    region = img[r0:r1, c0:c1].astype(np.float32)
    region += (col - region) * cov[:, :, None]
    if img.dtype == np.uint8:
        region += 0.5
        img[r0:r1, c0:c1] = region.astype(np.uint8)
    else:
        img[r0:r1, c0:c1] = region


def _coverage(sd_px: np.ndarray) -> np.ndarray:
    """clip(0.5 - signed distance in pixels, 0, 1), in place."""
    np.subtract(0.5, sd_px, out=sd_px)
    return np.clip(sd_px, 0.0, 1.0, out=sd_px)


def draw_polygons(img: np.ndarray, raster: Raster, polygons: Sequence[np.ndarray], colour: Colour) -> None:
    """Fill the union of convex polygons (world coordinates) with anti-aliased edges.

    The union's signed distance is the minimum of the polygons' distances, each the maximum of its
    edge half-plane distances (exact inside and along edges, slightly sharp outside corners, which
    is immaterial within the half-pixel anti-aliasing band). Polygons that should read as one shape
    (the T) must overlap a little, or their shared edge shows as a faint seam.
    """
    planes = [_edge_planes(p) for p in polygons]
    allv = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in polygons], axis=0)
    box = raster.box(allv[:, 0].min(), allv[:, 1].min(), allv[:, 0].max(), allv[:, 1].max())
    if box is None:
        return
    r0, r1, c0, c1 = box
    xs = raster.xs[c0:c1]
    ys = raster.ys[r0:r1, None]
    s = raster.scale
    sd = None
    for poly in planes:
        p = None
        for nx, ny, d in poly:  # distances in pixels: the plane scaled by pixels per unit
            v = (np.float32(s * nx) * xs - np.float32(s * d)) + np.float32(s * ny) * ys
            p = v if p is None else np.maximum(p, v, out=p)
        sd = p if sd is None else np.minimum(sd, p, out=sd)
    _blend(img, box, _coverage(sd), colour)


def draw_rect(img: np.ndarray, raster: Raster, x0: float, y0: float, x1: float, y1: float, colour: Colour) -> None:
    """Fill an axis-aligned rectangle [x0, x1] x [y0, y1] (world coordinates)."""
    draw_polygons(img, raster, [np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])], colour)


def draw_circle(img: np.ndarray, raster: Raster, cx: float, cy: float, radius: float, colour: Colour) -> None:
    """Fill a disc (world coordinates) with anti-aliased edge."""
    box = raster.box(cx - radius, cy - radius, cx + radius, cy + radius)
    if box is None:
        return
    r0, r1, c0, c1 = box
    s = np.float32(raster.scale)
    dx2 = np.square(raster.xs[c0:c1] - np.float32(cx))
    dy2 = np.square(raster.ys[r0:r1] - np.float32(cy))
    sd = np.sqrt(dy2[:, None] + dx2[None, :])
    sd -= np.float32(radius)
    sd *= s
    _blend(img, box, _coverage(sd), colour)


def blank(raster: Raster, colour: Colour) -> np.ndarray:
    """A float32 (R, R, 3) image filled with ``colour``."""
    img = np.empty((raster.resolution, raster.resolution, 3), dtype=np.float32)
    img[:] = np.asarray(colour, dtype=np.float32)
    return img


def to_uint8(img: np.ndarray) -> np.ndarray:
    """Round a float image in [0, 255] to uint8."""
    return (np.clip(img, 0.0, 255.0) + 0.5).astype(np.uint8)


_LAYERS: dict[tuple, np.ndarray] = {}
_RASTERS: dict[tuple[int, float], Raster] = {}


def raster_for(resolution: int, world_size: float) -> Raster:
    """The shared Raster of a (resolution, world size), built on first use."""
    key = (int(resolution), float(world_size))
    r = _RASTERS.get(key)
    if r is None:
        r = _RASTERS[key] = Raster(resolution, world_size)
    return r


def cached_layer(key: tuple, build: Callable[[], np.ndarray]) -> np.ndarray:
    """The uint8 static layer stored under ``key`` (task, resolution, ...), built once by ``build``.

    ``build`` returns a float32 image; the cached copy is rounded to uint8 and marked read-only, so
    callers copy it before compositing moving shapes.
    """
    layer = _LAYERS.get(key)
    if layer is None:
        layer = to_uint8(build())
        layer.setflags(write=False)
        _LAYERS[key] = layer
    return layer
