"""Annotations on the robot's camera image, shared by the web UI's camera panel and the
recorded camera video.

The image is RGB (as rendered), so every colour here is an RGB triple (OpenCV writes the
tuple as given, whatever it calls it). The image is first upscaled by an integer factor with
nearest neighbour, then drawn on, so marks are crisp and finer than one camera pixel.
Coordinates follow :mod:`vsdemo.camera`: pixel (u, v) [px], pixel centres at integers; in the
upscaled image that centre is at (u + 0.5)·scale - 0.5, drawn with OpenCV's sub-pixel
``shift`` so marks sit where the camera model projects, not rounded to a camera pixel.

Legend: the detected target is a green circle with a cross, the desired point (s*) a white
cross, the visibility bounds of the paper's image constraint rectangles (image bound solid,
safety bound dashed, interactive bound in cyan; red while a row of theirs acts: the image edge
for any of them, the field of view's margins for its own rows only).
"""

from __future__ import annotations

import math
from typing import Iterable

import cv2
import numpy as np

from .camera import PinholeCamera

COLORS_RGB: dict[str, tuple[int, int, int]] = {
    "red": (255, 0, 0),
    "green": (0, 255, 0),
    "blue": (40, 120, 255),
    "yellow": (255, 255, 0),
    "cyan": (0, 255, 255),
    "magenta": (255, 0, 255),
    "orange": (255, 150, 0),
    "white": (255, 255, 255),
    "black": (0, 0, 0),
    "grey": (128, 128, 128),
}
TARGET_COLOR, DESIRED_COLOR = "green", "white"
BOUND_COLORS = {"image": "yellow", "safety": "yellow", "interactive": "cyan"}
ACTIVE_COLOR = "red"

_SHIFT = 4  # OpenCV fractional bits: coordinates to 1/16 px
_FAR_PX = 1e5
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def color_rgb(color) -> tuple[int, int, int]:
    """A colour name of COLORS_RGB, or an (r, g, b) triple of 0-255 ints."""
    if isinstance(color, str):
        if color not in COLORS_RGB:
            raise ValueError(f"unknown colour {color!r} (known: {', '.join(COLORS_RGB)})")
        return COLORS_RGB[color]
    rgb = tuple(int(c) for c in color)
    if len(rgb) != 3 or not all(0 <= c <= 255 for c in rgb):
        raise ValueError(f"colour must be a name or an (r, g, b) triple of 0-255, got {color!r}")
    return rgb


