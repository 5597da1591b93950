import errno
import subprocess
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from conftest import walking_clip
from keytween.cli import main
from keytween.errors import InputError
from keytween.evaluation.refinement_plot import plot_refinement
from keytween.motion import Keyframes, Motion
from keytween.render import Camera, gif_delays_cs, render_frame, render_motion

SIZE = (320, 240)


def clip(frames: int = 40, fps: float = 20.0, keyframe_frames=(10,), text="a person walks and turns", **kwargs):
    """A walking motion whose keyframes pin the whole pose, as the sampler gets them from a clip."""
    joints = walking_clip(frames, fps=fps, **kwargs)
    return Motion(joints, fps, text, Keyframes.from_joints(joints, list(keyframe_frames)))


def read_mp4(path):
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    frames = [np.frombuffer(data, np.uint8).reshape(height, width, 3) for data in reader]
    return meta, frames


def read_gif(path):
    with Image.open(path) as image:
        frames, delays = [], []
        for i in range(image.n_frames):
            image.seek(i)
            delays.append(image.info["duration"])
            frames.append(np.asarray(image.convert("RGB")))
        return image.size, frames, delays


def highlighted(frame, columns=slice(None)):
    """Whether the orange keyframe frame shows along the top edge of the picture (in the given columns)."""
    edge = frame[1:4, columns].astype(int)
    return (edge[..., 0] - edge[..., 2]).mean() > 60


def plain(frame, columns=slice(None)):
    return (255 - frame[1:4, columns].astype(int)).max() < 40


@pytest.mark.slow
@pytest.mark.parametrize("fps", [20.0, 30.0, 12.5])
def test_mp4_states_the_motions_frame_rate_and_every_frame(tmp_path, fps):
    motion = clip(fps=fps)
    path = render_motion(motion, tmp_path / "walk.mp4", size=SIZE)
    meta, frames = read_mp4(path)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert meta["fps"] == pytest.approx(fps, abs=1e-9)
    assert len(frames) == motion.num_frames and meta["size"] == SIZE
    count, seconds = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert count == motion.num_frames and seconds == pytest.approx(motion.duration, abs=1.01 / fps)
    # The figure moves, and the keyframe highlight shows on the keyframe's frame only.
    assert np.abs(frames[0].astype(int) - frames[25]).max() > 100
    assert highlighted(frames[10]) and plain(frames[9]) and plain(frames[11])
    assert not list(tmp_path.glob(".*partial*"))


@pytest.mark.slow
@pytest.mark.parametrize("fps,delays", [(20.0, {50}), (30.0, {30, 40}), (12.5, {80})])
def test_gif_delays_keep_the_motions_speed(tmp_path, fps, delays):
    motion = clip(fps=fps)
    size, frames, read_delays = read_gif(render_motion(motion, tmp_path / "walk.gif", size=SIZE))
    assert size == SIZE and len(frames) == motion.num_frames
    assert set(read_delays) == delays
    starts = np.concatenate([[0], np.cumsum(read_delays)])
    assert np.abs(starts - 1000 * np.arange(len(starts)) / fps).max() <= 5
    assert np.abs(frames[0].astype(int) - frames[25]).max() > 100
    assert highlighted(frames[10]) and plain(frames[9]) and plain(frames[11])


def test_gif_delays_cs_sum_to_the_duration():
    assert gif_delays_cs(3, 30.0) == [3, 4, 3] and sum(gif_delays_cs(300, 30.0)) == 1000
    assert gif_delays_cs(4, 40.0) == [3, 2, 3, 2]


@pytest.mark.slow
def test_another_video_rate_resamples_at_the_same_speed(tmp_path):
    motion = clip(fps=20.0)
    meta, frames = read_mp4(render_motion(motion, tmp_path / "walk.mp4", fps=30, size=SIZE))
    assert meta["fps"] == 30.0 and len(frames) == 60  # 2 s either way
    assert highlighted(frames[15]) and plain(frames[14]) and plain(frames[16])


