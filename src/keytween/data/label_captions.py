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
    # Dataset 1's contents (its walk and run are dataset 2's).
    "dash": ("sprints forward", "dashes forward", "runs forward as fast as possible", "breaks into a sprint"),
    "walk-back": ("walks backwards", "walks backward", "takes a few steps backwards", "steps back"),
    "walk-left": ("walks forward and to the left", "walks diagonally to the left", "walks ahead, drifting left",
                  "walks forward to the left"),
    "walk-right": ("walks forward and to the right", "walks diagonally to the right",
                   "walks ahead, drifting right", "walks forward to the right"),
    "bow": ("bows", "bows politely", "bends forward in a bow", "takes a bow"),
    "bye": ("waves goodbye with the right hand", "waves the right hand to say goodbye", "says bye with a wave",
            "waves goodbye"),
    "byebye": ("waves goodbye with both hands", "waves both hands to say goodbye", "waves bye-bye with both arms"),
    "guide": ("shows the way with the right hand", "points the way with the right arm",
              "gestures with the right hand to guide someone", "directs someone with the right hand"),
    "respond": ("raises the left hand high to answer", "puts the left hand up to respond",
                "answers by raising the left arm", "raises the left hand"),
    "call": ("calls someone over", "beckons someone to come", "calls out to someone and waves them over"),
    "punch": ("throws punches", "punches", "punches with both fists", "boxes, throwing punches"),
    "kick": ("kicks with the right leg", "kicks with the right foot", "does a right kick", "kicks"),
    "slash": ("slashes with a sword held in both hands", "swings a sword", "slashes with both hands",
              "cuts down with a sword"),
    "dance-long": ("dances", "dances energetically", "does a long dance", "dances, moving around"),
    "dance-short": ("dances", "dances energetically", "does a short dance", "dances for a while"),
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
    # Dataset 1's styles (its normal, active and feminine are dataset 2's).
    "happy": {"subject": ("a happy person", "a cheerful person"), "manner": ("happily", "joyfully"),
              "like": ("as if delighted",)},
    "sad": {"subject": ("a sad person", "an unhappy person"), "manner": ("sadly", "gloomily"),
            "like": ("as if heartbroken",)},
    "angry": {"subject": ("an angry person", "a furious person"), "manner": ("angrily", "furiously"),
              "like": ("as if in a rage",)},
    "proud": {"subject": ("a proud person", "a confident person"), "manner": ("proudly", "with pride"),
              "like": ("like a proud king",)},
    "not-confident": {"subject": ("a timid person", "an insecure person"), "manner": ("timidly", "hesitantly"),
                      "like": ("as if unsure of themselves",)},
    "masculinity": {"subject": ("a person",), "manner": ("in a masculine way", "in a macho way"),
                    "like": ("like a tough man",)},
    "childish": {"subject": ("a child", "a childlike person"), "manner": ("childishly", "in a childish way"),
                 "like": ("like a little kid",)},
    "old": {"subject": ("an old person", "an elderly person"), "manner": ("slowly and stiffly", "feebly"),
            "like": ("like an old man",)},
    "tired": {"subject": ("a tired person", "an exhausted person"), "manner": ("tiredly", "wearily"),
              "like": ("as if worn out",)},
    "musical": {"subject": ("a person",), "manner": ("theatrically", "like in a musical"),
                "like": ("like a musical performer",)},
    "giant": {"subject": ("a giant", "a huge, heavy person"), "manner": ("heavily", "with huge, heavy moves"),
              "like": ("like a giant",)},
    "chimpira": {"subject": ("a thug", "a street punk"), "manner": ("with a swagger", "menacingly"),
                 "like": ("like a delinquent",)},
}  # fmt: skip

_BANDAI_NAME = re.compile(r"^dataset-\d+_(?P<content>[a-z-]+?)_(?P<style>[a-z-]+)_\d+$")


def name_labels(stem: str) -> tuple[str, str] | None:
    """Content and style of a clip named dataset-N_CONTENT_STYLE_ID (None for any other name)."""
    match = _BANDAI_NAME.match(stem)
    return None if match is None else (match["content"], match["style"])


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
    labels = name_labels(path.stem)
    if labels is None:
        raise InputError(f"{path}: no annotation JSON and the name is not dataset-N_CONTENT_STYLE_ID")
    return labels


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
