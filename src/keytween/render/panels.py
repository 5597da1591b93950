"""Drawing a preview frame with matplotlib's Agg canvas: one panel of artists per motion (made once,
their data changed per frame), the heading and captions, and the shared timeline with the frame counter."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np
from matplotlib.artist import Artist
from matplotlib.backend_bases import RendererBase
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from keytween.errors import InputError
from keytween.render.camera import Camera, Projector
from keytween.render.scene import (
    BONE_INDEX,
    Scene,
    grid_segments,
    on_ground,
    place_cameras,
    polyline_index,
    with_nan_row,
)
from keytween.skeleton import JOINT_NAMES, KINEMATIC_CHAINS, NUM_JOINTS

MIN_PANEL_SIZE = (96, 96)
DPI = 100
LEFT, RIGHT, CENTRE = "#2b6cb0", "#c53030", "#3a3a3a"
GHOST, HIGHLIGHT = "#805ad5", "#f08c00"
CHAIN_COLOURS = tuple(
    LEFT if JOINT_NAMES[c[-1]].startswith("left") else RIGHT if JOINT_NAMES[c[-1]].startswith("right") else CENTRE
    for c in KINEMATIC_CHAINS
)
# Text is drawn as typed: a prompt's "$x$" is not mathtext (which fails on "$\\foo$", a crash in the middle of a job).
AS_TYPED = {"parse_math": False}
HEAD = JOINT_NAMES.index("head")
SPINE_CHAIN = next(i for i, chain in enumerate(KINEMATIC_CHAINS) if HEAD in chain)


class Panel:
    """The artists of one motion's view, made once, and their per-frame update."""

    def __init__(
        self,
        figure: Figure,
        scene: Scene,
        rect: tuple[float, float, float, float],
        projector: Projector,
        scale: float,
        show_trajectory: bool,
        show_keyframes: bool,
    ) -> None:
        self.scene, self.projector = scene, projector
        self.show_trajectory, self.show_keyframes = show_trajectory, show_keyframes
        self.distance, self.grid_radius = 1.0, 0.0
        self.frozen = False  # the grid and the whole path are in the background (freeze_static)
        self.grid_lines: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3)), np.zeros((0, 3)))
        self.axes = figure.add_axes(rect)
        self.axes.set_axis_off()
        self.axes.set_xlim(-projector.aspect, projector.aspect)
        self.axes.set_ylim(-1.0, 1.0)
        # Everything that changes per frame is "animated": canvas.draw() leaves it out of the background.
        self.dynamic: list[Artist] = []
        lw = 2.4 * scale

        def line(**style: object) -> Line2D:
            artist = Line2D([], [], solid_capstyle="round", solid_joinstyle="round", animated=True, **style)
            self.axes.add_line(artist)
            self.dynamic.append(artist)
            return artist

        # The ground grid as separate segments: rasterized one by one they cost half of one long path of
        # crossing lines (the same look; crossings differ by a few levels in a few pixels).
        self.grid = LineCollection(
            [], colors="#d4d4d4", linewidths=0.8 * scale, capstyle="round", joinstyle="round", zorder=1, animated=True
        )
        self.axes.add_collection(self.grid, autolim=False)
        self.dynamic.append(self.grid)
        self.path_all = line(color="#9aa5b1", lw=1.2 * scale, alpha=0.7, ls=(0, (2, 2)), zorder=2)
        self.path_past = line(color="#52606d", lw=1.6 * scale, alpha=0.8, zorder=2.1)
        self.shadow_wide = line(color="black", lw=3.0 * lw, alpha=0.06, zorder=3)
        self.shadow = line(color="black", lw=1.5 * lw, alpha=0.10, zorder=3.1)
        self.ghost_bones = line(color=GHOST, lw=0.8 * lw, alpha=0.30, zorder=4)
        self.ghost_drops = line(color=GHOST, lw=0.7 * scale, alpha=0.4, ls=(0, (1, 2)), zorder=4)
        self.ghost_marks = line(color=GHOST, ls="none", marker="o", ms=2.2 * lw, alpha=0.5, mew=0, zorder=4.1)
        self.facing = line(color=GHOST, lw=1.2 * scale, alpha=0.6, zorder=4)
        self.hit_halo = line(color=HIGHLIGHT, lw=2.6 * lw, alpha=0.45, zorder=4.5)
        self.hit_targets = line(color=HIGHLIGHT, ls="none", marker="o", ms=2.6 * lw, mew=0, zorder=4.6)
        self.chains = [line(color=colour, lw=lw, marker="o", ms=1.9 * lw, mew=0, zorder=5) for colour in CHAIN_COLOURS]
        self.head = line(color=CENTRE, ls="none", marker="o", ms=4.5 * lw, mew=0, zorder=5)
        self.hit_rings = line(
            color=HIGHLIGHT, ls="none", marker="o", ms=3.8 * lw, mfc="none", mew=1.6 * scale, zorder=7
        )
        self.label = self.axes.text(
            0.02,
            0.98,
            "",
            transform=self.axes.transAxes,
            ha="left",
            va="top",
            color=HIGHLIGHT,
            fontsize=10 * scale,
            fontweight="bold",
            zorder=8,
            animated=True,
            **AS_TYPED,
        )
        self.dynamic.append(self.label)
        self._prepare_keyframes()

    def _prepare_keyframes(self) -> None:
        keyframes, joints = self.scene.keyframes, self.scene.joints
        full = [i for i in range(len(keyframes)) if keyframes.joint_mask[i].all()]
        partial = [i for i in range(len(keyframes)) if not keyframes.joint_mask[i].all()]
        self.ghost_points = with_nan_row(np.concatenate([keyframes.positions[i] for i in full] or [np.zeros((0, 3))]))
        self.ghost_index = [j for n in range(len(full)) for j in polyline_index(KINEMATIC_CHAINS, NUM_JOINTS * n)]
        self.mark_points = np.concatenate(
            [keyframes.positions[i][keyframes.joint_mask[i]] for i in partial] or [np.zeros((0, 3))]
        )
        arrows: list[np.ndarray] = []
        gap = np.full(3, np.nan)
        for i in np.flatnonzero(keyframes.facing_mask):
            if keyframes.joint_mask[i, 0]:
                base = keyframes.positions[i, 0]
            else:
                base = joints[int(np.argmin(np.abs(self.scene.source_frames - keyframes.frames[i]))), 0]
            forward = np.array([math.sin(keyframes.facing[i]), 0.0, math.cos(keyframes.facing[i])])
            side = np.array([forward[2], 0.0, -forward[0]])
            start = np.array([base[0], 0.0, base[2]])
            tip = start + 0.4 * forward
            arrows += [
                start,
                tip,
                gap,
                tip - 0.12 * forward + 0.07 * side,
                tip,
                tip - 0.12 * forward - 0.07 * side,
                gap,
            ]
        self.facing_points = np.array(arrows) if arrows else np.zeros((0, 3))

    def place(self, distance: float, follow: bool) -> None:
        """Set the camera distance; a following camera's grid moves with it, a fixed one covers everything."""
        self.distance = distance
        self.grid_radius = distance if follow else 0.0
        if not follow:
            points = self.scene.fit_points(self.show_keyframes).reshape(-1, 3)
            margin = 0.75
            self.grid_lines = grid_segments(
                (points[:, 0].min() - margin, points[:, 0].max() + margin),
                (points[:, 2].min() - margin, points[:, 2].max() + margin),
            )

    def freeze_static(self) -> None:
        """Take the artists that never change over the video and lie under every one that does out of the
        per-frame drawing, so that the background (drawn once) holds them: with a fixed camera, the ground
        grid and the whole root path. The picture is the same; each frame draws less."""
        if self.grid_radius > 0:  # a following camera: the grid and the path move every frame
            return
        self.update(0)
        still = [self.grid] + ([self.path_all] if self.show_trajectory else [])
        for artist in still:
            artist.set_animated(False)
            self.dynamic.remove(artist)
        self.frozen = True

    def at_keyframe(self, frame: int) -> bool:
        """Whether the video frame shows one of this motion's keyframes (never past the motion's end)."""
        return self.show_keyframes and frame < len(self.scene.joints) and frame in self.scene.keyframe_at

    def update(self, frame: int) -> None:
        """Set the artists to the motion at a video frame (held at its last frame past its end)."""
        scene = self.scene
        k = min(frame, len(scene.joints) - 1)
        target, distance = scene.targets[k], self.distance

        def project(points: np.ndarray) -> np.ndarray:
            return self.projector.project(points, target, distance)[0]

        if not self.frozen:
            lines = self.grid_lines
            if self.grid_radius > 0:
                r = self.grid_radius
                lines = grid_segments((target[0] - r, target[0] + r), (target[2] - r, target[2] + r))
            ends = self.projector.project_segments(*lines, target, distance).reshape(-1, 3, 2)[:, :2]
            self.grid.set_segments(ends[~np.isnan(ends).any(axis=(1, 2))])
        if self.show_trajectory:
            path = project(on_ground(scene.joints[: k + 1 if self.frozen else None, 0]))
            if not self.frozen:
                self.path_all.set_data(*path.T)
            self.path_past.set_data(*path[: k + 1].T)
        pose = scene.joints[k]
        shadow = with_nan_row(project(on_ground(pose)))[BONE_INDEX].T
        self.shadow.set_data(*shadow)
        self.shadow_wide.set_data(*shadow)
        image, nearness = self.projector.project(pose, target, distance)
        # Far limbs first, so that near ones cover them.
        order = np.argsort([nearness[list(chain)].mean() for chain in KINEMATIC_CHAINS])
        for rank, c in enumerate(order):
            self.chains[c].set_data(*image[list(KINEMATIC_CHAINS[c])].T)
            self.chains[c].set_zorder(5 + 0.1 * rank)
            if c == SPINE_CHAIN:
                self.head.set_zorder(5.05 + 0.1 * rank)
        self.head.set_data(image[HEAD, :1], image[HEAD, 1:])
        if self.show_keyframes:
            self._update_keyframes(frame, image, project)

    def _update_keyframes(self, frame: int, image: np.ndarray, project: Callable[[np.ndarray], np.ndarray]) -> None:
        keyframes = self.scene.keyframes
        if self.ghost_index:
            self.ghost_bones.set_data(*project(self.ghost_points)[self.ghost_index].T)
        if len(self.mark_points):
            self.ghost_marks.set_data(*project(self.mark_points).T)
            k = min(frame, len(self.scene.joints) - 1)
            drops = self.projector.project_segments(
                self.mark_points, on_ground(self.mark_points), self.scene.targets[k], self.distance
            )
            self.ghost_drops.set_data(*drops.T)
        if len(self.facing_points):
            self.facing.set_data(*project(self.facing_points).T)
        for artist in (self.hit_halo, self.hit_targets, self.hit_rings):
            artist.set_data([], [])
        self.label.set_text("")
        if not self.at_keyframe(frame):
            return
        hit = self.scene.keyframe_at[frame]
        mask = keyframes.joint_mask[hit]
        wanted = project(keyframes.positions[hit])
        if mask.all():  # a full pose: a glow around the target skeleton
            self.hit_halo.set_data(*with_nan_row(wanted)[BONE_INDEX].T)
        else:  # some joints: their targets, and rings on the pose's joints that should meet them
            self.hit_targets.set_data(*wanted[mask].T)
            self.hit_rings.set_data(*image[mask].T)
        self.label.set_text(f"keyframe {int(keyframes.frames[hit])}")

    def draw(self, renderer: RendererBase) -> None:
        """Draw the changing artists over the restored background, far to near (those with nothing to show
        this frame, e.g. the keyframe highlights between keyframes, skipped: they would draw no pixel)."""
        for artist in sorted(self.dynamic, key=lambda a: a.get_zorder()):
            if isinstance(artist, Line2D) and not len(artist.get_xdata(orig=True)):
                continue
            if isinstance(artist, LineCollection) and not len(artist.get_segments()):
                continue
            artist.draw(renderer)


