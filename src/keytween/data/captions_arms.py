"""Captions of the arm, idle and dance families (keytween.data.procedural.arms, idles, dance): a phrase
function per family in several wordings, the verbs they use and the words that show each family is named.
register() adds them to keytween.data.captions; the words for sides, directions and counts always come
from the action's parameters."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from keytween.data.phrases import Phrase, count_times, join, number_word, pick

VERBS: dict[str, tuple[str, str]] = {
    "clap": ("claps", "clapping"), "applaud": ("applauds", "applauding"), "point": ("points", "pointing"),
    "toss": ("tosses", "tossing"), "hurl": ("hurls", "hurling"), "catch": ("catches", "catching"),
    "extend": ("extends", "extending"), "push": ("pushes", "pushing"), "shove": ("shoves", "shoving"),
    "pull": ("pulls", "pulling"), "tug": ("tugs", "tugging"), "haul": ("hauls", "hauling"),
    "carry": ("carries", "carrying"), "make": ("makes", "making"), "circle": ("circles", "circling"),
    "rotate": ("rotates", "rotating"), "swing": ("swings", "swinging"), "shrug": ("shrugs", "shrugging"),
    "scratch": ("scratches", "scratching"), "rest": ("rests", "resting"), "place": ("places", "placing"),
    "cross": ("crosses", "crossing"), "fold": ("folds", "folding"), "check": ("checks", "checking"),
    "glance": ("glances", "glancing"), "salute": ("salutes", "saluting"), "nod": ("nods", "nodding"),
    "shake": ("shakes", "shaking"), "dance": ("dances", "dancing"), "sway": ("sways", "swaying"),
    "groove": ("grooves", "grooving"), "pump": ("pumps", "pumping"), "fire": ("fires", "firing"),
    "deliver": ("delivers", "delivering"), "snap": ("snaps", "snapping"), "bring": ("brings", "bringing"),
    "keep": ("keeps", "keeping"), "use": ("uses", "using"),
}  # fmt: skip

FAMILY_KEYWORDS: dict[str, tuple[str, ...]] = {
    "clap": ("clap", "applau"), "point": ("point",), "throw": ("throw", "toss", "hurl"),
    "catch": ("catch",), "reach": ("reach", "extend"), "push": ("push", "shov"),
    "pull": ("pull", "tug", "haul"), "carry": ("carr", "box", "lift"), "arm_circles": ("circl", "rotat"),
    "punch": ("punch", "jab", "box", "uppercut"), "kick": ("kick",), "shrug": ("shrug",),
    "scratch_head": ("scratch",), "hands_on_hips": ("hip",), "cross_arms": ("cross", "fold"),
    "check_watch": ("watch",), "salute": ("salut",), "head_gesture": ("nod", "shak"),
    "dance": ("danc", "twist", "sway", "groov"), "walk_while": ("walk",),
}  # fmt: skip


def _hand(side: str) -> str:
    return "both hands" if side == "both" else f"the {side} hand"


def _clap(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    count = p["count"]
    if not detail:
        return [pick(rng, [("clap", ""), ("clap", "the hands"), ("clap", "a few times"), ("applaud", "")])]
    where = "above the head" if p["height"] == "high" else "in front of the chest"
    return [
        pick(
            rng,
            [
                ("clap", count_times(count)),
                ("clap", f"the hands {count_times(count)}"),
                ("clap", f"{count_times(count)} {where}"),
                ("clap", f"{number_word(count)} times"),
                ("bring", f"the hands together, clapping {count_times(count)}"),
                ("give", f"a round of applause, clapping {count_times(count)}"),
            ],
        )
    ]


def _point(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    hand, direction = p["hand"], p["direction"]
    where = {"forward": ["forward", "ahead", "straight ahead", "at something in front"],
             "up": ["up", "upward", "up at the sky", "at the ceiling"]}.get(
        direction, [f"to the {direction}", f"to the {direction} side", f"off to the {direction}"])  # fmt: skip
    if not detail:
        return [pick(rng, [("point", pick(rng, where)), ("point", ""), ("point", "at something")])]
    return [
        pick(
            rng,
            [
                ("point", f"{pick(rng, where)} with the {hand} hand"),
                ("point", f"with the {hand} hand {pick(rng, where)}"),
                ("use", f"the {hand} hand to point {pick(rng, where)}"),
                [("raise", f"the {hand} arm"), ("point", pick(rng, where))],
            ],
        )
    ]


def _throw(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    hand = p["hand"]
    if not detail:
        return [pick(rng, [("throw", "a ball"), ("throw", "something"), ("toss", "a ball forward"),
                            ("throw", "a ball overhand")])]  # fmt: skip
    return [
        pick(
            rng,
            [
                ("throw", f"a ball overhand with the {hand} hand"),
                ("throw", f"a ball with the {hand} arm, stepping forward"),
                [("step", "forward"), ("throw", f"a ball with the {hand} hand")],
                ("hurl", f"a ball forward with the {hand} hand"),
                [("wind", "up"), ("throw", f"with the {hand} arm")],
            ],
        )
    ]


def _catch(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return [pick(rng, [("catch", "a ball"), ("catch", "something"), ("catch", "a ball with both hands")])]
    where = "above the head" if p["height"] == "high" else "in front of the chest"
    return [
        pick(
            rng,
            [
                ("catch", f"a ball with both hands {where}"),
                [("reach", "out with both hands"), ("catch", f"a ball {where}")],
                ("catch", f"something thrown at them {where}"),
                [("hold", "out both hands"), ("catch", "a ball")],
            ],
        )
    ]


def _reach(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    hand, direction = p["hand"], p["direction"]
    where = {"forward": ["forward", "out in front", "ahead"], "up": ["up", "upward", "up high", "for the ceiling"]}.get(
        direction, [f"out to the {direction}", f"to the {direction}", f"sideways to the {direction}"]
    )
    if not detail:
        return [pick(rng, [("reach", pick(rng, where)), ("reach", "out"), ("reach", "for something")])]
    return [
        pick(
            rng,
            [
                ("reach", f"{pick(rng, where)} with {_hand(hand)}"),
                ("reach", f"{pick(rng, where)} as far as possible with {_hand(hand)}"),
                ("extend", f"{'both arms' if hand == 'both' else f'the {hand} arm'} {pick(rng, where)}"),
                ("reach", f"{pick(rng, where)} {'on tiptoe ' if direction == 'up' else ''}with {_hand(hand)}"),
            ],
        )
    ]


def _push(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    count = p["count"]
    if not detail:
        return [pick(rng, [("push", "something"), ("push", "forward"), ("push", "something away")])]
    times = "" if count == 1 else f" {count_times(count)}"
    return [
        pick(
            rng,
            [
                ("push", f"something away with both hands{times}"),
                ("push", f"forward with both hands, leaning in{times}"),
                ("shove", f"something heavy forward{times}"),
                [("lean", "in"), ("push", f"with both hands{times}")],
            ],
        )
    ]


def _pull(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    count = p["count"]
    if not detail:
        return [pick(rng, [("pull", "something"), ("pull", "something towards them"), ("pull", "a rope")])]
    times = "" if count == 1 else f" {count_times(count)}"
    return [
        pick(
            rng,
            [
                ("pull", f"something towards the body with both hands{times}"),
                ("pull", f"back with both hands, leaning backward{times}"),
                ("tug", f"on a rope with both hands{times}"),
                ("haul", f"something in with both arms{times}"),
            ],
        )
    ]


def _carry(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    kind, height = p["kind"], p["height"]
    where = "at chest height" if height == "chest" else "at waist height"
    lifting = [("pick", "up a box"), ("lift", "a box from the floor"), ("pick", "a box up off the ground")]
    if kind == "lift":
        if not detail:
            return [pick(rng, lifting)]
        return join(pick(rng, lifting), [("", "with both hands")]) + [("hold", f"it in front {where}")]
    pace = {"slow": "slowly ", "normal": ""}[p["pace"]]
    walking = [
        ("carry", f"a box while walking {pace}forward".strip()),
        ("walk", f"{pace}forward carrying a box".strip()),
        ("carry", f"a box {where}, walking {pace}ahead".strip()),
        ("walk", f"{pace}while holding a box in both hands".strip()),
    ]
    if kind == "walk":
        return [pick(rng, walking if detail else walking[:2])]
    return [pick(rng, lifting), ("carry", pick(rng, [f"it {pace}forward", "it while walking", "it away"]))]


def _arm_circles(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    direction, size, count = p["direction"], p["size"], p["count"]
    if not detail:
        return [pick(rng, [("do", "arm circles"), ("circle", "the arms"), ("make", "circles with the arms")])]
    return [
        pick(
            rng,
            [
                ("do", f"{size} {direction} arm circles"),
                ("circle", f"both arms {direction}"),
                ("rotate", f"the outstretched arms {direction} in {size} circles"),
                ("make", f"{number_word(count)} {size} circles {direction} with both arms"),
                [("hold", "the arms out"), ("circle", f"them {direction} {number_word(count)} times")],
            ],
        )
    ]


def _punch(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    hand, count, kind = p["hand"], p["count"], p["kind"]
    if not detail:
        return [pick(rng, [("punch", ""), ("throw", "a punch" if count == 1 else "punches"), ("punch", "forward"),
                            ("box", "")])]  # fmt: skip
    blow = {"straight": "punch", "uppercut": "uppercut"}[kind]
    blows = f"{blow}es" if blow == "punch" else f"{blow}s"
    if hand == "alternating":
        first = p["first"]
        other = "right" if first == "left" else "left"
        return [
            pick(
                rng,
                [
                    ("throw", f"{number_word(count)} alternating {blows}, {first} first"),
                    ("punch", f"with both fists in turn, starting with the {first}"),
                    ("box", f"with {number_word(count)} {blows}, {first} then {other}"),
                    ("throw", f"a {first}-{other} combination of {blows}"),
                ],
            )
        ]
    options = [
        ("throw", f"{'a' if count == 1 else number_word(count)} {hand} {blow if count == 1 else blows}"),
        ("punch", f"with the {hand} fist {count_times(count)}"),
    ]
    if kind == "straight":
        options += [
            ("jab", f"with the {hand} hand {count_times(count)}"),
            ("punch", f"straight ahead with the {hand} hand"),
        ]
    else:
        options += [("throw", f"an uppercut with the {hand} hand"), ("punch", f"upward with the {hand} fist")]
    return [pick(rng, options)]


def _kick(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    leg, count, height, kind = p["leg"], p["count"], p["height"], p.get("kind", "front")
    if not detail:
        return [pick(rng, [("kick", ""), ("kick", "forward" if kind == "front" else "to the side"), ("do", "a kick")])]
    level = "high" if height == "high" else "low"
    if kind == "side":
        options = [
            ("do", f"a side kick with the {leg} leg"),
            ("kick", f"out to the {leg} side with the {leg} leg"),
            ("kick", f"{level} to the {leg} {count_times(count)}"),
        ]
    else:
        options = [
            ("do", f"a front kick with the {leg} leg"),
            ("kick", f"forward with the {leg} foot {count_times(count)}"),
            ("kick", f"{level} with the {leg} leg"),
            ("kick", f"the {leg} leg up {'high ' if height == 'high' else ''}in front"),
        ]
    options.append(("kick", f"with the {leg} leg"))
    return [pick(rng, options)]


def _shrug(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return [pick(rng, [("shrug", ""), ("shrug", "the shoulders")])]
    return [
        pick(
            rng,
            [
                ("shrug", count_times(p["count"])),
                ("shrug", "the shoulders with palms up"),
                ("shrug", "as if unsure"),
                ("raise", "the shoulders in a shrug"),
            ],
        )
    ]


def _scratch_head(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return [pick(rng, [("scratch", "the head"), ("scratch", "the head in confusion")])]
    hand = p["hand"]
    return [
        pick(
            rng,
            [
                ("scratch", f"the head with the {hand} hand"),
                [("raise", f"the {hand} hand"), ("scratch", "the head")],
                ("scratch", f"the {hand} side of the head"),
            ],
        )
    ]


def _hands_on_hips(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    options = [
        ("put", "both hands on the hips"),
        ("place", "the hands on the hips"),
        ("stand", "with hands on hips"),
        ("rest", "the hands on the hips"),
    ]
    return [pick(rng, options if detail else options[:2])]


def _cross_arms(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    options = [("cross", "the arms"), ("fold", "the arms"), ("cross", "the arms over the chest"),
               ("stand", "with the arms crossed"), [("fold", "both arms across the chest"), ("wait", "")]]  # fmt: skip
    return [pick(rng, options if detail else options[:2])]


def _check_watch(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return [pick(rng, [("check", "the watch"), ("look", "at the watch"), ("glance", "at a wristwatch")])]
    hand = p["hand"]
    return [
        pick(
            rng,
            [
                [("raise", f"the {hand} wrist"), ("check", "the watch")],
                ("check", f"the watch on the {hand} wrist"),
                ("look", f"down at the watch on the {hand} arm"),
                ("glance", "at a wristwatch to check the time"),
            ],
        )
    ]


def _salute(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return [pick(rng, [("salute", ""), ("give", "a salute")])]
    hand = p["hand"]
    return [
        pick(
            rng,
            [
                ("salute", f"with the {hand} hand"),
                ("give", f"a military salute with the {hand} hand"),
                [("stand", "up straight"), ("salute", f"with the {hand} hand")],
            ],
        )
    ]


def _head_gesture(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    kind, count = p["kind"], p["count"]
    if kind == "nod":
        if not detail:
            return [pick(rng, [("nod", ""), ("nod", "the head"), ("nod", "yes")])]
        return [
            pick(rng, [("nod", count_times(count)), ("nod", f"the head {count_times(count)}"), ("nod", "in agreement")])
        ]
    if not detail:
        return [pick(rng, [("shake", "the head"), ("shake", "the head no")])]
    return [pick(rng, [("shake", f"the head {count_times(count)}"), ("shake", "the head from side to side"),
                        ("shake", "the head to say no")])]  # fmt: skip


def _dance(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    kind, manner = p["style"], p["manner"]
    adverb = pick(rng, ["energetically", "with energy", "excitedly"] if manner == "energetic" else
                   ["slowly", "in a relaxed way", "gently"])  # fmt: skip
    if not detail:
        return [pick(rng, [("dance", ""), ("dance", adverb), ("dance", "to music"), ("groove", "to the music")])]
    options = {
        "sway": [("sway", f"side to side, dancing {adverb}"), ("dance", f"{adverb}, swaying from side to side"),
                 ("dance", "while swinging the arms from side to side")],
        "pump": [("dance", f"{adverb}, pumping the fists in the air"), ("pump", "the fists overhead, dancing"),
                 ("dance", "with the arms pumping up and down")],
        "twist": [("do", "the twist"), ("dance", f"the twist {adverb}"), ("dance", "the twist, swivelling the hips")],
        "step_touch": [("do", f"a step-touch dance {adverb}"), ("dance", "stepping from side to side"),
                       ("dance", f"{adverb}, stepping side to side")],
    }[kind]  # fmt: skip
    return [pick(rng, options)]


def _walk_while(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if p["activity"] == "wave":
        hand = p["hand"]
        options = [("walk", "forward while waving"), ("walk", "while waving a hand above the head")]
        if detail:
            options += [
                ("walk", f"forward while waving the {hand} hand"),
                ("wave", f"the {hand} hand while walking forward"),
                ("walk", f"ahead, waving with the {hand} hand"),
            ]
        return [pick(rng, options)]
    options = [("walk", "forward while clapping"), ("clap", "while walking"), [("walk", ""), ("clap", "the hands")]]
    if detail:
        options += [("clap", "the hands while walking forward"), ("walk", "ahead clapping along")]
    return [pick(rng, options)]


PHRASES: dict[str, Callable[[dict, np.random.Generator, bool], Phrase]] = {
    "clap": _clap, "point": _point, "throw": _throw, "catch": _catch, "reach": _reach, "push": _push,
    "pull": _pull, "carry": _carry, "arm_circles": _arm_circles, "punch": _punch, "kick": _kick,
    "shrug": _shrug, "scratch_head": _scratch_head, "hands_on_hips": _hands_on_hips, "cross_arms": _cross_arms,
    "check_watch": _check_watch, "salute": _salute, "head_gesture": _head_gesture, "dance": _dance,
    "walk_while": _walk_while,
}  # fmt: skip
_EXTRA_VERBS = {"give": ("gives", "giving"), "wind": ("winds", "winding")}


def _flat(function: Callable[[dict, np.random.Generator, bool], Phrase]):
    """A phrase function whose wordings may be several clauses (lists of them): one flat phrase."""

    def flat(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
        phrase: Phrase = []
        for part in function(p, rng, detail):
            phrase += part if isinstance(part, list) else [part]
        return phrase

    return flat


def register(verbs: dict, keywords: dict, phrases: dict) -> None:
    """Add these families' verbs, keywords and phrase functions to the caption tables (punch and kick
    replace the older ones, their keywords grow)."""
    verbs.update(VERBS)
    verbs.update(_EXTRA_VERBS)
    for family, words in FAMILY_KEYWORDS.items():
        keywords[family] = tuple(dict.fromkeys(keywords.get(family, ()) + words))
    phrases.update({family: _flat(function) for family, function in PHRASES.items()})