class _Canvas:
    """The upscaled image and the camera-pixel -> canvas mapping."""

    def __init__(self, img: np.ndarray, scale: int):
        self.img, self.s = img, scale
        self.h, self.w = img.shape[:2]

    def xy(self, u_px: float, v_px: float) -> tuple[float, float]:
        return (u_px + 0.5) * self.s - 0.5, (v_px + 0.5) * self.s - 0.5

    @staticmethod
    def fixed(x: float, y: float) -> tuple[int, int]:
        """OpenCV fixed point; far off-image points (a projection with Z near 0) are clamped
        so that they cannot overflow its int32 coordinates."""
        x, y = (min(max(c, -_FAR_PX), _FAR_PX) for c in (x, y))
        return int(round(x * (1 << _SHIFT))), int(round(y * (1 << _SHIFT)))

    def line(self, p0, p1, color, thickness: int = 1) -> None:
        cv2.line(self.img, self.fixed(*p0), self.fixed(*p1), color, thickness, cv2.LINE_8, _SHIFT)

    def cross(self, x, y, arm, color, thickness: int = 1) -> None:
        self.line((x - arm, y), (x + arm, y), color, thickness)
        self.line((x, y - arm), (x, y + arm), color, thickness)

    def circle(self, x, y, radius, color, thickness: int = 1) -> None:
        cv2.circle(self.img, self.fixed(x, y), int(round(radius * (1 << _SHIFT))), color, thickness,
                   cv2.LINE_AA, _SHIFT)

    def rectangle(self, bounds_px, color, thickness: int = 1, dash: int | None = None) -> None:
        """Edges at the given pixel coordinates, kept inside the canvas so a bound on the image
        border stays visible. dash: dash length [canvas px], solid when None."""
        u0, v0, u1, v1 = (float(b) for b in bounds_px)
        x0, y0 = self.xy(min(u0, u1), min(v0, v1))
        x1, y1 = self.xy(max(u0, u1), max(v0, v1))
        inset = (thickness - 1) / 2
        x0, x1 = (min(max(x, inset), self.w - 1 - inset) for x in (x0, x1))
        y0, y1 = (min(max(y, inset), self.h - 1 - inset) for y in (y0, y1))
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        for a, b in zip(corners, corners[1:] + corners[:1]):
            if dash is None:
                self.line(a, b, color, thickness)
                continue
            length = math.hypot(b[0] - a[0], b[1] - a[1])
            step = 1.6 * dash  # dash, then a gap of 0.6 dash
            for k in range(int(length // step) + 1):
                f0, f1 = k * step / max(length, 1e-9), min((k * step + dash) / max(length, 1e-9), 1.0)
                if f0 < 1.0:
                    self.line((a[0] + f0 * (b[0] - a[0]), a[1] + f0 * (b[1] - a[1])),
                              (a[0] + f1 * (b[0] - a[0]), a[1] + f1 * (b[1] - a[1])), color, thickness)

    def text(self, org, s: str, font_scale: float, color, outline: bool = True) -> None:
        if not (-self.w <= org[0] <= 2 * self.w and -self.h <= org[1] <= 2 * self.h):
            return  # far off the canvas
        org = (int(round(org[0])), int(round(org[1])))
        if outline:  # a dark halo: the same glyphs shifted by 1 px (a thicker stroke changes their advance)
            for dx, dy in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                cv2.putText(self.img, s, (org[0] + dx, org[1] + dy), _FONT, font_scale, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(self.img, s, org, _FONT, font_scale, color, 1, cv2.LINE_AA)


def _finite_uv(p) -> tuple[float, float] | None:
    if p is None:
        return None
    a = np.asarray(p, dtype=float).ravel()
    if a.size < 2 or not np.all(np.isfinite(a[:2])):
        return None
    return float(a[0]), float(a[1])


def bound_rectangles(camera: PinholeCamera, fov, occlusion) -> dict | None:
    """``draw_camera_overlay``'s bounds_px of the visibility constraints that are on (each None or
    with ``name``, ``enabled``, ``active``, ``safety_px``, ``interactive_px``): the image's edges
    (``camera.edges_px``, as the rows take them) and the field of view's two margins inside them;
    ``acting``: the names of those with a row acting now. The occlusion's margins lie outside the
    image (they keep points out), off the picture: only the edges are drawn for it. None when
    neither is on."""
    on = [c for c in (fov, occlusion) if c is not None and c.enabled]
    if not on:
        return None
    u_lo, v_lo, u_hi, v_hi = camera.edges_px

    def inset(d):
        return (u_lo + d, v_lo + d, u_hi - d, v_hi - d)

    acting = tuple(c.name for c in on if np.any(c.active))
    rectangles = {"image": inset(0.0), "active": bool(acting), "acting": acting}
    if fov in on:
        rectangles["safety"], rectangles["interactive"] = inset(fov.safety_px), inset(fov.interactive_px)
    return rectangles


def draw_camera_overlay(rgb: np.ndarray, camera: PinholeCamera, *, scale: int = 2, target_px=None,
                        desired_px=None, points: Iterable = (), bounds_px: dict | None = None,
                        text_lines: Iterable[str] = ()) -> np.ndarray:
    """A NEW (H·scale, W·scale, 3) uint8 RGB image: ``rgb`` upscaled and annotated.

    target_px: (u, v) or (u, v, radius_px) of the detection, green circle + cross; desired_px:
    (u, v), white cross; points: (u_px, v_px, colour, label) items (colour a COLORS_RGB name),
    a dot and its label; bounds_px: {'image' | 'safety' | 'interactive': (u_min, v_min, u_max,
    v_max), 'active': bool, 'acting': constraint names}, any subset ('active': all red; with
    'acting', the margins red only when 'fov' acts); text_lines: top left, on a dark box. Anything None or
    NaN is not drawn (a target not seen). Text is UTF-8 (OpenCV 5's built-in font draws ë, θ, ±).
    """
    arr = np.asarray(rgb)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"camera image must be an (H, W, 3) uint8 RGB array, got {arr.dtype} {arr.shape}")
    if arr.shape[:2] != (camera.height, camera.width):
        raise ValueError(f"camera image is {arr.shape[1]}x{arr.shape[0]} px, the camera {camera.width}x{camera.height}")
    if isinstance(scale, bool) or not isinstance(scale, (int, np.integer)) or scale < 1:
        raise ValueError(f"scale must be a positive integer, got {scale!r}")
    scale = int(scale)
    c = _Canvas(np.ascontiguousarray(np.repeat(np.repeat(arr, scale, axis=0), scale, axis=1)), scale)
    font_scale = max(0.35, c.h / 800.0)
    mark = 3.0 * scale + 2.0  # size of crosses and dots [canvas px]

    if bounds_px:
        styles = {"image": (max(1, scale), None), "safety": (1, int(3 * scale + 2)), "interactive": (1, None)}
        unknown = set(bounds_px) - set(styles) - {"active", "acting"}
        if unknown:
            raise ValueError(f"bounds_px: unknown key(s) {sorted(unknown)} "
                             "(known: image, safety, interactive, active, acting)")
        active = bool(np.any(bounds_px.get("active", False)))  # a per-point array: any of them
        margins_active = "fov" in bounds_px["acting"] if "acting" in bounds_px else active
        for name, (thickness, dash) in styles.items():
            if bounds_px.get(name) is not None:
                red = active if name == "image" else margins_active
                color = color_rgb(ACTIVE_COLOR if red else BOUND_COLORS[name])
                c.rectangle(bounds_px[name], color, thickness, dash)

    for item in points:
        if len(item) not in (3, 4):
            raise ValueError(f"a point is (u_px, v_px, colour[, label]), got {item!r}")
        uv = _finite_uv(item[:2])
        if uv is None:
            continue
        color = color_rgb(item[2])
        x, y = c.xy(*uv)
        c.circle(x, y, 0.6 * mark, color, -1)
        if len(item) == 4 and item[3]:
            c.text((x + mark, y - mark), str(item[3]), 0.8 * font_scale, color)

    desired = _finite_uv(desired_px)
    if desired is not None:
        x, y = c.xy(*desired)
        c.cross(x, y, 2.0 * mark, color_rgb(DESIRED_COLOR), 1)

    target = _finite_uv(target_px)
    if target is not None:
        x, y = c.xy(*target)
        t = np.asarray(target_px, dtype=float).ravel()
        radius = t[2] * scale if t.size >= 3 and np.isfinite(t[2]) and t[2] > 0 else 0.0
        radius = max(radius, 1.5 * mark)
        green = color_rgb(TARGET_COLOR)
        c.circle(x, y, radius, green, max(1, scale // 2 + 1))
        c.cross(x, y, 0.6 * radius, green, 1)

    lines = [str(s) for s in text_lines]
    if lines:
        (_, text_h), baseline = cv2.getTextSize("Ag", _FONT, font_scale, 1)
        pad, line_h = 4, text_h + baseline + 4
        box_w = max(cv2.getTextSize(s, _FONT, font_scale, 1)[0][0] for s in lines) + 2 * pad
        box_h = line_h * len(lines) + pad
        region = c.img[: min(box_h, c.h), : min(box_w, c.w)]
        region[:] = (region.astype(np.uint16) * 3 // 10).astype(np.uint8)  # darken to 30 %
        for i, s in enumerate(lines):
            c.text((pad, pad + text_h + i * line_h), s, font_scale, COLORS_RGB["white"], outline=False)
    return c.img