def wrap_text(text: str, width_px: float, font: FontProperties, renderer: RendererBase, max_lines: int) -> str:
    """Text wrapped at word breaks to a width in pixels as the renderer measures it, cut with an ellipsis.
    Linear in the text's length: wrapping stops at the last line, which is cut by bisection on its length
    (a character at a time made a 4,000-character title take minutes)."""

    def width(line: str) -> float:
        return renderer.get_text_width_height_descent(line, font, ismath=False)[0]

    def cut(line: str) -> str:
        """The longest start of line that fits with an ellipsis after it."""
        line = line[: int(width_px) + 1]  # no character is narrower than a pixel
        fits, over = 1, len(line) + 1
        while over - fits > 1:
            middle = (fits + over) // 2
            fits, over = (middle, over) if width(line[:middle] + "…") <= width_px else (fits, middle)
        return line[:fits].rstrip() + "…"

    lines: list[str] = []
    words = text[: (max_lines + 1) * (int(width_px) + 1)].split()  # what max_lines lines could show, and more
    for index, word in enumerate(words):
        if lines and len(lines[-1]) + len(word) < width_px and width(f"{lines[-1]} {word}") <= width_px:
            lines[-1] = f"{lines[-1]} {word}"
        elif len(lines) == max_lines:  # more than max_lines: the rest is cut into the last line
            rest = " ".join(words[index : index + int(width_px) + 1])
            return "\n".join([*lines[:-1], cut(f"{lines[-1]} {rest}")])
        else:
            lines.append(word if len(word) <= width_px and width(word) <= width_px else cut(word))
    return "\n".join(lines)


