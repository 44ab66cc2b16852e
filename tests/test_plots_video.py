"""Plots (PNG size), video (H.264 MP4 that browsers play, GIF) and the camera overlay (colours
where asked), on synthetic data."""

from __future__ import annotations

import struct
import subprocess

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from vsdemo.camera import PinholeCamera
from vsdemo.config import load_run_config
from vsdemo.overlay import COLORS_RGB, draw_camera_overlay
from vsdemo.plots import plot_balance, plot_image_error, plot_pose_error, plot_visibility
from vsdemo.video import Mp4Writer, write_gif

PLOT_SIZE_PX = (1200, 675)  # 8 x 4.5 in at 150 dpi


@pytest.fixture(scope="module")
def log():
    t = np.arange(0.0, 6.0, 0.005)
    decay = np.exp(-(t % 2.0) / 0.3)[:, None]
    gaze = np.array([0.1, -0.05]) * decay
    gaze[(t > 3.0) & (t < 3.4)] = np.nan  # target not seen
    return {
        "t": t,
        "tasks.gaze.error": gaze,
        "tasks.hand.error": np.array([0.1, -0.05, 0.02, 0.3, -0.1, 0.05]) * decay,
        "com_true_m": np.column_stack([1e-3 * np.sin(t), 1e-3 * np.cos(t), np.full_like(t, 0.8)]),
        "forces_N": np.full((len(t), 24), 60.0),
    }


@pytest.mark.parametrize("which", ["image", "pose", "balance"])
def test_plots_write_png_of_expected_size(tmp_path, log, which):
    path = tmp_path / f"{which}.png"
    if which == "image":
        plot_image_error(log, [2.0, 4.0], path)
    elif which == "pose":
        plot_pose_error(log, [0.0, 2.0, 4.0], path, title="hand")
    else:
        plot_balance(log, path)
    assert path.stat().st_size > 10_000
    with Image.open(path) as img:
        assert img.format == "PNG" and img.size == PLOT_SIZE_PX
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temp file left


def test_the_balance_plot_marks_a_fall(tmp_path, log, monkeypatch):
    import vsdemo.plots as plots

    drawn = []
    finish = plots._finish
    monkeypatch.setattr(plots, "_finish", lambda fig, axes, path: (drawn.append(axes), finish(fig, axes, path)))
    fell = log["t"] >= 2.47
    plot_balance({**log, "truth.fell": fell}, tmp_path / "fell.png", push_times_s=[2.0])
    plot_balance({**log, "truth.fell": np.zeros_like(fell)}, tmp_path / "stood.png", push_times_s=[2.0])
    labels = [[line.get_label() for line in ax.get_lines()] for ax in drawn[0]]
    assert all("fell at 2.47 s" in ax_labels and "push" in ax_labels for ax_labels in labels), labels
    assert not any("fell" in line.get_label() for ax in drawn[1] for line in ax.get_lines())


def test_visibility_plot_draws_the_feature_closest_to_leaving_and_the_wall_point_closest_to_entering(
        tmp_path, monkeypatch):
    import vsdemo.plots as plots

    t = np.linspace(0.0, 2.0, 201)
    fov = np.column_stack([50.0 - 20.0 * t, np.full_like(t, 30.0)])  # the first feature drifts out
    wall = np.column_stack([-100.0 + 40.0 * t, np.full_like(t, -1e9), np.full_like(t, -60.0)])  # one behind the camera
    log = {"t": t, "truth.fov.inside_px": fov, "truth.occlusion.inside_px": wall}
    drawn = {}
    finish = plots._finish
    monkeypatch.setattr(plots, "_finish", lambda fig, axes, path: (drawn.update(axes=axes), finish(fig, axes, path)))
    path = tmp_path / "visibility.png"
    plot_visibility(log, [1.0], path, {"fov": 8.0, "occlusion": 5.0})
    assert path.stat().st_size > 10_000
    fov_ax, wall_ax = drawn["axes"]
    np.testing.assert_allclose(fov_ax.get_lines()[0].get_ydata(), np.minimum(fov[:, 0], 30.0))
    np.testing.assert_allclose(wall_ax.get_lines()[0].get_ydata(), np.maximum(wall[:, 0], -60.0))
    assert [line.get_ydata()[0] for line in fov_ax.get_lines()[1:3]] == [0.0, 8.0]  # border, margin inside
    assert [line.get_ydata()[0] for line in wall_ax.get_lines()[1:3]] == [0.0, -5.0]  # border, margin outside
    with pytest.raises(ValueError, match="no visibility bound"):
        plot_visibility(log, [], path, {"fov": 8.0}, bounds=())


def test_moves_after_the_log_are_not_marked():
    """A run cut short by its duration: the later goal moves get no line (nor a stretched axis)."""
    from matplotlib.figure import Figure

    from vsdemo.plots import _mark_times

    ax = Figure().subplots()
    _mark_times(ax, [0.0, 4.0, 8.0, 12.0], "goal moved", np.linspace(0.0, 6.0, 601))
    assert [line.get_xdata()[0] for line in ax.get_lines()] == [0.0, 4.0]


