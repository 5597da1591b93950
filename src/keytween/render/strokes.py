"""Lines and markers drawn straight onto matplotlib's Agg renderer, in an axes' data coordinates.

A preview redraws a dozen lines every frame. As Line2D artists, most of that time was matplotlib's
bookkeeping around the drawing (re-caching the path, building a graphics context, checking styles),
not the drawing. A `Stroke` makes its graphics contexts once and hands each frame's points to the same
Agg calls Line2D makes, with the same styles, so the pixels are Line2D's (tests/test_render.py).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backend_bases import GraphicsContextBase, RendererBase
from matplotlib.colors import to_rgba
from matplotlib.markers import MarkerStyle
from matplotlib.path import Path
from matplotlib.transforms import IdentityTransform

Colour = tuple[float, float, float, float]
# How a stroke's colour becomes the one drawn (RGBA in 0..1): the identity, or a colour space of the writer's.
Paint = Callable[[Colour], Colour]
UNIT_SEGMENT = Path(np.array([[0.0, 0.0], [1.0, 0.0]]))
IDENTITY = IdentityTransform()
NO_COLOUR = np.zeros((0, 4))


def same_colour(colour: Colour) -> Colour:
    return colour


class Stroke:
    """One line style (width in points, dashes scaled by the width as matplotlib does) and/or round markers
    (size and edge width in points; an empty face draws rings), drawn at given points of `axes` each frame;
    NaN points break the line and are left out of the markers."""

    def __init__(
        self,
        axes: Axes,
        renderer: RendererBase,
        color: str,
        zorder: float,
        lw: float = 0.0,
        alpha: float = 1.0,
        dashes: tuple[float, float] | None = None,
        ms: float = 0.0,
        mfc: str | None = "auto",
        mew: float = 0.0,
        capstyle: str = "round",
        paint: Paint = same_colour,
    ) -> None:
        self.zorder = zorder
        self.affine = axes.transData.get_affine().frozen()  # the axes' limits are fixed before strokes are made
        rgba = paint(to_rgba(color, alpha))
        self.line: GraphicsContextBase | None = None
        if lw > 0:
            # Dashed lines have butt caps, as matplotlib's default dash style.
            self.line = self._context(renderer, axes, rgba, lw, "butt" if dashes else capstyle, "round", None)
            if dashes is not None:
                self.line.set_dashes(0, [d * lw for d in dashes])
            self.edge = np.array([self.line.get_rgb()])
            self.widths = np.array([self.line.get_linewidth()])
        self.marker: GraphicsContextBase | None = None
        self.face: Colour | None = None
        if ms > 0:
            self.marker = self._context(renderer, axes, rgba, mew, "butt", "round", False)
            self.face = None if mfc is None else rgba
            style = MarkerStyle("o")
            self.marker_path = style.get_path()
            self.marker_transform = style.get_transform().scale(renderer.points_to_pixels(ms))

    @staticmethod
    def _context(
        renderer: RendererBase, axes: Axes, rgba: Colour, width: float, cap: str, join: str, snap: bool | None
    ) -> GraphicsContextBase:
        context = renderer.new_gc()
        context.set_clip_rectangle(axes.bbox.frozen())
        context.set_antialiased(True)
        context.set_linewidth(width)
        context.set_capstyle(cap)
        context.set_joinstyle(join)
        context.set_snap(snap)
        context.set_foreground(rgba, isRGBA=True)
        return context

    def draw(self, renderer: RendererBase, points: np.ndarray) -> None:
        """Draw the stroke through points (n, 2) in data coordinates (nothing when there are none)."""
        if not len(points):
            return
        path = Path(points)
        if self.line is not None:
            renderer.draw_path(self.line, path, self.affine)
        if self.marker is not None:
            renderer.draw_markers(self.marker, self.marker_path, self.marker_transform, path, self.affine, self.face)

    def draw_segments(self, renderer: RendererBase, starts: np.ndarray, ends: np.ndarray) -> None:
        """Draw separate segments starts[i]-ends[i] (L, 2), each on its own (segments with a NaN end left out).

        All in one call: one unit segment placed by a transform per segment (Agg's path collection strokes
        each as draw_path would, so the pixels are those of a draw_path per segment, without its
        per-call conversions: half the time of a following camera's grid). Rasterized one by one, long
        crossing lines cost half of one path of them all."""
        keep = ~(np.isnan(starts).any(axis=1) | np.isnan(ends).any(axis=1))
        count = int(keep.sum())
        if not count:
            return
        assert self.line is not None
        start, end = starts[keep], ends[keep]
        place = np.zeros((count, 3, 3))
        place[:, :2, 0] = end - start  # (1, 0) goes to the segment's end, (0, 0) to its start
        place[:, :2, 2] = start
        place[:, 2, 2] = 1.0
        renderer.draw_path_collection(
            self.line, self.affine, [UNIT_SEGMENT], place, np.zeros((count, 2)), IDENTITY, NO_COLOUR,
            self.edge, self.widths, [self.line.get_dashes()], [True], None, None,
        )  # fmt: skip
