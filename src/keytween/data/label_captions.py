"""Captions for datasets that have labels instead of text: several phrasings per clip, as a sidecar.

The Bandai-Namco Research Motion datasets name each clip by content and style
(`dataset-2_walk_elderly_003.bvh`, and a JSON {"content": i, "style": j} beside it indexing the
label files in cfg/). keytween's text encoder learns from sentences, so each clip gets several
sentences that say the same thing in other words ("an elderly person walks forward", "someone walks
forward like an old man", ...), chosen per clip from a hash of its name: the same on every machine.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from pathlib import Path

from keytween.errors import InputError

# What each content is, as verb phrases (third person).
CONTENTS: dict[str, tuple[str, ...]] = {
    "walk": ("walks forward", "walks straight ahead", "takes a few steps forward", "walks"),
    "walk-turn-left": ("walks and turns left", "walks forward and turns to the left", "walks in a curve to the left",
                       "turns left while walking"),
    "walk-turn-right": ("walks and turns right", "walks forward and turns to the right",
                        "walks in a curve to the right", "turns right while walking"),
    "run": ("runs forward", "runs straight ahead", "jogs forward", "runs"),
    "wave-both-hands": ("waves both hands", "waves with both arms", "waves both hands in the air"),
    "wave-left-hand": ("waves the left hand", "waves with the left hand", "raises the left hand and waves"),
    "wave-right-hand": ("waves the right hand", "waves with the right hand", "raises the right hand and waves"),
    "raise-up-both-hands": ("raises both hands", "lifts both arms up", "puts both hands up"),
    "raise-up-left-hand": ("raises the left hand", "lifts the left arm up", "puts the left hand up"),
    "raise-up-right-hand": ("raises the right hand", "lifts the right arm up", "puts the right hand up"),
}  # fmt: skip

# Each style as subjects ("an elderly person ..."), manners ("... slowly") and comparisons ("... like an old man").
STYLES: dict[str, dict[str, tuple[str, ...]]] = {
    "normal": {"subject": ("a person", "someone", "a man"), "manner": ("normally", "in an ordinary way"),
               "like": ()},
    "active": {"subject": ("an energetic person", "a lively person"), "manner": ("energetically", "with energy"),
               "like": ("like an athlete",)},
    "elderly": {"subject": ("an elderly person", "an old person"), "manner": ("slowly and stiffly", "carefully"),
                "like": ("like an old man", "like an elderly person")},
    "exhausted": {"subject": ("an exhausted person", "a tired person"), "manner": ("wearily", "tiredly"),
                  "like": ("as if exhausted", "like someone worn out")},
    "feminine": {"subject": ("a person",), "manner": ("in a feminine way", "gracefully"),
                 "like": ("like a woman",)},
    "masculine": {"subject": ("a person",), "manner": ("in a masculine way", "with a heavy, broad gait"),
                  "like": ("like a man",)},
    "youthful": {"subject": ("a young person", "a youthful person"), "manner": ("cheerfully", "in a youthful way"),
                 "like": ("like a teenager", "like a child")},
}  # fmt: skip

_BANDAI_NAME = re.compile(r"^dataset-\d+_(?P<content>[a-z-]+?)_(?P<style>[a-z]+)_\d+$")


def phrasings(content: str, style: str) -> list[str]:
    """Every sentence keytween writes for a clip of this content and style."""
    if content not in CONTENTS:
        raise InputError(f"unknown content '{content}'; known: {', '.join(CONTENTS)}")
    if style not in STYLES:
        raise InputError(f"unknown style '{style}'; known: {', '.join(STYLES)}")
    words = STYLES[style]
    sentences = []
    for subject, verb in itertools.product(words["subject"], CONTENTS[content]):
        sentences.append(f"{subject} {verb}")
    for verb, manner in itertools.product(CONTENTS[content], words["manner"]):
        sentences.append(f"someone {verb} {manner}")
    for verb, like in itertools.product(CONTENTS[content], words["like"]):
        sentences.append(f"a person {verb} {like}")
    return sentences


def choose(sentences: list[str], name: str, count: int) -> list[str]:
    """`count` of the sentences (all if fewer), chosen by a hash of the clip's name."""
    ranked = sorted(sentences, key=lambda text: hashlib.sha256(f"{name}:{text}".encode()).digest())
    return ranked[:count]


def _label_file(folder: Path, name: str) -> list[str] | None:
    for root in (folder, folder.parent):
        path = root / "cfg" / name
        if path.is_file():
            return [
                line.strip().removeprefix("dataset-2_").removeprefix("dataset-1_")
                for line in path.read_text(encoding="utf-8").splitlines()
                if line.strip()
            ]
    return None


def _bandai_labels(path: Path, contents: list[str] | None, styles: list[str] | None) -> tuple[str, str]:
    """Content and style of one clip: from its JSON and the cfg/ label files, else from its name."""
    annotation = path.with_suffix(".json")
    if contents is not None and styles is not None and annotation.is_file():
        try:
            data = json.loads(annotation.read_text(encoding="utf-8"))
            return contents[int(data["content"])], styles[int(data["style"])]
        except (ValueError, KeyError, IndexError, TypeError) as error:
            raise InputError(f"{annotation}: not a Bandai-Namco annotation ({error})") from None
    match = _BANDAI_NAME.match(path.stem)
    if match is None:
        raise InputError(f"{path}: no annotation JSON and the name is not dataset-N_CONTENT_STYLE_ID")
    return match["content"], match["style"]


def bandai_captions(folder: str | Path, per_clip: int = 4) -> dict[str, list[str]]:
    """The captions sidecar (file relative to folder -> sentences) of a Bandai-Namco data folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    if per_clip < 1:
        raise InputError(f"captions per clip must be at least 1, got {per_clip}")
    files = sorted(path for path in folder.rglob("*.bvh") if path.is_file())
    if not files:
        raise InputError(f"{folder}: no .bvh files found")
    contents, styles = _label_file(folder, "content_label.txt"), _label_file(folder, "style_label.txt")
    sidecar = {}
    for path in files:
        content, style = _bandai_labels(path, contents, styles)
        name = path.relative_to(folder).as_posix()
        sidecar[name] = choose(phrasings(content, style), name, per_clip)
    return sidecar