@pytest.mark.slow
def test_partial_keyframes_and_the_flags(tmp_path):
    joints = walking_clip(40)
    keyframes = Keyframes.from_joints(joints, [5, 20], joint_ids=[0, 20], with_facing=True)
    motion = Motion(joints, 20.0, None, keyframes)
    meta, frames = read_mp4(render_motion(motion, tmp_path / "walk.mp4", size=SIZE, camera="follow"))
    assert highlighted(frames[20]) and plain(frames[19])
    bare = render_motion(motion, tmp_path / "bare.mp4", size=SIZE, show_keyframes=False, show_trajectory=False)
    _, bare_frames = read_mp4(bare)
    assert plain(bare_frames[20]) and np.abs(bare_frames[20].astype(int) - frames[20]).max() > 100


@pytest.mark.slow
def test_samples_side_by_side_share_one_timeline(tmp_path):
    first = clip(40, keyframe_frames=(10,))
    second = clip(30, keyframe_frames=(25,), seed=1, turn=-1.0, text="a person walks and turns right")
    meta, frames = read_mp4(render_motion([first, second], tmp_path / "two.mp4", size=(480, 240)))
    assert len(frames) == 40 and meta["size"] == (480, 240) and meta["fps"] == 20.0
    left, right = slice(0, 240), slice(240, 480)
    assert highlighted(frames[10], left) and plain(frames[10], right)
    assert highlighted(frames[25], right) and plain(frames[25], left)
    # Past its end the shorter sample holds its last pose while the longer one goes on.
    assert np.abs(frames[35][40:-40, 250:470].astype(int) - frames[39][40:-40, 250:470]).mean() < 1.0
    assert np.abs(frames[35][40:-40, 10:230].astype(int) - frames[39][40:-40, 10:230]).max() > 100


def test_the_figure_stands_upright_and_is_not_mirrored():
    joints = walking_clip(20, turn=0.0)  # faces +Z throughout
    image = render_frame(Motion(joints, 20.0), 0, size=SIZE, camera=Camera("fixed", azimuth=0.0, elevation=10.0))
    panel = image[:-50].astype(int)
    red, green, blue = panel[..., 0], panel[..., 1], panel[..., 2]
    rows, cols = np.indices(red.shape)
    left_side = (blue > 140) & (red < 90)  # the left limbs are blue
    right_side = (red > 150) & (blue < 90) & (green < 90)
    dark = (red < 90) & (green < 90) & (blue < 90)  # spine and head
    # Facing the camera, the character's left is on the picture's right; the head is on top, the feet low.
    assert cols[left_side].mean() > cols[right_side].mean()
    assert rows[dark].min() < min(rows[left_side].min(), rows[right_side].min())
    assert max(rows[left_side].max(), rows[right_side].max()) > rows[dark].max()


@pytest.mark.parametrize(
    "make,message",
    [
        (lambda tmp: render_motion(clip(), tmp / "walk.avi"), "unsupported video type"),
        (lambda tmp: render_motion([], tmp / "walk.mp4"), "no motions"),
        (lambda tmp: render_motion([clip(), clip(fps=30.0)], tmp / "walk.mp4"), "one frame rate"),
        (lambda tmp: render_motion(clip(), tmp / "walk.mp4", size=(321, 240)), "even"),
        (lambda tmp: render_motion(clip(), tmp / "walk.mp4", size=(40, 40)), "too small"),
        (lambda tmp: render_motion(clip(), tmp / "walk.gif", fps=60), "at most 50"),
        (lambda tmp: render_motion(clip(), tmp / "walk.mp4", fps=0), "positive"),
        (lambda tmp: render_motion(clip(), tmp / "missing" / "walk.mp4"), "does not exist"),
        (lambda tmp: render_motion(clip(), tmp / "walk.mp4", camera="orbit"), "camera mode"),
    ],
)
def test_bad_requests_raise_input_error(tmp_path, make, message):
    with pytest.raises(InputError, match=message):
        make(tmp_path)
    assert not list(tmp_path.iterdir())


def test_an_empty_motion_is_refused(tmp_path):
    motion = clip()
    motion.joints = np.zeros((0, 22, 3), np.float32)
    with pytest.raises(InputError, match="empty motion"):
        render_motion(motion, tmp_path / "walk.gif")