# What the frame counter may show (GlyphLine): digits, the decimal point, and the words of counter_text.
COUNTER_CHARACTERS = " 0123456789.-/abcdefghijklmnopqrstuvwxyz"


class GlyphLine:
    """A line of monospace text stamped into frames from glyphs rendered once: each character's coverage
    (antialiased, as matplotlib draws it) is cut from one rendering of the whole character set, and a line
    is those cells side by side, one cell width apart, blended in its colour. A text that changes every
    frame (the counter) costs a few array copies instead of matplotlib's layout and rasterization."""

    def __init__(
        self, renderer: RendererBase, font: FontProperties, colour: str, top_left: tuple[int, int], characters: str
    ) -> None:
        from matplotlib.colors import to_rgb
        from matplotlib.transforms import IdentityTransform

        self.top_left, self.characters = top_left, characters
        self.colour = np.array(to_rgb(colour), dtype=np.float32) * 255
        advance = renderer.get_text_width_height_descent("0" * 10, font, ismath=False)[0] / 10
        _, line_height, descent = renderer.get_text_width_height_descent("lp", font, ismath=False)
        self.cell = max(1, math.ceil(advance))
        pad = self.cell  # room for glyphs that reach a little outside their cell
        rows = math.ceil(line_height) + 2
        width = pad * 2 + self.cell * len(characters)
        sheet = Figure(figsize=(width / DPI, rows / DPI), dpi=DPI, facecolor="white")
        canvas = FigureCanvasAgg(sheet)
        baseline = math.ceil(descent) + 1  # pixels above the sheet's bottom
        for i, character in enumerate(characters):
            sheet.text(
                pad + i * self.cell,
                baseline,
                character,
                transform=IdentityTransform(),
                fontproperties=font,
                color="black",
                va="baseline",
                ha="left",
                **AS_TYPED,
            )
        canvas.draw()
        coverage = 1.0 - np.asarray(canvas.buffer_rgba())[..., 0].astype(np.float32) / 255.0
        self.rows = rows
        self.glyphs = {
            character: coverage[:, pad + i * self.cell : pad + (i + 1) * self.cell]
            for i, character in enumerate(characters)
        }

    def stamp(self, image: np.ndarray, text: str) -> None:
        """Blend text into image (H, W, 3 or 4) uint8 at the line's place (characters it lacks are left blank)."""
        blank = np.zeros((self.rows, self.cell), dtype=np.float32)
        coverage = np.concatenate([self.glyphs.get(character, blank) for character in text], axis=1)
        left, top = self.top_left
        height, width = image.shape[:2]
        coverage = coverage[: max(0, height - top), : max(0, width - left)]
        region = image[top : top + coverage.shape[0], left : left + coverage.shape[1], :3]
        alpha = coverage[..., None]
        region[...] = (region * (1.0 - alpha) + self.colour * alpha + 0.5).astype(np.uint8)


