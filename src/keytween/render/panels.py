"""Drawing a preview frame with matplotlib's Agg canvas: one panel per motion (its strokes made once, what
they show projected a block of frames at a time), the heading and captions, and the shared timeline with
the frame counter. What no frame changes is drawn once, into the background every frame starts from."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
from matplotlib.backend_bases import RendererBase
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.patches import Rectangle

from keytween.errors import InputError
from keytween.render.camera import Camera, Projector
from keytween.render.colours import image_to_vuya, rgb_to_vuya
from keytween.render.scene import (
    BONE_INDEX,
    Scene,
    grid_segments,
    on_ground,
    place_cameras,
    polyline_index,
    with_nan_row,
)
from keytween.render.strokes import Paint, Stroke, same_colour
from keytween.render.text import AS_TYPED, COUNTER_CHARACTERS, DPI, GlyphLine, wrap_text
from keytween.skeleton import JOINT_NAMES, KINEMATIC_CHAINS, NUM_JOINTS

MIN_PANEL_SIZE = (96, 96)
LEFT, RIGHT, CENTRE = "#2b6cb0", "#c53030", "#3a3a3a"
GHOST, HIGHLIGHT = "#805ad5", "#f08c00"
CHAIN_COLOURS = tuple(
    LEFT if JOINT_NAMES[c[-1]].startswith("left") else RIGHT if JOINT_NAMES[c[-1]].startswith("right") else CENTRE
    for c in KINEMATIC_CHAINS
)
CHAIN_INDEX = [list(chain) for chain in KINEMATIC_CHAINS]
HEAD = JOINT_NAMES.index("head")
SPINE_CHAIN = next(i for i, chain in enumerate(KINEMATIC_CHAINS) if HEAD in chain)
BLOCK = 256  # video frames whose poses are projected together (memory stays bounded for long motions)


class Panel:
    """One motion's view: its strokes, made once, and what they show at each video frame."""

    def __init__(
        self,
        figure: Figure,
        renderer: RendererBase,
        scene: Scene,
        rect: tuple[float, float, float, float],
        projector: Projector,
        scale: float,
        show_trajectory: bool,
        show_keyframes: bool,
        paint: Paint = same_colour,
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
        lw = 2.4 * scale

        def stroke(zorder: float, colour: str, **style: object) -> Stroke:
            return Stroke(self.axes, renderer, colour, zorder, paint=paint, **style)  # type: ignore[arg-type]

        # Drawn in this order (their zorder), the limbs far to near.
        self.grid = stroke(1, "#d4d4d4", lw=0.8 * scale)
        self.path_all = stroke(2, "#9aa5b1", lw=1.2 * scale, alpha=0.7, dashes=(2, 2))
        self.path_past = stroke(2.1, "#52606d", lw=1.6 * scale, alpha=0.8)
        self.shadow_wide = stroke(3, "black", lw=3.0 * lw, alpha=0.06)
        self.shadow = stroke(3.1, "black", lw=1.5 * lw, alpha=0.10)
        self.ghost_bones = stroke(4, GHOST, lw=0.8 * lw, alpha=0.30)
        self.ghost_drops = stroke(4, GHOST, lw=0.7 * scale, alpha=0.4, dashes=(1, 2))
        self.facing = stroke(4, GHOST, lw=1.2 * scale, alpha=0.6)
        self.ghost_marks = stroke(4.1, GHOST, ms=2.2 * lw, alpha=0.5)
        self.hit_halo = stroke(4.5, HIGHLIGHT, lw=2.6 * lw, alpha=0.45)
        self.hit_targets = stroke(4.6, HIGHLIGHT, ms=2.6 * lw)
        self.chains = [stroke(5, colour, lw=lw, ms=1.9 * lw) for colour in CHAIN_COLOURS]
        self.head = stroke(5.05, CENTRE, ms=4.5 * lw)
        self.hit_rings = stroke(7, HIGHLIGHT, ms=3.8 * lw, mfc=None, mew=1.6 * scale)
        self.label = self.axes.text(
            0.02,
            0.98,
            "",
            transform=self.axes.transAxes,
            ha="left",
            va="top",
            color=paint(to_rgba(HIGHLIGHT)),
            fontsize=10 * scale,
            fontweight="bold",
            zorder=8,
            animated=True,
            **AS_TYPED,
        )
        self._block = -1  # the block of frames whose projections are cached
        self._poses: tuple[np.ndarray, np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0), np.zeros(0))
        self._ghosts: tuple[np.ndarray, ...] | None = None
        self._fixed_path = np.zeros((0, 2))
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
        self._block, self._ghosts = -1, None
        if not follow and self.show_trajectory:
            self._fixed_path = self._path_image(self.scene.targets[0])

    def freeze_static(self) -> None:
        """With a fixed camera, put the ground grid and the whole root path (never changing, under everything
        that does) into the background drawn once: the picture is the same, each frame draws less."""
        if self.grid_radius == 0:  # a following camera's grid and path move every frame
            self.frozen = True

    def draw_static(self, renderer: RendererBase) -> None:
        """Draw what freeze_static put into the background."""
        if self.frozen:
            self._draw_grid(renderer, self.grid_lines, self.scene.targets[0])
            if self.show_trajectory:
                self.path_all.draw(renderer, self._fixed_path)

    def at_keyframe(self, frame: int) -> bool:
        """Whether the video frame shows one of this motion's keyframes (never past the motion's end)."""
        return self.show_keyframes and frame < len(self.scene.joints) and frame in self.scene.keyframe_at

    def _project(self, points: np.ndarray, target: np.ndarray) -> np.ndarray:
        return self.projector.project(points, target, self.distance)[0]

    def _path_image(self, target: np.ndarray) -> np.ndarray:
        return self._project(on_ground(self.scene.joints[:, 0]), target)

    def _draw_grid(self, renderer: RendererBase, lines: tuple[np.ndarray, np.ndarray], target: np.ndarray) -> None:
        ends = self.projector.project_segments(*lines, target, self.distance).reshape(-1, 3, 2)
        self.grid.draw_segments(renderer, ends[:, 0], ends[:, 1])

    def _pose(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pose's image (22, 2), its chains far to near (chains,) and its shadow's polyline at frame k."""
        block = k // BLOCK
        if block != self._block:
            start = block * BLOCK
            joints = self.scene.joints[start : start + BLOCK]
            targets = self.scene.targets[start : start + BLOCK, None, :]
            image, nearness = self.projector.project(joints, targets, self.distance)
            shadow = self._project(on_ground(joints), targets)
            shadow = np.concatenate([shadow, np.full((len(shadow), 1, 2), np.nan)], axis=1)[:, BONE_INDEX]
            order = np.argsort(np.stack([nearness[:, chain].mean(axis=1) for chain in CHAIN_INDEX], axis=1), axis=1)
            self._block, self._poses = block, (image, order, shadow)
        image, order, shadow = self._poses
        return image[k % BLOCK], order[k % BLOCK], shadow[k % BLOCK]

    def _ghost_images(self, target: np.ndarray) -> tuple[np.ndarray, ...]:
        """The full-pose keys' bones, the partial keys' marks, their drops to the floor and the facing arrows."""
        if self._ghosts is not None and self.grid_radius == 0:  # a fixed camera: the same at every frame
            return self._ghosts
        bones = self._project(self.ghost_points, target)[self.ghost_index] if self.ghost_index else np.zeros((0, 2))
        marks = self._project(self.mark_points, target)
        drops = np.zeros((0, 2))
        if len(self.mark_points):
            drops = self.projector.project_segments(
                self.mark_points, on_ground(self.mark_points), target, self.distance
            )
        facing = self._project(self.facing_points, target)
        self._ghosts = (bones, drops, facing, marks)
        return self._ghosts

    def draw(self, renderer: RendererBase, frame: int) -> None:
        """Draw the motion at a video frame (held at its last frame past its end) over the background."""
        scene = self.scene
        k = min(frame, len(scene.joints) - 1)
        target = scene.targets[k]
        if not self.frozen:
            lines = self.grid_lines
            if self.grid_radius > 0:
                r = self.grid_radius
                lines = grid_segments((target[0] - r, target[0] + r), (target[2] - r, target[2] + r))
            self._draw_grid(renderer, lines, target)
        if self.show_trajectory:
            path = self._fixed_path if self.frozen else self._path_image(target)
            if not self.frozen:
                self.path_all.draw(renderer, path)
            self.path_past.draw(renderer, path[: k + 1])
        image, order, shadow = self._pose(k)
        self.shadow_wide.draw(renderer, shadow)
        self.shadow.draw(renderer, shadow)
        hit = self.at_keyframe(frame)
        if self.show_keyframes:
            for stroke, points in zip((self.ghost_bones, self.ghost_drops, self.facing, self.ghost_marks),
                                      self._ghost_images(target), strict=True):  # fmt: skip
                stroke.draw(renderer, points)
        keyframes = scene.keyframes
        if hit:
            key = scene.keyframe_at[frame]
            mask = keyframes.joint_mask[key]
            wanted = self._project(keyframes.positions[key], target)
            if mask.all():  # a full pose: a glow around the target skeleton
                self.hit_halo.draw(renderer, with_nan_row(wanted)[BONE_INDEX])
            else:  # some joints: their targets, and rings on the pose's joints that should meet them
                self.hit_targets.draw(renderer, wanted[mask])
        for c in order:  # far limbs first, so that near ones cover them; the head with the spine
            self.chains[c].draw(renderer, image[CHAIN_INDEX[c]])
            if c == SPINE_CHAIN:
                self.head.draw(renderer, image[HEAD : HEAD + 1])
        if hit:
            if not mask.all():
                self.hit_rings.draw(renderer, image[mask])
            self.label.set_text(f"keyframe {int(keyframes.frames[key])}")
            self.label.draw(renderer)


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
        video_colours: bool = False,
    ) -> None:
        """video_colours: draw in the MP4's Y'CbCr (keytween.render.colours) instead of RGB."""
        width, height = size
        self.video_colours = video_colours
        self.paint: Paint = rgb_to_vuya if video_colours else same_colour
        self.size, self.fps = size, fps
        self.frames = max(len(s.joints) for s in scenes)
        self.figure = Figure(figsize=(width / DPI, height / DPI), dpi=DPI, facecolor="white")
        self.canvas = FigureCanvasAgg(self.figure)
        self.renderer = self.canvas.get_renderer()
        self.background: np.ndarray | None = None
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
            self.panels.append(
                Panel(self.figure, self.renderer, scene, rect, projector, scale, show_trajectory, show_keyframes,
                      self.paint)
            )  # fmt: skip
            self.borders.append(self._border(i, panels, border_lw))
        distance, follow = place_cameras(scenes, [p.projector for p in self.panels], camera.mode, fps, show_keyframes)
        for panel in self.panels:
            panel.place(distance, follow)
        self.longest = max(scenes, key=lambda s: len(s.joints))
        self._make_timeline(scenes, width, height, strip, scale, show_keyframes)

    def _border(self, i: int, panels: int, border_lw: float) -> Rectangle:
        """The keyframe highlight of panel i: a frame around it, inset so that it is wholly inside the picture."""
        width, height = self.size
        inset_x, inset_y = 0.75 * border_lw * DPI / 72 / width, 0.75 * border_lw * DPI / 72 / height
        border = Rectangle(
            (i / panels + inset_x, inset_y),
            1 / panels - 2 * inset_x,
            1 - 2 * inset_y,
            transform=self.figure.transFigure,
            fill=False,
            lw=border_lw,
            ec=self.paint(to_rgba(HIGHLIGHT)),
            zorder=10,
            animated=True,
        )
        self.figure.add_artist(border)
        return border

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
        self.progress = Stroke(bar, self.renderer, "#4a5568", 2, lw=3 * scale, paint=self.paint)
        self.cursor = Stroke(bar, self.renderer, "#2d3748", 5, ms=6 * scale, mew=1.0, paint=self.paint)
        self.counter = GlyphLine(
            self.renderer,
            FontProperties(size=9 * scale, family="monospace"),
            self.paint(to_rgba("#2d3748")),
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
        """Video frame k drawn on the canvas: its pixels (H, W, 4), a view valid until the next draw."""
        if self.background is None:
            self.background = self._draw_background()
        image = np.asarray(self.renderer.buffer_rgba())
        np.copyto(image, self.background)
        for panel in self.panels:
            panel.draw(self.renderer, k)
        self.progress.draw(self.renderer, np.array([[0.0, 0.5], [k, 0.5]]))
        self.cursor.draw(self.renderer, np.array([[k, 0.5]]))
        for panel, border in zip(self.panels, self.borders, strict=True):
            if panel.at_keyframe(k):
                border.draw(self.renderer)
        self.counter.stamp(image, self.counter_text(k))
        return image

    def _draw_background(self) -> np.ndarray:
        """What every frame shares: headings, captions, the timeline's track and, with a fixed camera, the
        ground grid and the whole path (in the frame's colours)."""
        for panel in self.panels:
            panel.freeze_static()
        self.canvas.draw()  # every artist but the animated ones (the keyframe label and border), in RGB
        image = np.asarray(self.renderer.buffer_rgba())
        if self.video_colours:
            np.copyto(image, image_to_vuya(image))
        for panel in self.panels:  # strokes are drawn in the frame's colours
            panel.draw_static(self.renderer)
        return image.copy()

    def frames_iter(self) -> Iterator[np.ndarray]:
        """Every video frame in order, RGB (H, W, 3) (or the frame's colours' first three channels)."""
        for k in range(self.frames):
            yield self.frame(k)

    def canvas_frames(self) -> Iterator[np.ndarray]:
        """Every video frame in order as the canvas's pixels (H, W, 4), each valid until the next is drawn:
        for a writer that consumes a frame before asking for the next, without copying it."""
        for k in range(self.frames):
            yield self.draw(k)