@pytest.mark.slow
def test_cli_render_and_its_errors(tmp_path, capsys):
    source = clip().save(tmp_path / "walk.npz")
    out = tmp_path / "walk.gif"
    assert main(["render", str(source), "--out", str(out), "--size", "320x240", "--no-trajectory"]) == 0
    assert "40 frames at 20 fps" in capsys.readouterr().out
    assert read_gif(out)[0] == SIZE
    for argv, message in [
        (["render", str(source), "--out", str(out)], "--force"),
        (["render", str(source), "--out", str(tmp_path / "walk.webm")], "unsupported video type"),
        (["render", str(source), "--out", str(tmp_path / "a.mp4"), "--size", "big"], "640x480"),
        (["render", str(tmp_path / "none.npz"), "--out", str(tmp_path / "b.mp4")], "not found"),
    ]:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("keytween render: error:") and err.count("\n") == 1 and message in err


@pytest.mark.slow
def test_plot_refinement_writes_a_png(tmp_path):
    before = walking_clip(40)[:, 0]
    after = before + np.linspace(0.0, 0.3, 40)[:, None] * [1.0, 0.0, 0.5]
    weights = np.exp(-(((np.arange(40)[:, None] - [10, 30]) / 5.0) ** 2)).sum(1)[:, None] * [1.0, 0.2, 1.0]
    for name, w in (("weights.png", weights), ("correction.png", None)):
        path = plot_refinement(before, after, w, [10, 30], tmp_path / name, fps=20.0)
        with Image.open(path) as image:
            assert image.format == "PNG" and image.size[0] > 600
    with pytest.raises(InputError, match="same shape"):
        plot_refinement(before, after[:-1], None, [10], tmp_path / "x.png")
    with pytest.raises(InputError, match="outside"):
        plot_refinement(before, after, None, [40], tmp_path / "x.png")
    with pytest.raises(InputError, match=".png"):
        plot_refinement(before, after, None, [10], tmp_path / "x.jpg")


@pytest.mark.slow
def test_cli_plot_refinement(tmp_path, capsys):
    motion = clip(keyframe_frames=(0, 39))
    before = Motion(motion.joints + np.float32(0.1), motion.fps, motion.text).save(tmp_path / "before.npz")
    after = motion.save(tmp_path / "after.npz")
    out = tmp_path / "fig.png"
    assert main(["plot", "refinement", "--before", str(before), "--after", str(after), "--out", str(out)]) == 0
    assert "2 keyframes" in capsys.readouterr().out
    with Image.open(out) as image:
        assert image.format == "PNG"
    short = Motion(motion.joints[:20], motion.fps).save(tmp_path / "short.npz")
    assert (
        main(["plot", "refinement", "--before", str(short), "--after", str(after), "--out", str(out), "--force"]) == 2
    )
    assert "must match" in capsys.readouterr().err


def test_text_is_shown_as_typed_never_parsed_as_maths():
    # "$\foo$" is not valid mathtext: parsed, it made matplotlib raise while drawing.
    motion = clip(text=r"a person walks $\foo$ and costs $5")
    with_dollars = render_frame(motion, 0, size=SIZE)
    plain_text = render_frame(clip(text="a person walks and turns"), 0, size=SIZE)
    assert with_dollars.shape == (SIZE[1], SIZE[0], 3)
    heading = slice(0, 30)
    assert (with_dollars[heading] < 128).sum() > (plain_text[heading] < 128).sum()  # the longer heading shows


