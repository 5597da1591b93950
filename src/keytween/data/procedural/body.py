"""The body the procedural actions animate: keytween's rest skeleton's joint groups and bone lengths, the
frame rate, and the constants every action shares."""

from __future__ import annotations

import numpy as np

from keytween.skeleton import REST_OFFSETS_LIST

FPS = 20.0
# Toes stay put this long at both ends of every action, so transitions never slide a foot.
EDGE_SECONDS = 0.5
GRAVITY = 9.81

OFFSETS = np.asarray(REST_OFFSETS_LIST, dtype=np.float64)
HIPS, KNEES, ANKLES, TOES = (1, 2), (4, 5), (7, 8), (10, 11)
SPINE, NECK, HEAD = (3, 6, 9), 12, 15
COLLARS, SHOULDERS, ELBOWS, WRISTS = (13, 14), (16, 17), (18, 19), (20, 21)
UPPER_BODY = (3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21)
RIGHT_UPPER = (14, 17, 19, 21)
THIGH = float(np.linalg.norm(OFFSETS[4]))
SHIN = float(np.linalg.norm(OFFSETS[7]))
# A leg counts as reachable up to this fraction of its full length (a straight knee is singular).
REACH = 0.995
# A toe target below the skating threshold (5 cm) must be reached exactly: the rig lowers the pelvis for it.
PLANTED_HEIGHT = 0.05
TOE_OFFSET = OFFSETS[10]  # ankle -> toe, in the ankle's frame (both sides alike)
HIP_OFFSETS = OFFSETS[list(HIPS)]
# In the rest pose the toes lie this far ahead of the pelvis.
TOE_AHEAD = float(OFFSETS[7, 2] + OFFSETS[10, 2])
SIDE = np.array([1.0, -1.0])  # left is +X in the rest pose
LEFT, RIGHT = 0, 1
SIDE_NAMES = ("left", "right")
