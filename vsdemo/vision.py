"""Image -> target measurement with OpenCV (no pybullet): a coloured sphere of known radius.

Pipeline of ColorBlobDetector.detect:
1. HSV threshold (a hue range may wrap through 0, as red does), largest 8-connected component.
2. Image moments of that component: centroid and area. The centroid is the centre of the
   sphere's projected ellipse, which is NOT the projection of the sphere's centre off the
   optical axis (up to ~1.2 px apart at 0.5 m in a 320x240 corner): it is corrected with the
   exact ellipse geometry (below) and the corrected point is reported in u_px, v_px.
3. Depth, two estimates, both exposed:
   * Z_size_m from the apparent size and the known radius. A sphere of radius R at distance D
     whose centre direction makes an angle theta with the optical axis projects (normalized
     image plane) to an ellipse of area pi*cos(a)*sin(a)^2 / (cos(a)^2 - sin(theta)^2)^1.5,
     centred at radial distance sin(theta)*cos(theta) / (cos(a)^2 - sin(theta)^2), with
     sin(a) = R/D. Both are solved for (a, theta). PyBullet draws the sphere as an inscribed
     mesh: its silhouette radius is SPHERE_MESH_SILHOUETTE_FACTOR x R (measured).
   * Z_depth_m from the depth buffer, when one is given: every blob pixel back-projected gives
     a range r along its ray at an angle g from the centre direction; the sphere's centre is
     then at D = r*cos(g) + sqrt(R'^2 - r^2*sin(g)^2). The median over the blob's inner pixels
     is robust to partial occlusion. R' = SPHERE_MESH_FRONT_FACTOR x R (measured).
   Z_m is Z_depth_m when a depth image is given and it gives a finite value, else Z_size_m.
   Measured (0.05 m sphere, 0.5-3 m, random mesh orientations): at 320x240 depth buffer
   0.02 % median / 0.06 % max error, size 0.3 % / 1.2 %; at 160x120 the size estimate reaches
   9 % at 3 m (blob radius ~2.4 px) while the depth buffer stays under 0.1 %. With a partly
   hidden target the size estimate is biased (+5 % at 90 % visible, +36 % at 54 %), the depth
   buffer one is not (0.05 %, 0.3 %); the centroid then moves away from the occluder
   (1.2 px at 90 % visible, 5.6 px at 54 %, sphere at 1 m).

Pixel convention and eq. 28: see vsdemo.camera. Pixel noise, occlusion reasoning and the
robot's own body in the image are the caller's business.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vsdemo.camera import PinholeCamera

# Target colour for the simulator's sphere (RGBA, for createVisualShape) and the HSV range
# (OpenCV: H in [0, 180), S and V in [0, 255]) the detector uses by default. The renderer
# shades pure red to H=0, S=255, V=153..253 (ambient 0.6); the hue range wraps through 0 so
# that a real red (H near 179) is also accepted.
TARGET_RGBA = (1.0, 0.0, 0.0, 1.0)
TARGET_HSV_LOW = (170, 120, 50)
TARGET_HSV_HIGH = (10, 255, 255)

# Marker dot colours (RGB in [0, 1], for the URDF) and their HSV ranges (OpenCV units). Hue is
# unchanged by the renderer's shading; the robot's own orange (H 15) and greys (S 0) stay out.
MARKER_RGB = {
    "green": (0.0, 1.0, 0.0),
    "blue": (0.0, 0.0, 1.0),
    "yellow": (1.0, 1.0, 0.0),
    "magenta": (1.0, 0.0, 1.0),
    "cyan": (0.0, 1.0, 1.0),
}
MARKER_HSV_RANGES = {
    "green": ((50, 120, 50), (70, 255, 255)),
    "blue": ((110, 120, 50), (130, 255, 255)),
    "yellow": ((25, 120, 50), (35, 255, 255)),
    "magenta": ((140, 120, 50), (160, 255, 255)),
    "cyan": ((80, 120, 50), (100, 255, 255)),
}

# PyBullet's sphere mesh lies inside the true sphere. Silhouette radius / true radius, from the
# blob area of 0.05 m spheres at 0.5-3 m in 60 random orientations at 320x240: median 0.9636
# (per-depth medians 0.961-0.965, single frames 0.952-0.973) ...
SPHERE_MESH_SILHOUETTE_FACTOR = 0.963
# ... and the effective radius of its front surface in the depth buffer: with the true radius
# the centre came out 2.4-2.6 mm (0.05 R) too far at every depth.
SPHERE_MESH_FRONT_FACTOR = 0.950

_NAN = float("nan")


@dataclass
class TargetMeasurement:
    """One detection. Pixel fields in px, normalized x, y (eq. 16/28), depths in m.

    u_px, v_px: the sphere centre's projection estimated from the blob (centroid corrected
    for the ellipse offset); centroid_u_px, centroid_v_px: the raw moment centroid.
    Z_m: the depth used (see module docstring); Z_size_m, Z_depth_m: both estimates.
    touches_border: the blob reaches the image border (size and centre then biased).
    All float fields are NaN and pixel_count is 0 when not detected.
    """

    detected: bool
    u_px: float = _NAN
    v_px: float = _NAN
    x: float = _NAN
    y: float = _NAN
    Z_m: float = _NAN
    radius_px: float = _NAN
    pixel_count: int = 0
    centroid_u_px: float = _NAN
    centroid_v_px: float = _NAN
    Z_size_m: float = _NAN
    Z_depth_m: float = _NAN
    touches_border: bool = False

    @classmethod
    def not_detected(cls) -> "TargetMeasurement":
        return cls(detected=False)


def _ellipse_area(alpha: float, theta: float) -> float:
    """Normalized-plane area of the projection of a cone of half-angle alpha whose axis is
    theta from the optical axis (the silhouette of a sphere with sin(alpha) = R/D)."""
    ca, sa, st = math.cos(alpha), math.sin(alpha), math.sin(theta)
    denom = ca * ca - st * st
    if denom <= 0.0:
        return math.inf  # silhouette is not a bounded ellipse (sphere reaches the camera plane)
    return math.pi * ca * sa * sa / denom**1.5


def _ellipse_area_dalpha(alpha: float, theta: float) -> float:
    """d(_ellipse_area)/d(alpha): pi sin(a) [(2c² - s²)(c² - st²) + 3c²s²] / (c² - st²)^(5/2)."""
    ca, sa, st = math.cos(alpha), math.sin(alpha), math.sin(theta)
    c2, s2, denom = ca * ca, sa * sa, ca * ca - st * st
    if denom <= 0.0:
        return math.inf
    return math.pi * sa * ((2.0 * c2 - s2) * denom + 3.0 * c2 * s2) / denom**2.5


def _alpha_from_area(area_n: float, theta: float, alpha0: float | None = None) -> float:
    """Invert _ellipse_area in alpha (increasing in alpha on (0, pi/2 - theta)): Newton steps
    from alpha0 (default: the small-sphere guess A ~ pi a² / cos³(theta)), kept inside a
    bisection bracket: a few steps to 1e-15 rad, 5-10x faster than the 60 bisections it replaced."""
    lo, hi = 0.0, 0.5 * math.pi - theta
    alpha = math.sqrt(area_n * math.cos(theta) ** 3 / math.pi) if alpha0 is None else alpha0
    if not lo < alpha < hi:
        alpha = 0.5 * (lo + hi)
    for _ in range(60):
        f = _ellipse_area(alpha, theta) - area_n
        if f < 0.0:
            lo = alpha
        else:
            hi = alpha
        slope = _ellipse_area_dalpha(alpha, theta)
        nxt = alpha - f / slope if 0.0 < slope < math.inf else math.nan
        if not lo <= nxt <= hi:  # Newton left the bracket (or had no finite slope): bisect
            nxt = 0.5 * (lo + hi)
        if abs(nxt - alpha) <= 1e-15 or hi - lo <= 1e-15:
            return nxt
        alpha = nxt
    return alpha


def _theta_from_ellipse_centre(rho0: float, alpha: float) -> float:
    """Angle of the sphere centre from the optical axis, given the radial distance rho0 of the
    ellipse centre in the normalized plane: solves rho0*sin(a)^2*t^2 + t - rho0*cos(a)^2 = 0
    for t = tan(theta) (from rho0 = sin(th)cos(th)/(cos(a)^2 - sin(th)^2))."""
    sa2 = math.sin(alpha) ** 2
    if rho0 <= 0.0:
        return 0.0
    if sa2 < 1e-12:
        return math.atan(rho0)
    ca2 = 1.0 - sa2
    t = (-1.0 + math.sqrt(1.0 + 4.0 * rho0 * rho0 * sa2 * ca2)) / (2.0 * rho0 * sa2)
    return math.atan(t)


def to_hsv(rgb: np.ndarray) -> np.ndarray:
    """OpenCV's HSV (H in [0, 179]) of an RGB image: what the detectors threshold."""
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)


