"""Text in previews: captions wrapped to a width as the renderer measures them, and a line of monospace text
(the frame counter) stamped into frames from glyphs rendered once."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.backend_bases import RendererBase
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties

DPI = 100
# Text is drawn as typed: a prompt's "$x$" is not mathtext (which fails on "$\\foo$", a crash in the middle of a job).
AS_TYPED = {"parse_math": False}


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
        self,
        renderer: RendererBase,
        font: FontProperties,
        colour: tuple[float, ...],
        top_left: tuple[int, int],
        characters: str,
    ) -> None:
        """colour: RGB(A) in 0..1, as it is to be written into the frames."""
        from matplotlib.transforms import IdentityTransform

        self.top_left, self.characters = top_left, characters
        self.colour = np.array(colour[:3], dtype=np.float32) * 255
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