def test_plot_missing_or_misshapen_column(tmp_path, log):
    with pytest.raises(ValueError, match="no column 'tasks.gaze.error'"):
        plot_image_error({"t": log["t"]}, [], tmp_path / "x.png")
    with pytest.raises(ValueError, match="'tasks.hand.error': expected shape \\(N, 6\\)"):
        plot_pose_error({"t": log["t"], "tasks.hand.error": log["tasks.gaze.error"]}, [], tmp_path / "x.png")


def _top_level_boxes(data: bytes) -> list[str]:
    """MP4 top-level box types, in file order (ISO/IEC 14496-12: 32-bit size, 4-char type)."""
    boxes, pos = [], 0
    while pos + 8 <= len(data):
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if size == 1:
            size = struct.unpack(">Q", data[pos + 8:pos + 16])[0]
        boxes.append(kind.decode("latin-1"))
        if size < 8:
            break
        pos += size
    return boxes


def _frame(k: int, w: int, h: int) -> np.ndarray:
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = 200
    rgb[..., 1] = 4 * k
    return rgb


def test_mp4_is_h264_yuv420p_faststart_with_all_frames(tmp_path):
    path = tmp_path / "camera.mp4"
    with Mp4Writer(path, fps=30, width=161, height=121) as video:  # odd: padded to 162x122
        for k in range(45):
            video.write(_frame(k, 161, 121))
        with pytest.raises(ValueError, match="161x121"):
            video.write(np.zeros((120, 160, 3), np.uint8))
        with pytest.raises(ValueError, match="uint8"):
            video.write(np.zeros((121, 161, 3), np.float32))
        assert not path.exists()  # finalized only on close
    assert [p.name for p in tmp_path.iterdir()] == ["camera.mp4"]
    info = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)],
                          capture_output=True, text=True).stderr
    stream = next(line for line in info.splitlines() if "Video:" in line)
    assert "h264" in stream and "yuv420p" in stream and "162x122" in stream and "30 fps" in stream
    assert imageio_ffmpeg.count_frames_and_secs(str(path)) == (45, 1.5)
    boxes = _top_level_boxes(path.read_bytes())
    assert boxes[0] == "ftyp" and boxes.index("moov") < boxes.index("mdat")  # +faststart
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert meta["size"] == (162, 122)
    decoded = [np.frombuffer(f, np.uint8).reshape(122, 162, 3) for f in reader]
    assert len(decoded) == 45
    for k in (0, 44):
        assert np.abs(decoded[k][60, 80].astype(int) - _frame(k, 161, 121)[60, 80]).max() <= 6


def test_mp4_without_frames_writes_nothing(tmp_path):
    Mp4Writer(tmp_path / "empty.mp4", 30, 64, 48).close()
    assert not list(tmp_path.iterdir())


def test_gif_is_downscaled_and_loops(tmp_path):
    path = tmp_path / "clip.gif"
    write_gif([_frame(k, 640, 480) for k in range(8)], path, fps=10, max_width=320)
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.size == (320, 240)
        assert gif.n_frames == 8 and gif.info["loop"] == 0 and gif.info["duration"] == 100
    with pytest.raises(ValueError):
        write_gif([], tmp_path / "none.gif", fps=10)


# --- overlay ---------------------------------------------------------------------------------
CAMERA = PinholeCamera.from_horizontal_fov(320, 240, 1.0, 0.05, 10.0)
GREY = 128


def _near(img: np.ndarray, row: float, col: float, color: str, r: int = 2, tol: int = 40) -> bool:
    """Some pixel within r of (row, col) has (about) the colour."""
    window = img[max(0, int(row) - r): int(row) + r + 2, max(0, int(col) - r): int(col) + r + 2].astype(int)
    return bool((np.abs(window - np.array(COLORS_RGB[color])).max(axis=2) <= tol).any())


def test_overlay_draws_the_expected_colours_where_asked():
    rgb = np.full((240, 320, 3), GREY, np.uint8)
    s = 2
    out = draw_camera_overlay(
        rgb, CAMERA, scale=s,
        target_px=(100.0, 50.0, 10.0), desired_px=(160.0, 120.0),
        points=[(60.0, 180.0, "orange", "occluder"), (np.nan, 10.0, "blue", "unseen")],
        bounds_px={"image": (0, 0, 319, 239), "interactive": (35, 35, 284, 204), "active": True},
        text_lines=["t = 1.00 s", "|e| = 0.012"],
    )
    assert out.shape == (480, 640, 3) and out.dtype == np.uint8
    assert (rgb == GREY).all()  # input untouched, a new image returned

    def canvas(u, v):  # camera pixel -> (row, col) of the upscaled image
        return (v + 0.5) * s - 0.5, (u + 0.5) * s - 0.5

    row, col = canvas(100.0, 50.0)
    assert _near(out, row, col + 10.0 * s, "green")  # circle of the blob's radius
    assert _near(out, row - 10.0 * s, col, "green")
    assert _near(out, row, col + 5.0, "green")  # its cross
    assert not _near(out, row + 5.0 * s, col + 5.0 * s, "green")  # inside, off the cross
    row, col = canvas(160.0, 120.0)
    assert _near(out, row, col + 10, "white", r=1) and _near(out, row + 10, col, "white", r=1)
    row, col = canvas(60.0, 180.0)
    assert tuple(out[int(round(row)), int(round(col))]) == COLORS_RGB["orange"]  # the dot
    assert not (np.abs(out.astype(int) - COLORS_RGB["blue"]).max(axis=2) <= 40).any()  # NaN: not drawn
    # Active constraint: every bound red; the image bound stays visible on the border.
    assert tuple(out[0, 320]) == COLORS_RGB["red"] and tuple(out[479, 320]) == COLORS_RGB["red"]
    row, col = canvas(160.0, 35.0)
    assert _near(out, row, col, "red", r=1)
    row, col = canvas(35.0, 120.0)
    assert _near(out, row, col, "red", r=1)
    # Text on a dark box, top left.
    assert np.median(out[4:30, 4:80]) < 0.4 * GREY
    assert _near(out, 12, 20, "white", r=8, tol=60)