def _check_hsv(name: str, value) -> tuple[int, int, int]:
    arr = np.asarray(value)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 numbers (H, S, V), got {value!r}")
    h, s, v = (int(a) for a in arr)
    if not (0 <= h <= 179 and 0 <= s <= 255 and 0 <= v <= 255):
        raise ValueError(f"{name} must have H in [0, 179], S and V in [0, 255] (OpenCV), got {value!r}")
    return h, s, v


class ColorBlobDetector:
    """Detects a uniformly coloured sphere of known radius (paper's point target).

    camera: the PinholeCamera the images come from (their size must match).
    target_radius_m: the sphere's true radius [m].
    hsv_low, hsv_high: OpenCV HSV bounds, inclusive; hsv_low[0] > hsv_high[0] means the hue
    range wraps through 0 (e.g. 170..10 for red).
    min_pixels: smaller blobs count as not detected (noise, a sliver at the border).
    silhouette_factor, front_factor: PyBullet's inscribed sphere mesh (use 1.0 for a real
    sphere).
    """

    def __init__(
        self,
        camera: PinholeCamera,
        target_radius_m: float,
        hsv_low=TARGET_HSV_LOW,
        hsv_high=TARGET_HSV_HIGH,
        min_pixels: int = 5,
        silhouette_factor: float = SPHERE_MESH_SILHOUETTE_FACTOR,
        front_factor: float = SPHERE_MESH_FRONT_FACTOR,
    ) -> None:
        if not isinstance(camera, PinholeCamera):
            raise ValueError(f"camera must be a PinholeCamera, got {type(camera).__name__}")
        if not (math.isfinite(target_radius_m) and target_radius_m > 0):
            raise ValueError(f"target_radius_m must be a finite positive number, got {target_radius_m!r}")
        if int(min_pixels) < 1:
            raise ValueError(f"min_pixels must be >= 1, got {min_pixels!r}")
        for name, factor in (("silhouette_factor", silhouette_factor), ("front_factor", front_factor)):
            if not (0.5 < factor <= 1.0):
                raise ValueError(f"{name} must be in (0.5, 1], got {factor!r}")
        self.camera = camera
        self.target_radius_m = float(target_radius_m)
        self.hsv_low = _check_hsv("hsv_low", hsv_low)
        self.hsv_high = _check_hsv("hsv_high", hsv_high)
        if self.hsv_low[1] > self.hsv_high[1] or self.hsv_low[2] > self.hsv_high[2]:
            raise ValueError(f"hsv_low S, V must not exceed hsv_high S, V: {hsv_low} vs {hsv_high}")
        self.min_pixels = int(min_pixels)
        self.silhouette_radius_m = self.target_radius_m * silhouette_factor
        self.front_radius_m = self.target_radius_m * front_factor

    # --- steps ------------------------------------------------------------------------------
    def threshold(self, rgb: np.ndarray, hsv: np.ndarray | None = None) -> np.ndarray:
        """(H, W) uint8 mask, 255 where the colour is in the HSV range. ``hsv``: the image
        already converted by :func:`to_hsv` (detectors of several colours share one)."""
        self._check_rgb(rgb)
        if hsv is None:
            hsv = to_hsv(rgb)
        (h0, s0, v0), (h1, s1, v1) = self.hsv_low, self.hsv_high
        if h0 <= h1:
            return cv2.inRange(hsv, (h0, s0, v0), (h1, s1, v1))
        return cv2.bitwise_or(
            cv2.inRange(hsv, (h0, s0, v0), (179, s1, v1)), cv2.inRange(hsv, (0, s0, v0), (h1, s1, v1))
        )

    def detect(self, rgb: np.ndarray, depth_m: np.ndarray | None = None,
               hsv: np.ndarray | None = None) -> TargetMeasurement:
        """rgb: (H, W, 3) uint8 RGB image of this camera; depth_m: optional (H, W) metric Z [m];
        hsv: optional, ``to_hsv(rgb)`` if the caller has it."""
        self._check_rgb(rgb)
        if depth_m is not None:
            self._check_depth(depth_m)
        mask = self.threshold(rgb, hsv)
        # Components are labelled only inside the box of the in-range pixels (the same components:
        # none crosses the box), a few hundred pixels instead of the whole image.
        x0, y0, box_w, box_h = cv2.boundingRect(mask)
        if box_w == 0:
            return TargetMeasurement.not_detected()
        count, labels, stats, _ = cv2.connectedComponentsWithStats(
            mask[y0 : y0 + box_h, x0 : x0 + box_w], connectivity=8)
        areas = stats[1:, cv2.CC_STAT_AREA]
        label = 1 + int(np.argmax(areas))
        pixel_count = int(stats[label, cv2.CC_STAT_AREA])
        if pixel_count < self.min_pixels:
            return TargetMeasurement.not_detected()
        left, top = int(stats[label, cv2.CC_STAT_LEFT]), int(stats[label, cv2.CC_STAT_TOP])
        w, h = int(stats[label, cv2.CC_STAT_WIDTH]), int(stats[label, cv2.CC_STAT_HEIGHT])
        blob = (labels[top : top + h, left : left + w] == label).astype(np.uint8)
        left, top = left + x0, top + y0  # image coordinates from here on
        m = cv2.moments(blob, binaryImage=True)
        centroid_u = left + m["m10"] / m["m00"]
        centroid_v = top + m["m01"] / m["m00"]
        touches_border = left == 0 or top == 0 or left + w == self.camera.width or top + h == self.camera.height

        cam = self.camera
        xe, ye = cam.pixel_to_normalized(centroid_u, centroid_v)
        rho0, phi = math.hypot(xe, ye), math.atan2(ye, xe)
        area_n = pixel_count / (cam.fx * cam.fy)

        # Size: solve area and ellipse-centre equations for (alpha, theta); converges in a few
        # rounds since the centre correction is second order in alpha.
        theta, alpha = math.atan(rho0), None
        for _ in range(4):
            alpha = _alpha_from_area(area_n, theta, alpha)
            theta = _theta_from_ellipse_centre(rho0, alpha)
        D_size = self.silhouette_radius_m / math.sin(alpha)
        Z_size = D_size * math.cos(theta)

        Z_depth = _NAN
        if depth_m is not None:
            ys, xs = np.nonzero(blob)
            Z_pix = np.asarray(depth_m[ys + top, xs + left], dtype=float)
            for _ in range(2):
                D_depth = self._centre_distance_from_depth(xs + left, ys + top, Z_pix, theta, phi, alpha)
                if not math.isfinite(D_depth) or D_depth <= self.silhouette_radius_m:
                    break
                # The depth buffer fixes alpha better than the (quantized) area: redo the centre.
                alpha = math.asin(self.silhouette_radius_m / D_depth)
                theta = _theta_from_ellipse_centre(rho0, alpha)
                Z_depth = D_depth * math.cos(theta)

        x_c, y_c = math.tan(theta) * math.cos(phi), math.tan(theta) * math.sin(phi)
        u_c, v_c = cam.normalized_to_pixel(x_c, y_c)
        Z_m = Z_depth if math.isfinite(Z_depth) else Z_size
        return TargetMeasurement(
            detected=True,
            u_px=float(u_c),
            v_px=float(v_c),
            x=x_c,
            y=y_c,
            Z_m=float(Z_m),
            radius_px=math.sqrt(pixel_count / math.pi),
            pixel_count=pixel_count,
            centroid_u_px=float(centroid_u),
            centroid_v_px=float(centroid_v),
            Z_size_m=float(Z_size),
            Z_depth_m=float(Z_depth),
            touches_border=bool(touches_border),
        )

    # --- helpers ----------------------------------------------------------------------------
    def _centre_distance_from_depth(self, u, v, Z_pix, theta, phi, alpha) -> float:
        """Median distance [m] to the sphere centre implied by the blob pixels' depths.

        Only pixels whose ray is within 0.7*alpha of the centre direction are used: near the
        silhouette the faceted mesh departs most from a sphere and the formula is ill-posed.
        """
        cam = self.camera
        x, y = cam.pixel_to_normalized(u, v)
        norm = np.sqrt(1.0 + x * x + y * y)
        valid = np.isfinite(Z_pix) & (Z_pix > cam.near_m) & (Z_pix < 0.999 * cam.far_m)
        centre_dir = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])
        cos_g = (centre_dir[0] * x + centre_dir[1] * y + centre_dir[2]) / norm
        inner = valid & (cos_g >= math.cos(0.7 * alpha))
        if not np.any(inner):
            inner = valid  # tiny blob: use all it has
        if not np.any(inner):
            return _NAN
        r = Z_pix[inner] * norm[inner]  # range along each pixel's ray
        cg = np.clip(cos_g[inner], -1.0, 1.0)
        sin2 = 1.0 - cg * cg
        D = r * cg + np.sqrt(np.maximum(self.front_radius_m**2 - r * r * sin2, 0.0))
        return float(np.median(D))

    def _check_rgb(self, rgb) -> None:
        if not isinstance(rgb, np.ndarray):
            raise ValueError(f"rgb must be a numpy array, got {type(rgb).__name__}")
        expected = (self.camera.height, self.camera.width, 3)
        if rgb.shape != expected:
            raise ValueError(f"rgb must have shape {expected} (H, W, RGB) for this camera, got {rgb.shape}")
        if rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be uint8, got {rgb.dtype}")

    def _check_depth(self, depth_m) -> None:
        if not isinstance(depth_m, np.ndarray):
            raise ValueError(f"depth_m must be a numpy array, got {type(depth_m).__name__}")
        expected = (self.camera.height, self.camera.width)
        if depth_m.shape != expected:
            raise ValueError(f"depth_m must have shape {expected} for this camera, got {depth_m.shape}")
        if not np.issubdtype(depth_m.dtype, np.floating):
            raise ValueError(f"depth_m must be a float array of metres, got {depth_m.dtype}")
