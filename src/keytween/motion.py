"""The Motion type (world joints + fps + text + keyframes) and world-space Keyframes, saved as .npz.

Keyframes is what a user states, and the one keyframe type that crosses the layers: the keyframe file
reads into it (keytween.keyframe_file), the pipeline takes it, the skeleton solve meets it, an .npz
stores it. keytween.keyframes draws keyframe patterns from clips (training, the benchmark);
keytween.refinement.Constraints is the sampler's view of it. A Motion holds world joints only: its
HumanML3D features are keytween.features' (joints_to_features, features_to_joints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from keytween.errors import InputError
from keytween.files import atomic_write
from keytween.geometry import check_joints, facing_headings
from keytween.limits import MAX_COORDINATE, MAX_FPS, MIN_FPS, check_frames, check_text
from keytween.skeleton import JOINT_NAMES, NUM_JOINTS, Skeleton

# 2: skeletal motions also store local_rotations, root_positions and offsets.
NPZ_FORMAT_VERSION = 2
# The arrays Motion.load reads from a .npz; any other member is left unread.
NPZ_MEMBERS = ("format_version", "joints", "fps", "joint_names", "text", "local_rotations", "root_positions",
               "offsets", "foot_contacts", "keyframe_frames", "keyframe_positions", "keyframe_mask",
               "keyframe_facing", "keyframe_facing_mask")  # fmt: skip
# How far (m) stored joints may lie from the FK of stored rotations (float32 storage rounds by ~1e-7 m).
POSE_TOLERANCE = 1e-4


@dataclass(frozen=True)
class Keyframes:
    """World-space constraints on a motion.

    For each constrained frame (sorted, unique): the positions (metres) of any subset of the 22 joints,
    chosen by an explicit mask, and optionally a facing (heading in radians: 0 faces +Z, pi/2 faces +X).
    Entries whose mask is False carry no meaning (stored as 0); a joint at the origin is a real target.
    Shapes: frames (F,), positions (F, 22, 3), joint_mask (F, 22), facing (F,), facing_mask (F,).
    """

    frames: np.ndarray
    positions: np.ndarray
    joint_mask: np.ndarray
    facing: np.ndarray = field(default=None)  # type: ignore[assignment]
    facing_mask: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        frames = np.asarray(self.frames).reshape(-1)
        if frames.size and not np.issubdtype(frames.dtype, np.integer):
            if not np.all(np.isfinite(frames)) or not np.all(frames == np.round(frames)):
                raise InputError("keyframe frames must be whole numbers")
        frames = frames.astype(np.int64)
        count = len(frames)
        positions = np.asarray(self.positions, dtype=np.float64).reshape(count, NUM_JOINTS, 3)
        joint_mask = np.asarray(self.joint_mask, dtype=bool).reshape(count, NUM_JOINTS)
        facing = np.zeros(count) if self.facing is None else np.asarray(self.facing, dtype=np.float64).reshape(count)
        facing_mask = (
            np.zeros(count, dtype=bool)
            if self.facing_mask is None
            else np.asarray(self.facing_mask, bool).reshape(count)
        )
        if (frames < 0).any():
            raise InputError(f"keyframe frame {int(frames.min())} is negative")
        if len(np.unique(frames)) != count:
            duplicated = sorted({int(f) for f in frames if (frames == f).sum() > 1})
            raise InputError(f"keyframe frames {duplicated} appear more than once; merge them into one keyframe")
        if not np.isfinite(positions[joint_mask]).all():
            raise InputError("keyframe positions contain NaN or infinite values")
        if not np.isfinite(facing[facing_mask]).all():
            raise InputError("keyframe facing angles contain NaN or infinite values")
        order = np.argsort(frames, kind="stable")
        positions = np.where(joint_mask[..., None], positions, 0.0)[order]
        facing = np.where(facing_mask, facing, 0.0)[order]
        object.__setattr__(self, "frames", frames[order])
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "joint_mask", joint_mask[order])
        object.__setattr__(self, "facing", facing)
        object.__setattr__(self, "facing_mask", facing_mask[order])

    @classmethod
    def empty(cls) -> Keyframes:
        """No constraints."""
        return cls(np.zeros(0, np.int64), np.zeros((0, NUM_JOINTS, 3)), np.zeros((0, NUM_JOINTS), bool))

    @classmethod
    def from_joints(
        cls,
        joints: np.ndarray,
        frames: list[int] | np.ndarray,
        joint_ids: list[int] | None = None,
        with_facing: bool = False,
    ) -> Keyframes:
        """Keyframes that pin the given joints (all by default) at the given frames of a clip (T, 22, 3)."""
        check_joints(joints)
        frames = np.asarray(frames, dtype=np.int64).reshape(-1)
        bad = [int(f) for f in frames if not 0 <= f < len(joints)]
        if bad:
            raise InputError(f"keyframe frames {bad} are outside the motion's {len(joints)} frames [0, {len(joints)})")
        mask = np.zeros((len(frames), NUM_JOINTS), dtype=bool)
        mask[:, list(range(NUM_JOINTS)) if joint_ids is None else list(joint_ids)] = True
        facing = None
        if with_facing:
            facing = facing_headings(np.asarray(joints, np.float64), smooth=False)[frames]
        return cls(
            frames,
            np.asarray(joints, np.float64)[frames],
            mask,
            facing,
            None if facing is None else np.ones(len(frames), bool),
        )

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def num_constraints(self) -> int:
        """Number of constrained (frame, joint) entries."""
        return int(self.joint_mask.sum())

    def check_length(self, length: int) -> None:
        """Raise InputError if a keyframe lies outside [0, length)."""
        bad = [int(f) for f in self.frames if f >= length]
        if bad:
            raise InputError(f"keyframe frames {bad} are outside the motion's {length} frames [0, {length})")

    def dense(self, length: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per-frame arrays: positions (length, 22, 3), joint mask (length, 22), facing (length,), facing mask."""
        self.check_length(length)
        positions = np.zeros((length, NUM_JOINTS, 3))
        mask = np.zeros((length, NUM_JOINTS), dtype=bool)
        facing = np.zeros(length)
        facing_mask = np.zeros(length, dtype=bool)
        positions[self.frames], mask[self.frames] = self.positions, self.joint_mask
        facing[self.frames], facing_mask[self.frames] = self.facing, self.facing_mask
        return positions, mask, facing, facing_mask

    def describe(self) -> str:
        """One line per keyframe: frame, pinned joints, facing."""
        lines = []
        for i, frame in enumerate(self.frames):
            names = [JOINT_NAMES[j] for j in np.flatnonzero(self.joint_mask[i])]
            joints = "all joints" if len(names) == NUM_JOINTS else ", ".join(names) or "no joints"
            facing = f", facing {math.degrees(self.facing[i]):.1f} deg" if self.facing_mask[i] else ""
            lines.append(f"frame {int(frame)}: {joints}{facing}")
        return "\n".join(lines)


