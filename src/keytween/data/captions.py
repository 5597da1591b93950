"""Captions for the built-in corpus: varied English descriptions of a sequence of actions, in order.

Each action family turns its parameters into a verb phrase, with or without details (speed, side,
count), in several wordings; templates join the phrases with different connectives and subjects.
Verb phrases are kept as (verb, rest) clauses so that a template can use either the third person
("walks forward") or the gerund ("walking forward").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from keytween.data import captions_arms, captions_body
from keytween.data.phrases import Clause, Phrase, count_times, join, number_word, pick

# base form -> (third person singular, gerund)
VERBS: dict[str, tuple[str, str]] = {
    "walk": ("walks", "walking"), "stroll": ("strolls", "strolling"), "take": ("takes", "taking"),
    "move": ("moves", "moving"), "jog": ("jogs", "jogging"), "run": ("runs", "running"),
    "sprint": ("sprints", "sprinting"), "dash": ("dashes", "dashing"), "step": ("steps", "stepping"),
    "back": ("backs", "backing"), "shuffle": ("shuffles", "shuffling"), "turn": ("turns", "turning"),
    "pivot": ("pivots", "pivoting"), "spin": ("spins", "spinning"), "jump": ("jumps", "jumping"),
    "leap": ("leaps", "leaping"), "hop": ("hops", "hopping"), "balance": ("balances", "balancing"),
    "squat": ("squats", "squatting"), "crouch": ("crouches", "crouching"), "do": ("does", "doing"),
    "sit": ("sits", "sitting"), "stand": ("stands", "standing"), "get": ("gets", "getting"),
    "rise": ("rises", "rising"), "kneel": ("kneels", "kneeling"), "go": ("goes", "going"),
    "drop": ("drops", "dropping"), "wave": ("waves", "waving"), "raise": ("raises", "raising"),
    "lift": ("lifts", "lifting"), "hold": ("holds", "holding"), "put": ("puts", "putting"),
    "punch": ("punches", "punching"), "throw": ("throws", "throwing"), "jab": ("jabs", "jabbing"),
    "box": ("boxes", "boxing"), "kick": ("kicks", "kicking"), "bow": ("bows", "bowing"),
    "stretch": ("stretches", "stretching"), "reach": ("reaches", "reaching"), "pick": ("picks", "picking"),
    "grab": ("grabs", "grabbing"), "bend": ("bends", "bending"), "wait": ("waits", "waiting"),
    "remain": ("remains", "remaining"), "stay": ("stays", "staying"), "look": ("looks", "looking"),
    "shift": ("shifts", "shifting"), "pause": ("pauses", "pausing"), "veer": ("veers", "veering"),
    "lean": ("leans", "leaning"), "lower": ("lowers", "lowering"), "come": ("comes", "coming"),
}  # fmt: skip

# Words that show each family is mentioned (lower-case substrings of a caption); tests check order.
FAMILY_KEYWORDS: dict[str, tuple[str, ...]] = {
    "walk": ("walk", "stroll", "step"), "jog": ("jog",), "run": ("run", "sprint", "dash"),
    "walk_backward": ("backward", "backs up", "backing up"), "side_step": ("side", "shuffl"),
    "turn": ("turn", "pivot", "spin"), "jump_forward": ("jump", "leap"), "jump_in_place": ("jump",),
    "hop": ("hop",), "squat": ("squat", "crouch"), "sit": ("sit", "seat"), "kneel": ("kneel", "knee"),
    "wave": ("wav",), "raise_arms": ("rais", "lift", "arms up", "hands up"), "punch": ("punch", "jab", "box"),
    "kick": ("kick",), "bow": ("bow",), "stretch": ("stretch",), "pick_up": ("pick", "grab"),
    "idle": ("stand", "still", "wait", "idle", "paus", "look", "shift"),
}  # fmt: skip

_SUBJECTS: tuple[tuple[str, str], ...] = (
    ("a person", "the person"), ("someone", "the person"), ("a man", "he"), ("a woman", "she"),
    ("the person", "the person"), ("somebody", "the person"), ("a figure", "the figure"), ("a human", "the person"),
)  # fmt: skip


def _side_of_turn(degrees: float) -> str:
    return "left" if degrees > 0 else "right"


def _turn_detail(rng: np.random.Generator, degrees: float) -> list[Clause]:
    if abs(degrees) < 20:
        return []
    side = _side_of_turn(degrees)
    return [
        pick(
            rng,
            [
                ("", f"while turning to the {side}"),
                ("", f"curving to the {side}"),
                ("", f"in an arc to the {side}"),
                ("veer", f"to the {side}"),
            ],
        )
    ]


def _walk(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    pace, steps = p["pace"], p["steps"]
    adverb = {
        "slow": ["slowly", "at a slow pace", "leisurely"],
        "fast": ["quickly", "briskly", "at a fast pace"],
        "normal": ["", "at a normal pace", "at a steady pace"],
    }[pace]
    heads = [
        ("walk", "forward"),
        ("walk", ""),
        ("walk", "ahead"),
        ("take", "a few steps forward" if steps < 6 else "several steps forward"),
    ]
    if pace == "slow":
        heads.append(("stroll", "forward"))
    if not detail:
        return [pick(rng, heads)]
    head = pick(rng, heads + [("take", f"{number_word(steps)} steps forward")])
    extra = [("", pick(rng, adverb))] if rng.random() < 0.8 else []
    return join(head, extra + _turn_detail(rng, p["turn"]))


def _jog(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    heads = [("jog", "forward"), ("jog", ""), ("jog", "ahead"), ("jog", "at an easy pace")]
    if not detail:
        return [pick(rng, heads[:3])]
    return join(pick(rng, heads), _turn_detail(rng, p["turn"]))


def _run(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    heads = [("run", "forward"), ("run", ""), ("run", "ahead")]
    if not detail:
        return [pick(rng, heads)]
    fast = [("sprint", "forward"), ("run", "fast"), ("dash", "forward")] if p["pace"] == "fast" else []
    return join(pick(rng, heads + fast + [("run", "quickly")]), _turn_detail(rng, p["turn"]))


def _walk_backward(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    heads = [("walk", "backward"), ("walk", "backwards"), ("step", "backward"), ("move", "backwards")]
    if not detail:
        return [pick(rng, heads + [("back", "up")])]
    head = pick(rng, heads + [("take", f"{number_word(p['steps'])} steps backward"), ("back", "up a few steps")])
    slow = ["slowly", "carefully"] if p["pace"] == "slow" else ["", "steadily"]
    return join(head, [("", pick(rng, slow))])


def _side_step(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    side = p["side"]
    if not detail:
        return [pick(rng, [("step", "sideways"), ("shuffle", "sideways"), ("move", "to the side")])]
    return [
        pick(
            rng,
            [
                ("step", f"sideways to the {side}"),
                ("shuffle", f"to the {side} side"),
                ("take", f"{number_word(p['steps'])} side steps to the {side}"),
                ("move", f"sideways to the {side}"),
            ],
        )
    ]


def _turn(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    side, angle = p["side"], p["angle"]
    if not detail:
        return [
            pick(
                rng,
                [
                    ("turn", side),
                    ("turn", f"to the {side}"),
                    ("turn", "around") if angle > 150 else ("turn", f"to its {side}"),
                ],
            )
        ]
    nearest = min((45, 90, 135, 180), key=lambda a: abs(a - angle))
    options = [
        ("turn", f"{nearest} degrees to the {side}"),
        ("pivot", f"to the {side}"),
        ("turn", f"in place to the {side}"),
    ]
    if nearest == 180:
        options += [("turn", "around"), ("spin", f"around to the {side}")]
    elif nearest == 90:
        options += [("turn", f"a quarter turn to the {side}"), ("turn", f"ninety degrees to the {side}")]
    elif nearest == 45:
        options += [("turn", f"slightly to the {side}")]
    return [pick(rng, options)]


def _jump_forward(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    count = p["count"]
    if not detail:
        return [pick(rng, [("jump", "forward"), ("leap", "forward"), ("jump", "ahead")])]
    if count == 1:
        return [
            pick(rng, [("jump", "forward with both feet"), ("do", "a long jump forward"), ("leap", "forward once")])
        ]
    return [
        pick(
            rng,
            [
                ("jump", f"forward {count_times(count)}"),
                ("do", f"{number_word(count)} jumps forward"),
                ("leap", f"forward {count_times(count)} in a row"),
            ],
        )
    ]


def _jump_in_place(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    count = p["count"]
    if not detail:
        return [pick(rng, [("jump", "in place"), ("jump", "up and down"), ("jump", "on the spot")])]
    if count == 1:
        return [pick(rng, [("jump", "straight up"), ("do", "a vertical jump"), ("jump", "once in place")])]
    return [
        pick(
            rng,
            [
                ("jump", f"in place {count_times(count)}"),
                ("jump", f"up and down {count_times(count)}"),
                ("do", f"{number_word(count)} jumps on the spot"),
            ],
        )
    ]


def _hop(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    leg, count = p["leg"], p["count"]
    where = "forward" if p["moving"] else "in place"
    if not detail:
        return [pick(rng, [("hop", "on one leg"), ("hop", "on one foot"), ("hop", where)])]
    return [
        pick(
            rng,
            [
                ("hop", f"on the {leg} leg"),
                ("hop", f"{where} on the {leg} foot"),
                ("hop", f"{count_times(count)} on the {leg} leg"),
                ("balance", f"on the {leg} leg and hops {where}"),
            ],
        )
    ]


def _squat(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    count, depth = p["count"], p["depth"]
    if not detail:
        return [pick(rng, [("squat", ""), ("squat", "down"), ("do", "a squat"), ("crouch", "down")])]
    if count > 1:
        head = pick(rng, [("do", f"{number_word(count)} squats"), ("squat", f"{count_times(count)}")])
    else:
        head = pick(
            rng,
            [
                ("squat", "down and stands up"),
                ("do", f"a {depth} squat"),
                ("squat", "down low") if depth == "deep" else ("squat", "down a little"),
            ],
        )
    arms = [("", "with the arms held forward")] if p["arms"] == "forward" and rng.random() < 0.5 else []
    return join(head, arms)


def _sit(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return pick(
            rng, [[("sit", "down"), ("stand", "back up")], [("sit", "down"), ("get", "up")], [("sit", "down briefly")]]
        )
    return pick(
        rng,
        [
            [("sit", "down on a chair"), ("stand", "up again")],
            [("take", "a seat"), ("rise", "again")],
            [("sit", "down for a moment"), ("get", "back up")],
            [("lower", "onto a seat"), ("stand", "back up")],
        ],
    )


def _kneel(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    knee = p["knee"]
    if not detail:
        return pick(rng, [[("kneel", "down")], [("kneel", "on one knee")], [("go", "down on one knee")]])
    return pick(
        rng,
        [
            [("kneel", f"on the {knee} knee")],
            [("kneel", "down"), ("get", "back up")],
            [("drop", f"to the {knee} knee"), ("stand", "up again")],
            [("step", "back and kneels on one knee")],
        ],
    )


def _wave(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    hand, height = p["hand"], p["height"]
    hands = "both hands" if hand == "both" else f"the {hand} hand"
    if not detail:
        return [pick(rng, [("wave", ""), ("wave", "hello"), ("wave", f"with {hands}")])]
    where = "above the head" if height == "high" else "at shoulder height"
    return [
        pick(
            rng,
            [
                ("wave", f"with {hands} {where}"),
                ("raise", f"{hands} and waves"),
                ("wave", f"{hands} {count_times(p['count'])}"),
                ("wave", f"hello with {hands}"),
            ],
        )
    ]


def _raise_arms(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    arms, direction = p["arms"], p["direction"]
    what = "both arms" if arms == "both" else f"the {arms} arm"
    if not detail:
        return [pick(rng, [("raise", what), ("lift", what), ("raise", "an arm" if arms != "both" else "the arms")])]
    where = {
        "up": ["above the head", "straight up", "overhead"],
        "forward": ["forward", "in front", "to shoulder height"],
        "sideways": ["out to the side", "sideways", "to the side"],
    }[direction]
    head = pick(rng, [("raise", f"{what} {pick(rng, where)}"), ("lift", f"{what} {pick(rng, where)}")])
    return join(head, [("lower", "it again" if arms != "both" else "them again")] if rng.random() < 0.4 else [])


def _bow(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return [pick(rng, [("bow", ""), ("take", "a bow"), ("bow", "forward")])]
    return [
        pick(
            rng,
            [
                ("bow", "deeply") if p["depth"] == "deep" else ("bow", "slightly"),
                ("bow", "politely"),
                ("take", f"a {p['depth']} bow"),
            ],
        )
    ]


def _stretch(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    kind = p["kind"]
    if not detail:
        return [pick(rng, [("stretch", ""), ("stretch", "the arms"), ("do", "a stretch")])]
    options = {
        "overhead": [("stretch", "both arms above the head"), ("reach", "up and stretches")],
        "sides": [("stretch", "to both sides"), ("stretch", "with the arms up, leaning side to side")],
        "wide": [("stretch", "the arms out wide"), ("stretch", "with the arms spread")],
    }
    return [pick(rng, options[kind])]


def _pick_up(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    hands = {"both": "with both hands", "left": "with the left hand", "right": "with the right hand"}[p["hand"]]
    if not detail:
        return [pick(rng, [("pick", "something up"), ("pick", "up an object"), ("grab", "something from the floor")])]
    return [
        pick(
            rng,
            [
                ("pick", f"something up from the floor {hands}"),
                ("bend", "down and picks something up"),
                ("reach", "down and grabs an object off the ground"),
                ("pick", f"up an item from the ground {hands}"),
                ("crouch" if p["crouch"] else "bend", f"down to pick something up {hands}"),
            ],
        )
    ]


def _idle(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    kind = p["kind"]
    if not detail or kind == "still":
        return [
            pick(
                rng,
                [
                    ("stand", "still"),
                    ("stand", "in place"),
                    ("wait", ""),
                    ("remain", "standing"),
                    ("stay", "still for a moment"),
                    ("pause", ""),
                ],
            )
        ]
    if kind == "look":
        return [pick(rng, [("look", "around"), ("stand", "and looks around"), ("look", "left and right")])]
    return [pick(rng, [("shift", "weight from foot to foot"), ("stand", "shifting weight from side to side")])]


PHRASES: dict[str, Callable[[dict, np.random.Generator, bool], Phrase]] = {
    "walk": _walk, "jog": _jog, "run": _run, "walk_backward": _walk_backward, "side_step": _side_step,
    "turn": _turn, "jump_forward": _jump_forward, "jump_in_place": _jump_in_place, "hop": _hop, "squat": _squat,
    "sit": _sit, "kneel": _kneel, "wave": _wave, "raise_arms": _raise_arms,
    "bow": _bow, "stretch": _stretch, "pick_up": _pick_up, "idle": _idle,
}  # fmt: skip
captions_body.register(VERBS, FAMILY_KEYWORDS, PHRASES)


def _render(phrase: Phrase, form: int) -> str:
    """A phrase in the third person (form 0) or as a gerund (form 1); verb-less clauses stay as they are."""
    words = []
    for verb, rest in phrase:
        head = VERBS[verb][form] if verb else ""
        words.append(" ".join(w for w in (head, rest) if w))
    return " and ".join(words)


def _sentence(rng: np.random.Generator, phrases: list[Phrase]) -> str:
    subject, pronoun = pick(rng, _SUBJECTS)
    present = [_render(p, 0) for p in phrases]
    gerund = [_render(p, 1) for p in phrases]
    if len(phrases) == 1:
        templates = [f"{subject} {present[0]}", f"{subject} {present[0]}", f"{subject} is {gerund[0]}", f"{gerund[0]}"]
    elif len(phrases) == 2:
        templates = [
            f"{subject} {present[0]}, then {present[1]}",
            f"{subject} {present[0]} and then {present[1]}",
            f"{subject} {present[0]} before {gerund[1]}",
            f"{subject} first {present[0]}, then {present[1]}",
            f"after {gerund[0]}, {subject} {present[1]}",
            f"{subject} {present[0]}. after that {pronoun} {present[1]}",
            f"{subject} {present[0]}, followed by {gerund[1]}",
        ]
    else:
        templates = [
            f"{subject} {present[0]}, {present[1]}, and then {present[2]}",
            f"{subject} {present[0]}, then {present[1]}, then {present[2]}",
            f"{subject} first {present[0]}, next {present[1]}, and finally {present[2]}",
            f"after {gerund[0]}, {subject} {present[1]} and then {present[2]}",
            f"{subject} {present[0]} and {present[1]} before {gerund[2]}",
        ]
    text = " ".join(pick(rng, templates).split())
    if rng.random() < 0.5:
        text = text[0].upper() + text[1:] + "."
    return text


def describe(rng: np.random.Generator, actions: Sequence[tuple[str, dict]], count: int = 3) -> tuple[str, ...]:
    """`count` different captions of a sequence of (family, parameters), each naming the actions in order."""
    captions: list[str] = []
    for _ in range(20 * count):
        detail = rng.random() < 0.6
        phrases = [PHRASES[family](params, rng, detail and rng.random() < 0.8) for family, params in actions]
        text = _sentence(rng, phrases)
        if text.lower().rstrip(".") not in {c.lower().rstrip(".") for c in captions}:
            captions.append(text)
        if len(captions) == count:
            break
    return tuple(captions)


def mentions_in_order(caption: str, families: Sequence[str]) -> bool:
    """Whether a caption names each family (by FAMILY_KEYWORDS) in the given order."""
    text, position = caption.lower(), 0
    for family in families:
        found = [i for i in (text.find(k, position) for k in FAMILY_KEYWORDS[family]) if i >= 0]
        if not found:
            return False
        position = min(found) + 1
    return True


# The arm, idle and dance families (punch and kick among them) have their phrases in captions_arms.
captions_arms.register(VERBS, FAMILY_KEYWORDS, PHRASES)
