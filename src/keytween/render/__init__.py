"""Motion previews: stick-figure videos (.mp4, .gif) with keyframe ghosts.

Drawing uses matplotlib's Agg canvas (no display needed) on plain 2D axes: the joints go through a
small perspective camera of our own (`camera`), what each panel shows is prepared at the video rate
(`scene`), what no frame changes is drawn once and the lines that do are drawn straight onto the renderer
(`panels`, `strokes`, `text`), an MP4's frames in its own colours (`colours`), in two halves at once by
this process and a forked copy (`forked`), piped to x264 as they are drawn (`encode`); `video` checks the
request and writes the file. The refinement figure (.png) is `keytween.evaluation.refinement_plot`.
"""

from keytween.render.camera import CAMERA_MODES, Camera, CameraMode
from keytween.render.scene import video_frame_count
from keytween.render.video import DEFAULT_SIZE, GIF_MAX_FPS, VIDEO_SUFFIXES, gif_delays_cs, render_frame, render_motion

__all__ = [
    "CAMERA_MODES",
    "DEFAULT_SIZE",
    "GIF_MAX_FPS",
    "VIDEO_SUFFIXES",
    "Camera",
    "CameraMode",
    "gif_delays_cs",
    "render_frame",
    "render_motion",
    "video_frame_count",
]