def test_counter_changes_every_frame_and_frames_match_what_the_writer_sends():
    from keytween.render.video import _build_renderer

    renderer = _build_renderer([clip(frames=12)], 20.0, SIZE, ".gif", None, "auto", True, True)
    sent = [image.copy() for image in renderer.canvas_frames()]
    frames = list(renderer.frames_iter())
    assert all(np.array_equal(a[..., :3], b) for a, b in zip(sent, frames, strict=True))
    counter = (slice(SIZE[1] - 20, SIZE[1] - 10), slice(0, SIZE[0] // 2))  # above the timeline's bar
    dark = [(frame[counter] < 160).any(-1) for frame in frames]
    assert all(mask.sum() > 20 for mask in dark)  # the counter's text is drawn
    assert all(not np.array_equal(a, b) for a, b in zip(dark[:-1], dark[1:], strict=True))  # and moves on


@pytest.mark.parametrize("camera", ["fixed", "follow"])
def test_frames_drawn_in_the_videos_colours_are_the_rgb_frames_converted(camera):
    # The MP4's frames are drawn with every colour already in Y'CbCr: the same picture as drawn in RGB and
    # converted, up to rounding at antialiased edges.
    from keytween.render.colours import vuya_to_rgb
    from keytween.render.video import _build_renderer

    joints = walking_clip(24)
    motion = Motion(joints, 20.0, "a person walks", Keyframes.from_joints(joints, [5, 15], joint_ids=[0, 20]))
    video = _build_renderer([motion, clip(24)], 20.0, (480, 240), ".mp4", None, camera, True, True)
    rgb = _build_renderer([motion, clip(24)], 20.0, (480, 240), ".gif", None, camera, True, True)
    for k, (drawn, wanted) in enumerate(zip(video.canvas_frames(), rgb.frames_iter(), strict=True)):
        error = np.abs(vuya_to_rgb(drawn).astype(int) - wanted)
        assert error.mean() < 0.3 and np.percentile(error, 99.9) <= 3 and error.max() <= 16, k


def _blank_axes():
    """A 240 x 180 Agg canvas with white, axis-less unit axes, drawn once (what a test's strokes go onto)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(2.4, 1.8), dpi=100, facecolor="white")
    canvas = FigureCanvasAgg(figure)
    axes = figure.add_axes((0.05, 0.05, 0.9, 0.9))
    axes.set_axis_off()
    axes.set_xlim(0, 1)
    axes.set_ylim(0, 1)
    canvas.draw()
    return canvas, axes


def test_a_stroke_draws_the_pixels_of_the_line2d_it_stands_for():

    from keytween.render.strokes import Stroke

    points = np.array([[0.1, 0.2], [0.5, 0.9], [np.nan, np.nan], [0.6, 0.1], [0.95, 0.4], [0.3, 0.35]])
    styles = [
        {"lw": 3.0},
        {"lw": 1.5, "alpha": 0.4, "dashes": (2, 2)},
        {"ms": 7.0, "alpha": 0.5},
        {"lw": 2.0, "ms": 5.0},
        {"ms": 9.0, "mfc": None, "mew": 1.6},
    ]
    for style in styles:
        canvases = []
        for use_stroke in (False, True):
            canvas, axes = _blank_axes()
            if use_stroke:
                Stroke(axes, canvas.get_renderer(), "#c53030", 5, **style).draw(canvas.get_renderer(), points)
            else:
                line = {"lw": style.get("lw", 0.0), "alpha": style.get("alpha", 1.0)}
                if "dashes" in style:
                    line["ls"] = (0, style["dashes"])
                elif not style.get("lw"):
                    line["ls"] = "none"
                if style.get("ms"):
                    line.update(marker="o", ms=style["ms"], mew=style.get("mew", 0.0))
                    line["mfc"] = "none" if style.get("mfc", "auto") is None else "auto"
                (artist,) = axes.plot(*points.T, color="#c53030", solid_capstyle="round", solid_joinstyle="round",
                                      animated=True, **line)  # fmt: skip
                axes.draw_artist(artist)
            canvases.append(np.asarray(canvas.buffer_rgba()).copy())
        assert (canvases[0] != 255).any() and np.array_equal(canvases[0], canvases[1]), style


def test_segments_drawn_in_one_call_are_the_pixels_of_a_line2d_each():
    # A following camera's grid: one path collection call, the pixels of one Line2D a segment.

    from keytween.render.strokes import Stroke

    rng = np.random.default_rng(3)
    starts, ends = rng.uniform(-0.3, 1.3, (25, 2)), rng.uniform(-0.3, 1.3, (25, 2))  # some leave the axes
    ends[4] = np.nan  # left out
    canvases = []
    for use_stroke in (False, True):
        canvas, axes = _blank_axes()
        if use_stroke:
            Stroke(axes, canvas.get_renderer(), "#d4d4d4", 1, lw=0.8).draw_segments(canvas.get_renderer(), starts, ends)
        else:
            for start, end in zip(starts, ends, strict=True):
                (artist,) = axes.plot([start[0], end[0]], [start[1], end[1]], color="#d4d4d4", lw=0.8,
                                      solid_capstyle="round", solid_joinstyle="round", animated=True)  # fmt: skip
                axes.draw_artist(artist)
        canvases.append(np.asarray(canvas.buffer_rgba()).copy())
    assert (canvases[0] != 255).any() and np.array_equal(canvases[0], canvases[1])


@pytest.mark.slow
def test_the_mp4_decodes_to_the_frames_drawn_and_says_its_colours(tmp_path):
    motion = clip(frames=30)
    path = render_motion(motion, tmp_path / "walk.mp4", size=SIZE)
    meta, frames = read_mp4(path)
    assert len(frames) == 30 and meta["size"] == SIZE
    for k in (0, 15, 29):  # (the keyframe's thin orange frame at the picture's edge loses chroma in any 4:2:0 file)
        error = np.abs(frames[k].astype(int) - render_frame(motion, k, size=SIZE))
        assert error.mean() < 1.5, k  # x264's losses, at its quality setting, and nothing more
    info = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True,
                          text=True).stderr  # fmt: skip
    assert "yuv420p(tv, bt709" in info  # players decode it with the matrix it was drawn in
    with open(path, "rb") as handle:  # +faststart: the index comes before the frames
        head = handle.read(64 * 1024)
    assert 0 <= head.find(b"moov") < head.find(b"mdat")


def test_an_encoder_that_fails_is_an_os_error_naming_it(tmp_path):
    from keytween.render.encode import write_mp4

    frame = np.full((SIZE[1], SIZE[0], 4), 128, np.uint8)
    with pytest.raises(OSError, match="video encoder failed: Error opening output .*No such file or directory"):
        write_mp4(iter([frame] * 3), SIZE, 20.0, tmp_path / "no such folder" / "walk.mp4")
    if Path("/dev/full").exists():  # a full disk: said as one, for the CLI's and the studio's messages
        with pytest.raises(OSError, match="video encoder failed: .*No space left on device") as failure:
            write_mp4(iter([frame] * 3), SIZE, 20.0, Path("/dev/full"))
        assert failure.value.errno == errno.ENOSPC


@pytest.mark.parametrize("camera", ["fixed", "follow"])
def test_a_still_grid_and_path_in_the_background_leave_every_frame_as_drawn_in_full(monkeypatch, camera):
    from keytween.render.panels import Panel
    from keytween.render.video import _build_renderer

    motion = clip(frames=16, keyframe_frames=(4, 12))

    def frames() -> list[np.ndarray]:
        return list(_build_renderer([motion], 20.0, SIZE, ".mp4", None, camera, True, True).frames_iter())

    fast = frames()
    renderer = _build_renderer([motion], 20.0, SIZE, ".mp4", None, camera, True, True)
    renderer.frame(0)
    assert renderer.panels[0].frozen == (camera == "fixed")  # a following camera's grid moves: drawn each frame
    monkeypatch.setattr(Panel, "freeze_static", lambda self: None)  # everything drawn at every frame
    full = frames()
    assert all(np.array_equal(a, b) for a, b in zip(fast, full, strict=True))


def _measuring_renderer():
    """An Agg renderer whose text measurements are counted."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    renderer = FigureCanvasAgg(Figure()).get_renderer()
    measure = renderer.get_text_width_height_descent
    calls = []

    def counted(text, font, ismath):
        calls.append(len(text))
        return measure(text, font, ismath)

    renderer.get_text_width_height_descent = counted
    return renderer, calls


@pytest.mark.parametrize("text", ["walk " * 4000, "x" * 20_000, "a person walks $\\foo$ and $x^$ " * 300, "short"])
def test_caption_wrapping_fits_and_measures_a_bounded_amount_of_text(text):
    # A 4,000-character title took minutes when its last line was cut a character at a time: the text
    # measured must not grow with the caption's length, and every line must fit.
    from matplotlib.font_manager import FontProperties

    from keytween.render.text import wrap_text

    renderer, calls = _measuring_renderer()
    font = FontProperties(size=10)
    wrapped = wrap_text(text, 300.0, font, renderer, max_lines=2)
    lines = wrapped.split("\n")
    assert 1 <= len(lines) <= 2
    for line in lines:
        assert renderer.get_text_width_height_descent(line, font, False)[0] <= 300.0
    if len(text) > 100:
        assert wrapped.endswith("…")
        assert wrapped.replace("\n", " ").rstrip("…").split()[:-1] == text.split()[: len(wrapped.split()) - 1]
    else:
        assert wrapped == text
    assert sum(calls) < 60_000  # characters measured: bounded by the lines' width, not the text's length


def _children() -> set[int]:
    """The process ids of this process's children (every thread's)."""
    import os
    from pathlib import Path

    return {int(pid) for task in Path(f"/proc/{os.getpid()}/task").iterdir()
            for pid in (task / "children").read_text().split()}  # fmt: skip


@pytest.fixture
def no_child_left():
    """A check that no child process started since the test began is left (the forked copy was waited for):
    the children earlier tests left (servers, workers) are not this test's."""
    before = _children()
    return lambda: not (_children() - before)


@pytest.mark.parametrize("failing_frame", [3, 18])  # a frame of this process's half, and of the copy's
def test_a_drawing_that_fails_stops_the_encoder_and_leaves_no_file(tmp_path, monkeypatch, failing_frame, no_child_left):
    from keytween.render import forked
    from keytween.render.panels import FrameRenderer

    drawn = FrameRenderer.draw

    def failing(self, k):
        if k == failing_frame:
            raise MemoryError("drawing failed")
        return drawn(self, k)

    monkeypatch.setattr(FrameRenderer, "draw", failing)
    monkeypatch.setattr(forked, "HALVES", True)  # the copy fails too, and its half is left to this process
    monkeypatch.setattr(forked, "can_fork", lambda: True)  # whatever threads earlier tests left
    with pytest.raises(MemoryError):
        render_motion(clip(frames=24), tmp_path / "walk.mp4", size=SIZE)
    assert not list(tmp_path.iterdir())  # the encoders stopped, the partial file removed
    assert no_child_left()


@pytest.mark.slow
@pytest.mark.parametrize("copy", ["encodes", "fails"])
def test_an_mp4_in_two_halves_is_every_frame_as_drawn(tmp_path, monkeypatch, copy, no_child_left):
    from keytween.render import forked

    motion = clip(frames=43, keyframe_frames=(4, 30), fps=30000 / 1001)  # keys in both halves, an odd count
    if copy == "fails":  # the copy stops before it encodes: this process draws and encodes every frame
        monkeypatch.setattr(forked, "_encode_half", lambda *args: 1 / 0)
    monkeypatch.setattr(forked, "HALVES", True)
    monkeypatch.setattr(forked, "can_fork", lambda: True)  # whatever threads earlier tests left
    path = render_motion(motion, tmp_path / "walk.mp4", size=SIZE, camera="follow")
    assert no_child_left()
    meta, frames = read_mp4(path)
    assert len(frames) == 43 and meta["size"] == SIZE and meta["fps"] == pytest.approx(29.97, abs=0.005)
    for k in (0, 20, 21, 22, 42):  # the first half's last frame and the second's first (an H.264 key frame)
        error = np.abs(frames[k].astype(int) - render_frame(motion, k, size=SIZE, camera="follow"))
        assert error.mean() < 1.5, k
    info = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True,
                          text=True).stderr  # fmt: skip
    assert "yuv420p(tv, bt709" in info
    with open(path, "rb") as handle:
        head = handle.read(64 * 1024)
    assert 0 <= head.find(b"moov") < head.find(b"mdat")


def test_two_halves_only_when_asked_and_a_copy_may_be_forked(monkeypatch):
    from keytween.render import forked

    monkeypatch.setattr(forked, "can_fork", lambda: True)
    assert not forked.use_halves(196)  # off by default: measured slower than one process
    monkeypatch.setattr(forked, "HALVES", True)
    assert forked.use_halves(196)
    monkeypatch.setattr(forked, "can_fork", lambda: False)
    assert not forked.use_halves(196)


def test_halves_without_a_temporary_folder_are_drawn_by_one_process(tmp_path, monkeypatch, no_child_left):
    import tempfile

    from keytween.render import forked

    monkeypatch.setattr(forked, "HALVES", True)
    monkeypatch.setattr(forked, "can_fork", lambda: True)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "no such folder"))
    meta, frames = read_mp4(render_motion(clip(frames=24), tmp_path / "walk.mp4", size=SIZE))
    assert len(frames) == 24 and meta["size"] == SIZE
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.mp4"] and no_child_left()


def test_forking_is_left_out_beside_other_threads():
    import threading

    from keytween.render.forked import IDLE_THREADS, can_fork

    def beside(name):
        stop = threading.Event()
        other = threading.Thread(target=stop.wait, name=name)
        other.start()
        try:
            return can_fork()
        finally:
            stop.set()
            other.join()

    alone = can_fork()
    assert not beside("a worker")
    assert all(beside(name) == alone for name in IDLE_THREADS)  # threads that only sleep and look