def _extent(joints: np.ndarray) -> float:
    """The largest size of a coordinate of joints: the larger of the largest and minus the smallest (no copy)."""
    return float(max(np.max(joints, initial=0.0), -np.min(joints, initial=0.0)))


def _check_extent(extent: float) -> None:
    if extent > MAX_COORDINATE:
        raise InputError(f"joints lie up to {extent:.3g} m from the origin; the limit is {MAX_COORDINATE:,.0f} m")


@dataclass
class Motion:
    """A motion: world joints (frames, 22, 3) in metres, Y up, at a stated frame rate.

    A skeletal motion (what generate, edit and cleanup return) also has a Skeleton and the local joint
    rotations (frames, 22, 3, 3) that pose it: its joints are exactly the forward kinematics of the
    rotations, with the root at joints[:, 0], so its bones never change length and its BVH file (written
    from the same rotations and offsets) shows the same joints. Build one with Motion.from_pose."""

    joints: np.ndarray
    fps: float
    text: str | None = None
    keyframes: Keyframes | None = None
    skeleton: Skeleton | None = None
    rotations: np.ndarray | None = None
    contacts: np.ndarray | None = None  # (frames, 4) bool: left ankle, left toe, right ankle, right toe planted

    def __post_init__(self) -> None:
        check_joints(self.joints, min_frames=1)
        # The largest size as the larger of the largest and minus the smallest value (no copy of the joints).
        _check_extent(_extent(self.joints))  # checked before float32, where 1e39 would become inf
        self.joints = np.asarray(self.joints, dtype=np.float32)
        if not (
            isinstance(self.fps, int | float | np.number) and math.isfinite(self.fps) and MIN_FPS <= self.fps <= MAX_FPS
        ):
            raise InputError(f"fps must be a number from {MIN_FPS:g} to {MAX_FPS:g}, got {self.fps!r}")
        self.fps = float(self.fps)
        if self.keyframes is not None:
            self.keyframes.check_length(self.num_frames)
        if (self.rotations is None) != (self.skeleton is None):
            raise InputError("a skeletal motion needs both its skeleton and its rotations")
        if self.rotations is not None:
            rotations = np.asarray(self.rotations, dtype=np.float64)
            if rotations.shape != (self.num_frames, NUM_JOINTS, 3, 3) or not np.isfinite(rotations).all():
                raise InputError(
                    f"rotations must be a finite ({self.num_frames}, 22, 3, 3) array, got shape {rotations.shape}"
                )
            self.rotations = rotations
        if self.contacts is not None:
            contacts = np.asarray(self.contacts)
            if contacts.shape != (self.num_frames, 4):
                raise InputError(f"foot contacts must have shape ({self.num_frames}, 4), got {contacts.shape}")
            self.contacts = contacts.astype(bool)

    @classmethod
    def from_pose(
        cls,
        rotations: np.ndarray,
        root: np.ndarray,
        skeleton: Skeleton,
        fps: float,
        text: str | None = None,
        keyframes: Keyframes | None = None,
        contacts: np.ndarray | None = None,
    ) -> Motion:
        """A skeletal motion from local rotations (frames, 22, 3, 3) and root positions (frames, 3) on a skeleton
        (and, optionally, its foot contacts (frames, 4))."""
        import torch

        from keytween.skeleton import KINEMATICS_CHUNK, forward_kinematics

        rotations = np.asarray(rotations, dtype=np.float64)
        root = np.asarray(root)
        if rotations.ndim != 4 or root.ndim != 2 or len(root) != len(rotations):
            joints = forward_kinematics(
                torch.from_numpy(rotations), torch.as_tensor(root, dtype=torch.float64), skeleton.tensor()
            ).numpy()
            return cls(joints, fps, text, keyframes, skeleton, rotations, contacts)
        # A piece at a time into the float32 joints a Motion keeps (the same numbers as converting them at once).
        # Checked as __post_init__ checks them (non-finite first, then their extent) before float32 loses them.
        joints = np.empty((len(rotations), *rotations.shape[1:-2], 3), dtype=np.float32)
        offsets, finite, extent = skeleton.tensor(), True, 0.0
        for start in range(0, len(rotations), KINEMATICS_CHUNK):
            piece = slice(start, start + KINEMATICS_CHUNK)
            posed = forward_kinematics(
                torch.from_numpy(rotations[piece]), torch.as_tensor(root[piece], dtype=torch.float64), offsets
            ).numpy()
            finite = finite and bool(np.isfinite(posed).all())
            extent = max(extent, _extent(posed)) if finite else extent
            with np.errstate(over="ignore"):
                joints[piece] = posed
        if finite:
            _check_extent(extent)
        return cls(joints, fps, text, keyframes, skeleton, rotations, contacts)

    @property
    def is_skeletal(self) -> bool:
        """True when the motion is posed on a skeleton (rotations and offsets)."""
        return self.rotations is not None

    def skeletal(self) -> Motion:
        """This motion if it is skeletal; else the one on Skeleton.from_joints(its joints) that follows its
        bone directions (skeleton.inverse_kinematics): equal to it wherever its bones keep their lengths."""
        if self.is_skeletal:
            return self
        import torch

        from keytween.skeleton import inverse_kinematics

        skeleton = Skeleton.from_joints(self.joints)
        rotations, root = inverse_kinematics(torch.as_tensor(self.joints, dtype=torch.float64), skeleton.tensor())
        return Motion.from_pose(
            rotations.numpy(), root.numpy(), skeleton, self.fps, self.text, self.keyframes, self.contacts
        )

    @property
    def num_frames(self) -> int:
        """Number of frames."""
        return int(self.joints.shape[0])

    @property
    def duration(self) -> float:
        """Length in seconds."""
        return self.num_frames / self.fps

    def save(self, path: str | Path) -> Path:
        """Write an .npz file (plain arrays, no pickle) and return its path."""
        path = Path(path)
        arrays: dict[str, np.ndarray] = {
            "format_version": np.array(NPZ_FORMAT_VERSION),
            "joints": self.joints,
            "fps": np.array(self.fps),
            "joint_names": np.array(JOINT_NAMES),
        }
        if self.text is not None:
            arrays["text"] = np.array(self.text)
        if self.is_skeletal:
            arrays |= {
                "local_rotations": self.rotations.astype(np.float32),
                "root_positions": self.joints[:, 0].astype(np.float32),
                "offsets": self.skeleton.offsets.astype(np.float32),
            }
        if self.contacts is not None:
            arrays["foot_contacts"] = self.contacts
        if self.keyframes is not None:
            k = self.keyframes
            arrays |= {
                "keyframe_frames": k.frames,
                "keyframe_positions": k.positions.astype(np.float32),
                "keyframe_mask": k.joint_mask,
                "keyframe_facing": k.facing.astype(np.float32),
                "keyframe_facing_mask": k.facing_mask,
            }

        def write(temp: Path) -> None:
            with open(temp, "wb") as handle:
                np.savez_compressed(handle, **arrays)

        return atomic_write(path, write)

    @classmethod
    def load(cls, path: str | Path) -> Motion:
        """Read an .npz file written by save()."""
        from keytween.files import read_npz

        path = Path(path)
        arrays = read_npz(path, NPZ_MEMBERS)
        if "joints" not in arrays or "fps" not in arrays:
            raise InputError(f"{path}: a keytween motion needs the arrays 'joints' and 'fps'")
        for name, array in arrays.items():
            if name not in ("text", "joint_names") and array.dtype.kind not in "biuf":
                raise InputError(f"{path}: array '{name}' must hold real numbers, not {array.dtype} values")
        if arrays["fps"].size != 1:
            raise InputError(f"{path}: 'fps' must be one number, got an array of shape {arrays['fps'].shape}")
        if arrays["joints"].ndim >= 1:
            check_frames(len(arrays["joints"]), str(path))
        keyframes = None
        if "keyframe_frames" in arrays:
            try:
                keyframes = Keyframes(
                    arrays["keyframe_frames"],
                    arrays["keyframe_positions"],
                    arrays["keyframe_mask"],
                    arrays.get("keyframe_facing"),
                    arrays.get("keyframe_facing_mask"),
                )
            except (KeyError, ValueError) as error:
                raise InputError(f"{path}: bad keyframe arrays ({error})") from None
        text = None
        if "text" in arrays:
            stated = arrays["text"]
            if stated.dtype.kind != "U" or stated.size != 1:
                raise InputError(
                    f"{path}: 'text' must be one string, got {stated.dtype} values of shape {stated.shape}"
                )
            # A text of 20 M characters would reach the tokenizer (and every library listing): refused here.
            text = check_text(str(stated.reshape(())), f"{path}: its text")
        try:
            contacts = arrays.get("foot_contacts")
            motion = cls(arrays["joints"], float(arrays["fps"].reshape(())), text, keyframes, contacts=contacts)
            if "local_rotations" in arrays:
                if "offsets" not in arrays or "root_positions" not in arrays:
                    raise InputError("local_rotations need 'offsets' and 'root_positions' beside them")
                posed = cls.from_pose(
                    arrays["local_rotations"],
                    arrays["root_positions"],
                    Skeleton(arrays["offsets"]),
                    motion.fps,
                    text,
                    keyframes,
                    contacts,
                )
                gap = float(np.abs(posed.joints - motion.joints).max())
                if gap > POSE_TOLERANCE:
                    raise InputError(f"its joints lie up to {100 * gap:.2f} cm from the pose its rotations give")
                motion = posed
            return motion
        except (InputError, ValueError) as error:
            raise InputError(f"{path}: {error}") from None