def test_overlay_inactive_bounds_and_plain_upscale():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8)
    out = draw_camera_overlay(rgb, CAMERA, scale=3)
    np.testing.assert_array_equal(out, np.repeat(np.repeat(rgb, 3, axis=0), 3, axis=1))  # nearest neighbour
    plain = np.full((240, 320, 3), GREY, np.uint8)
    out = draw_camera_overlay(plain, CAMERA, scale=1, bounds_px={"image": (0, 0, 319, 239), "safety": (10, 10, 309, 229),
                                                               "interactive": (30, 30, 289, 209), "active": False})
    assert tuple(out[0, 100]) == COLORS_RGB["yellow"] and tuple(out[30, 100]) == COLORS_RGB["cyan"]
    safety_row = out[10, 10:310]
    dashed = (np.abs(safety_row.astype(int) - COLORS_RGB["yellow"]).max(axis=1) == 0)
    assert 0.4 < dashed.mean() < 0.9  # dashes and gaps
    assert not (np.abs(out.astype(int) - COLORS_RGB["red"]).max(axis=2) == 0).any()
    # A projection far off the image (Z near 0) and a per-point 'active' array are fine.
    out = draw_camera_overlay(plain, CAMERA, scale=2, points=[(3e12, -7e11, "red", "far")], target_px=(1e15, 5.0),
                              bounds_px={"image": (0, 0, 319, 239), "active": np.array([False, True])})
    assert tuple(out[0, 100]) == COLORS_RGB["red"]
    # Only the occlusion acting: the image edge red, the field of view's margins their own colours.
    bounds = {"image": (0, 0, 319, 239), "interactive": (30, 30, 289, 209), "active": True, "acting": ("occlusion",)}
    out = draw_camera_overlay(plain, CAMERA, scale=1, bounds_px=bounds)
    assert tuple(out[0, 100]) == COLORS_RGB["red"] and tuple(out[30, 100]) == COLORS_RGB["cyan"]
    out = draw_camera_overlay(plain, CAMERA, scale=1, bounds_px={**bounds, "acting": ("fov", "occlusion")})
    assert tuple(out[30, 100]) == COLORS_RGB["red"]


@pytest.mark.parametrize(
    "rgb, kwargs, message",
    [
        (np.zeros((240, 320, 3), np.float32), {}, "uint8"),
        (np.zeros((240, 320), np.uint8), {}, "\\(H, W, 3\\)"),
        (np.zeros((120, 160, 3), np.uint8), {}, "the camera 320x240"),
        (np.zeros((240, 320, 3), np.uint8), {"scale": 0}, "scale"),
        (np.zeros((240, 320, 3), np.uint8), {"points": [(1, 2, "purple-ish", "")]}, "unknown colour"),
        (np.zeros((240, 320, 3), np.uint8), {"bounds_px": {"outer": (0, 0, 1, 1)}}, "unknown key"),
    ],
)
def test_overlay_rejects_bad_input(rgb, kwargs, message):
    with pytest.raises(ValueError, match=message):
        draw_camera_overlay(rgb, CAMERA, **kwargs)


def test_only_the_scenario_of_a_paper_figure_is_titled_as_it():
    from vsdemo.scenarios import figure_title

    assert figure_title(load_run_config("gaze_occlusion"), "IBVS image error", 2) == \
        "gaze_occlusion: IBVS image error (paper Fig. 2)"
    assert figure_title(load_run_config("gaze"), "IBVS image error", 2).endswith("(paper Fig. 2)")
    assert figure_title(load_run_config("fov"), "IBVS image error", 2) == \
        "fov: IBVS image error (in the style of paper Fig. 2)"
    assert figure_title(load_run_config("hand_pbvs_model_error"), "PBVS pose error", 4).endswith("(paper Fig. 4)")
    assert figure_title(load_run_config("self_collision"), "PBVS pose error", 4).endswith(
        "(in the style of paper Fig. 4)")