class FrameRenderer:
    """The whole video frame: heading, panels side by side, and the shared timeline with the frame counter."""

    def __init__(
        self,
        scenes: list[Scene],
        fps: float,
        size: tuple[int, int],
        heading: str | None,
        camera: Camera,
        show_trajectory: bool,
        show_keyframes: bool,
    ) -> None:
        width, height = size
        self.size, self.fps = size, fps
        self.frames = max(len(s.joints) for s in scenes)
        self.figure = Figure(figsize=(width / DPI, height / DPI), dpi=DPI, facecolor="white")
        self.canvas = FigureCanvasAgg(self.figure)
        self.renderer = self.canvas.get_renderer()
        self.background: object | None = None
        panels = len(scenes)
        scale = max(0.45, min(height / 480, width / panels / (640 if panels == 1 else 400)))
        border_lw = 3.0 * scale  # points; the keyframe highlight framing each panel
        top = 1.5 * border_lw * DPI / 72 + 3 * scale  # below the highlight frame
        if heading:
            font = FontProperties(size=12 * scale, weight="bold")
            wrapped = wrap_text(heading, width - 20 * scale, font, self.renderer, max_lines=2)
            text = self.figure.text(
                0.5, 1 - top / height, wrapped, ha="center", va="top", fontproperties=font, color="#1a202c", **AS_TYPED
            )
            top += text.get_window_extent(self.renderer).height + 4 * scale
        strip = 40 * scale
        panel_width = width / panels
        caption_font = FontProperties(size=10 * scale)
        self.panels: list[Panel] = []
        self.borders: list[Rectangle] = []
        # Captions first: every panel starts below the tallest, so that side-by-side figures share one scale.
        panel_top = top
        for i, scene in enumerate(scenes):
            if scene.caption:
                wrapped = wrap_text(scene.caption, panel_width - 14 * scale, caption_font, self.renderer, max_lines=3)
                text = self.figure.text(
                    (i + 0.5) / panels,
                    1 - top / height,
                    wrapped,
                    ha="center",
                    va="top",
                    fontproperties=caption_font,
                    color="#2d3748",
                    **AS_TYPED,
                )
                panel_top = max(panel_top, top + text.get_window_extent(self.renderer).height + 2 * scale)
        axes_height = height - panel_top - strip
        if axes_height < MIN_PANEL_SIZE[1] / 2:
            raise InputError(f"a {width}x{height} frame leaves no room for the figure under the caption")
        for i, scene in enumerate(scenes):
            rect = (i / panels, strip / height, 1 / panels, axes_height / height)
            projector = Projector(camera, panel_width / axes_height)
            self.panels.append(Panel(self.figure, scene, rect, projector, scale, show_trajectory, show_keyframes))
            # The keyframe highlight: a frame around the panel, inset so that it is wholly inside the picture.
            inset_x, inset_y = 0.75 * border_lw * DPI / 72 / width, 0.75 * border_lw * DPI / 72 / height
            border = Rectangle(
                (i / panels + inset_x, inset_y),
                1 / panels - 2 * inset_x,
                1 - 2 * inset_y,
                transform=self.figure.transFigure,
                fill=False,
                lw=border_lw,
                ec=HIGHLIGHT,
                zorder=10,
                animated=True,
            )
            self.figure.add_artist(border)
            self.borders.append(border)
        distance, follow = place_cameras(scenes, [p.projector for p in self.panels], camera.mode, fps, show_keyframes)
        for panel in self.panels:
            panel.place(distance, follow)
        self.longest = max(scenes, key=lambda s: len(s.joints))
        self._make_timeline(scenes, width, height, strip, scale, show_keyframes)

    def _make_timeline(
        self, scenes: list[Scene], width: int, height: int, strip: float, scale: float, show_keyframes: bool
    ) -> None:
        margin = 12 * scale / width
        bar = self.figure.add_axes((margin, 6 * scale / height, 1 - 2 * margin, 12 * scale / height))
        bar.set_axis_off()
        last = max(self.frames - 1, 1)
        bar.set_xlim(-0.01 * last, 1.01 * last)
        bar.set_ylim(0, 1)
        bar.plot([0, last], [0.5, 0.5], color="#cbd5e0", lw=3 * scale, solid_capstyle="round")
        if show_keyframes:
            ticks = sorted({k for scene in scenes for k in scene.keyframe_at})
            bar.plot(ticks, [0.5] * len(ticks), ls="none", marker="|", ms=11 * scale, mew=1.8 * scale, color=GHOST)
        (self.progress,) = bar.plot([], [], color="#4a5568", lw=3 * scale, solid_capstyle="round", animated=True)
        (self.cursor,) = bar.plot([], [], ls="none", marker="o", ms=6 * scale, color="#2d3748", zorder=5, animated=True)
        self.counter = GlyphLine(
            self.renderer,
            FontProperties(size=9 * scale, family="monospace"),
            "#2d3748",
            (round(margin * width), round(height - strip + 4 * scale)),
            COUNTER_CHARACTERS,
        )

    def counter_text(self, k: int) -> str:
        """The counter line of video frame k: the motion's frame shown, the time, the length and the rate."""
        source = self.longest.source_frames[min(k, len(self.longest.source_frames) - 1)]
        shown = f"{int(source)}" if source == int(source) else f"{source:.1f}"
        return f"frame {shown}   {k / self.fps:5.2f} / {self.frames / self.fps:.2f} s   {self.fps:g} fps"

    def frame(self, k: int) -> np.ndarray:
        """The RGB image (H, W, 3) of video frame k."""
        return self.draw(k)[..., :3].copy()

    def draw(self, k: int) -> np.ndarray:
        """Video frame k drawn on the canvas: its RGBA pixels (H, W, 4), a view valid until the next draw."""
        if self.background is None:
            for panel in self.panels:
                panel.freeze_static()
            self.canvas.draw()  # the static parts, once: headings, captions, the timeline's track, fixed grids
            self.background = self.canvas.copy_from_bbox(self.figure.bbox)
        self.canvas.restore_region(self.background)
        for panel in self.panels:
            panel.update(k)
            panel.draw(self.renderer)
        self.progress.set_data([0, k], [0.5, 0.5])
        self.cursor.set_data([k], [0.5])
        for artist in (self.progress, self.cursor):
            artist.draw(self.renderer)
        for panel, border in zip(self.panels, self.borders, strict=True):
            if panel.at_keyframe(k):
                border.draw(self.renderer)
        image = np.asarray(self.renderer.buffer_rgba())
        self.counter.stamp(image, self.counter_text(k))
        return image

    def frames_iter(self) -> Iterator[np.ndarray]:
        """Every video frame in order, RGB (H, W, 3)."""
        for k in range(self.frames):
            yield self.frame(k)

    def canvas_frames(self) -> Iterator[np.ndarray]:
        """Every video frame in order as the canvas's RGBA pixels (H, W, 4), each valid until the next is drawn:
        for a writer that consumes a frame before asking for the next, without copying it."""
        for k in range(self.frames):
            yield self.draw(k)
