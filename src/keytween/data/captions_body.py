"""Captions of the whole-body, leg and locomotion families (procedural.paths, legwork and floorwork).

Each family turns its parameters into a verb phrase: a list of (verb, rest) clauses that captions.py
renders in the third person or as a gerund (so `rest` never holds a finite verb of its own). Sides and
directions come from the parameters, which the generators measured or chose; `register` adds the verbs,
keywords and phrase functions to captions.py's tables.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

Clause = tuple[str, str]
Phrase = list[Clause]

# base form -> (third person singular, gerund); captions.VERBS has the common ones (walk, turn, jump...)
VERBS: dict[str, tuple[str, str]] = {
    "circle": ("circles", "circling"), "curve": ("curves", "curving"), "zigzag": ("zigzags", "zigzagging"),
    "head": ("heads", "heading"), "stop": ("stops", "stopping"), "halt": ("halts", "halting"),
    "start": ("starts", "starting"), "begin": ("begins", "beginning"), "set": ("sets", "setting"),
    "sidestep": ("sidesteps", "sidestepping"), "continue": ("continues", "continuing"), "make": ("makes", "making"),
    "march": ("marches", "marching"), "skip": ("skips", "skipping"), "lie": ("lies", "lying"),
    "crawl": ("crawls", "crawling"), "lunge": ("lunges", "lunging"), "stumble": ("stumbles", "stumbling"),
    "trip": ("trips", "tripping"), "climb": ("climbs", "climbing"), "catch": ("catches", "catching"),
    "recover": ("recovers", "recovering"),
    "rotate": ("rotates", "rotating"),
    "pretend": ("pretends", "pretending"), "perform": ("performs", "performing"), "lose": ("loses", "losing"),
    "regain": ("regains", "regaining"), "sneak": ("sneaks", "sneaking"),
}  # fmt: skip

# Lower-case substrings of a caption that show the family is mentioned (captions.mentions_in_order).
KEYWORDS: dict[str, tuple[str, ...]] = {
    "walk_circle": ("circl", "circular"), "walk_curve": ("curv", " arc"),
    "zigzag": ("zig",), "walk_diagonal": ("diagonal", "at an angle"), "stop_and_go": ("stop", "paus", "halt"),
    "walk_stop": ("stop", "halt"), "start_walking": ("start", "begin", "set off", "sets off", "setting off"),
    "walk_sideways": ("sideways", "sidestep", "side"), "walk_backward_curve": ("backward", "backs up", "backing up"),
    "spin": ("spin", "turn", "circl", "rotat"),
    "jog_in_place": ("jog",), "march_in_place": ("march", "high knees", "knees high"),
    "skip": ("skip",), "jumping_jacks": ("jumping jack", "star jump"), "jump_side": ("jump", "leap", "hop"),
    "jump_turn": ("jump", "leap"), "lunge": ("lung",),
    "balance": ("balanc", "one leg", "one foot", "on the left", "on the right"),
    "stumble": ("stumbl", "trip", "lose", "losing"), "stairs_in_place": ("stair", "steps up"),
    "crouch_walk": ("crouch", "squat", "low", "hunch", "bent knees"),
    "sit_floor": ("sit", "seat"), "lie_down": ("lie", "lying", "lays"),
    "crawl": ("crawl", "all fours", "hands and knees", "creep"),
}  # fmt: skip

_NUMBERS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven", "twelve")
_PACE = {
    "slow": ("slowly", "at a slow pace", "leisurely", "unhurriedly"),
    "normal": ("", "", "at a normal pace", "at a steady pace"),
    "fast": ("quickly", "briskly", "at a fast pace", "hurriedly"),
}


def _pick(rng: np.random.Generator, options: Sequence):
    return options[int(rng.integers(len(options)))]


def _number(n: int) -> str:
    return _NUMBERS[n] if 0 <= n < len(_NUMBERS) else str(n)


def _times(n: int) -> str:
    return {1: "once", 2: "twice"}.get(n, f"{_number(n)} times")


def _clock(side: str) -> str:
    """Seen from above, turning left is counter-clockwise."""
    return "counterclockwise" if side == "left" else "clockwise"


def _with(clause: Clause, extra: str) -> Clause:
    """A clause with a trailing adverb or detail (none if empty)."""
    return (clause[0], " ".join(w for w in (clause[1], extra) if w))


# ------------------------------------------------------------------------------------- paths
def _walk_circle(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    side, portion = p["side"], p["portion"]
    if not detail:
        return [
            _pick(
                rng,
                [("walk", "in a circle"), ("walk", "around in a circle"), ("walk", "in a circular path"),
                 ("circle", "around"), ("go", "round in a circle"), ("walk", "in a big circle")],
            )
        ]  # fmt: skip
    if portion == "full":
        options = [
            ("walk", f"in a circle to the {side}"), ("walk", f"in a {_clock(side)} circle"),
            ("walk", f"a full circle, turning {side}"), ("circle", f"around to the {side}"),
            ("walk", f"around in a circle {_clock(side)}"), ("make", f"a full circle walking to the {side}"),
        ]  # fmt: skip
    elif portion == "half":
        options = [
            ("walk", f"in a half circle to the {side}"), ("walk", f"a semicircle, turning {side}"),
            ("walk", f"half a circle {_clock(side)}"),
        ]  # fmt: skip
    else:
        options = [
            ("walk", f"three quarters of a circle to the {side}"),
            ("walk", f"most of a circle, turning {_clock(side)}"),
        ]
    return [_with(_pick(rng, options), _pick(rng, _PACE[p["pace"]]))]


def _walk_curve(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    side = p["side"]
    if not detail:
        return [
            _pick(
                rng,
                [("walk", "in a curve"), ("walk", "along a curved path"), ("walk", "in an arc"),
                 ("walk", "forward on a curving path"), ("curve", "around while walking")],
            )
        ]  # fmt: skip
    bend = "gently" if p["angle"] < 80 else "sharply" if p["angle"] > 120 else ""
    options = [
        ("walk", f"in a curve to the {side}"), ("walk", f"forward, curving {bend} to the {side}"),
        ("walk", f"along an arc that bends to the {side}"), ("curve", f"{bend} to the {side} while walking"),
        ("walk", f"in a wide arc to the {side}"), ("walk", f"on a path curving {side}"),
    ]  # fmt: skip
    return [_with(_pick(rng, options), _pick(rng, _PACE[p["pace"]]))]


def _zigzag(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return [
            _pick(
                rng,
                [("walk", "in a zigzag"), ("zigzag", "forward"), ("walk", "in a zig-zag pattern"),
                 ("walk", "forward, zigzagging"), ("move", "forward in a zigzag line")],
            )
        ]  # fmt: skip
    first = p["first"]
    options = [
        ("walk", f"in a zigzag, first to the {first}"), ("zigzag", f"forward, starting to the {first}"),
        ("walk", f"in a zig-zag line, heading {first} first"),
        ("walk", f"zigzagging forward and changing direction {_times(p['legs'] - 1)}"),
        ("zigzag", f"{_pick(rng, _PACE[p['pace']])} across the floor"),
    ]  # fmt: skip
    return [_pick(rng, options)]


def _walk_diagonal(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return [_pick(rng, [("walk", "diagonally"), ("walk", "at an angle"), ("walk", "diagonally forward")])]
    side = p["side"]
    options = [
        ("walk", f"diagonally forward to the {side}"), ("walk", f"forward and to the {side} at an angle"),
        ("head", f"diagonally to the {side}"), ("walk", f"diagonally {side}"),
        ("walk", f"diagonally toward the front {side}"), ("move", f"diagonally forward and {side}"),
    ]  # fmt: skip
    return [_with(_pick(rng, options), _pick(rng, _PACE[p["pace"]]))]


def _walk_backward_curve(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return [
            _pick(
                rng,
                [("walk", "backward in a curve"), ("walk", "backwards along a curved path"), ("back", "up in an arc"),
                 ("walk", "backward while turning")],
            )
        ]  # fmt: skip
    side, drift = p["side"], p["drift"]
    options = [
        ("walk", f"backward while turning to the {side}"), ("walk", f"backwards, drifting to the {drift}"),
        ("back", f"up in a curve toward the {drift}"), ("walk", f"backward in an arc, turning {side}"),
        ("walk", f"backwards, curving toward the {drift}"),
    ]  # fmt: skip
    slow = ("slowly", "carefully") if p["pace"] == "slow" else ("", "steadily")
    return [_with(_pick(rng, options), _pick(rng, slow))]


def _stop_and_go(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    pace = _pick(rng, _PACE[p["pace"]]) if detail else ""
    options = [
        [("walk", f"forward {pace}".strip()), ("stop", "before walking on")],
        [("walk", "a few steps"), ("pause", "for a moment before walking on")],
        [("walk", "forward"), ("stop", "briefly before continuing forward")],
        [("walk", "forward"), ("come", "to a brief stop before setting off again")],
        [("walk", pace), ("stop", "once before starting again")],
        [("walk", "ahead"), ("stop", ""), ("continue", "walking")],
    ]
    if detail:
        seconds = "a second" if p["pause"] < 1.3 else "a couple of seconds"
        options.append([("walk", "forward"), ("stop", f"for {seconds} before walking again")])
    return _pick(rng, options)


def _walk_stop(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    pace = _pick(rng, _PACE[p["pace"]]) if detail else ""
    options = [
        [("walk", f"forward {pace}".strip()), ("stop", "")],
        [("walk", f"a few steps {pace}".strip()), ("come", "to a stop")],
        [("walk", f"ahead {pace}".strip()), ("halt", "")],
        [("walk", "forward"), ("stop", "walking")],
        [("walk", "forward"), ("stop", ""), ("stand", "still")],
        [("walk", f"{pace}".strip()), ("come", "to a halt")],
    ]
    if detail:
        options.append([("walk", "forward"), ("stop", ""), ("stay", "still for a moment")])
    return _pick(rng, options)


def _start_walking(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    pace = _pick(rng, _PACE[p["pace"]]) if detail else ""
    options = [
        [("stand", "still"), ("start", f"to walk forward {pace}".strip())],
        [("wait", "a moment"), ("begin", f"to walk {pace}".strip())],
        [("stand", "in place"), ("set", f"off walking {pace}".strip())],
        [("stand", "for a while"), ("start", "walking")],
        [("start", f"to walk forward {pace} after standing still".strip())],
    ]
    if detail:
        options.append([("stand", "still for a few seconds"), ("start", "to walk ahead")])
    return _pick(rng, options)


def _walk_sideways(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return [_pick(rng, [("walk", "sideways"), ("move", "sideways"), ("sidestep", ""), ("step", "to the side")])]
    side = p["side"]
    adverb = {
        "slow": ("slowly", "at a slow pace", "carefully"),
        "normal": ("", "steadily", "at a normal pace"),
        "fast": ("quickly", "fast", "briskly", "rapidly"),
    }[p["pace"]]
    adv = _pick(rng, adverb)
    options = [
        ("walk", f"sideways to the {side} {adv}"), ("step", f"sideways to the {side} {adv}"),
        ("sidestep", f"{adv} to the {side}"), ("move", f"{adv} to the {side}, stepping sideways"),
        ("walk", f"{adv} to the {side} side, still facing forward"),
        ("step", f"to the {side} side {adv}, bringing the feet together after each step"),
    ]  # fmt: skip
    clause = _pick(rng, options)
    return [(clause[0], " ".join(clause[1].split()))]


def _spin(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    side, angle = p["side"], p["angle"]
    if not detail:
        if angle == 270:
            return [_pick(rng, [("turn", "most of the way around"), ("turn", "three quarters around")])]
        if angle == 720:
            return [_pick(rng, [("spin", "around twice"), ("turn", "around two times")])]
        return [
            _pick(
                rng,
                [("spin", "around"), ("turn", "in a full circle"), ("spin", "in place"),
                 ("turn", "all the way around"), ("do", "a full turn")],
            )
        ]  # fmt: skip
    if angle == 270:
        options = [("turn", f"three quarters of the way around to the {side}"), ("turn", f"270 degrees to the {side}")]
    elif angle == 720:
        options = [
            ("spin", f"around twice to the {side}"), ("turn", f"two full circles to the {side}"),
            ("turn", f"720 degrees {_clock(side)}"),
        ]  # fmt: skip
    else:
        options = [
            ("spin", f"around to the {side}"), ("turn", f"a full circle to the {side}"),
            ("turn", f"360 degrees to the {side}"), ("spin", f"{_clock(side)} in place"),
            ("spin", f"in a full circle, turning {side}"), ("rotate", f"all the way around to the {side}"),
        ]  # fmt: skip
    adverb = ("quickly", "fast", "rapidly") if p["pace"] == "quick" else ("slowly", "carefully")
    return [_with(_pick(rng, options), _pick(rng, adverb))]


# ------------------------------------------------------------------------------------- legwork
def _jog_in_place(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    options = [("jog", "in place"), ("jog", "on the spot"), ("jog", "in place without moving forward"),
               ("run", "in place, jogging lightly"), ("jog", "on the spot with the arms bent")]  # fmt: skip
    if detail:
        options += [("jog", f"in place for {_number(p['steps'])} steps"), ("do", "some light jogging on the spot")]
    return [_pick(rng, options)]


def _march_in_place(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    high = p["knees"] == "high"
    options = [("march", "in place"), ("march", "on the spot"), ("march", "in place, swinging the arms")]
    if detail and high:
        options += [("march", "in place with high knees"), ("march", "on the spot, lifting the knees high"),
                    ("do", "high knees in place"), ("lift", "the knees high, marching in place")]  # fmt: skip
    elif detail:
        options += [("march", f"in place for {_number(p['steps'])} steps"), ("march", "in place at an easy pace")]
    return [_pick(rng, options)]


def _stairs_in_place(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    options = [
        ("climb", "imaginary stairs"), ("step", "up and down in place as if climbing stairs"),
        ("pretend", "to climb stairs"), ("walk", "in place as if going up stairs"),
        ("climb", "invisible stairs on the spot"), ("move", "as if climbing a staircase, staying in place"),
    ]  # fmt: skip
    if detail:
        options.append(("climb", f"{_number(p['steps'])} imaginary stairs"))
    return [_pick(rng, options)]


def _skip(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    options = [("skip", "forward"), ("skip", ""), ("skip", "ahead"), ("skip", "along happily")]
    if detail:
        options += [("skip", f"forward {_number(p['count'])} times"), ("skip", "forward, swinging the arms"),
                    ("skip", "ahead with a hop on each step")]  # fmt: skip
    return [_pick(rng, options)]


def _jumping_jacks(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    count = p["count"]
    if not detail:
        return [_pick(rng, [("do", "jumping jacks"), ("do", "some jumping jacks"), ("perform", "jumping jacks"),
                            ("do", "star jumps")])]  # fmt: skip
    one = "jumping jack" if count == 1 else "jumping jacks"
    return [
        _pick(
            rng,
            [("do", f"{_number(count)} {one}"), ("perform", f"{_number(count)} {one}"),
             ("do", f"jumping jacks, {_number(count)} in a row"),
             ("do", f"{_number(count)} {one}, arms going up over the head")],
        )
    ]  # fmt: skip


def _jump_side(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return [_pick(rng, [("jump", "to the side"), ("jump", "sideways"), ("leap", "sideways")])]
    side, count = p["side"], p["count"]
    options = [("jump", f"to the {side}"), ("jump", f"sideways to the {side}"), ("leap", f"to the {side} side"),
               ("jump", f"to the {side} with both feet")]  # fmt: skip
    if count > 1:
        options += [
            ("jump", f"sideways to the {side} {_times(count)}"),
            ("do", f"{_number(count)} jumps to the {side}"),
        ]
    return [_pick(rng, options)]


def _jump_turn(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    side, angle, count = p["side"], p["angle"], p["count"]
    if not detail:
        if angle == 180:
            return [_pick(rng, [("jump", "and turns around"), ("jump", "around"), ("do", "a jump turn")])]
        return [_pick(rng, [("jump", "and turns"), ("do", "a jumping quarter turn"), ("jump", "and turns in the air")])]
    what = "half turn" if angle == 180 else "quarter turn"
    options = [
        ("jump", f"and turns {angle} degrees to the {side}"), ("do", f"a jumping {what} to the {side}"),
        ("jump", f"into a {what} to the {side}"), ("jump", f"and spins {_clock(side)} in the air"),
    ]  # fmt: skip
    if angle == 180:
        options.append(("jump", f"and turns around to the {side}, landing facing back"))
    if count > 1:
        options.append(("jump", f"and turns to the {side} {_times(count)}"))
    return [_pick(rng, options)]


def _lunge(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    leg, count = p["leg"], p["count"]
    if not detail:
        return [_pick(rng, [("lunge", "forward"), ("do", "a lunge"), ("step", "forward into a lunge")])]
    options = [("lunge", f"forward with the {leg} leg"), ("step", f"forward into a lunge on the {leg} leg"),
               ("do", f"a forward lunge with the {leg} leg"), ("lunge", f"forward on the {leg} foot")]  # fmt: skip
    if count > 1:
        options += [
            ("do", f"{_number(count)} lunges with the {leg} leg"),
            ("lunge", f"{_times(count)} with the {leg} leg"),
        ]
    return [_pick(rng, options)]


def _balance(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    leg = p["leg"]
    free = "right" if leg == "left" else "left"
    if not detail:
        return [_pick(rng, [("balance", "on one leg"), ("stand", "on one leg"), ("balance", "on one foot")])]
    arms = ", arms out to the sides" if p["arms"] == "out" else ""
    lifted = f"the {free} knee" if p["pose"] == "knee" else f"the {free} foot behind"
    options = [
        ("balance", f"on the {leg} leg{arms}"), ("stand", f"on the {leg} leg{arms}"),
        ("lift", f"{lifted} and balances on the {leg} leg"),
        ("balance", f"on the {leg} foot for a few seconds"), ("stand", f"on one leg, the {leg} one{arms}"),
    ]  # fmt: skip
    return [_pick(rng, options)]


def _stumble(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    direction = p["direction"]
    options = [[("stumble", direction)], [("stumble", ""), ("recover", "")], [("trip", ""), ("catch", "their balance")],
               [("stumble", f"{direction} and catches their balance")],
               [("lose", "balance for a moment"), ("recover", "")]]  # fmt: skip
    if detail:
        options += [
            [("stumble", f"{direction} a few steps"), ("regain", "balance")],
            [("trip", f"and staggers {direction}"), ("recover", "")],
        ]
    return _pick(rng, options)


def _crouch_walk(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    options = [("walk", "forward crouched low"), ("crouch", "and walks forward"), ("walk", "in a crouch"),
               ("sneak", "forward in a low crouch"), ("move", "forward while crouching"),
               ("walk", "hunched over with bent knees")]  # fmt: skip
    if detail and p["pace"] == "slow":
        options += [("crouch", "low and creeps slowly forward"), ("walk", "slowly, crouched down low")]
    elif detail:
        options += [("walk", "forward in a crouched position"), ("crouch", "down and walks a few steps")]
    return [_pick(rng, options)]


# ------------------------------------------------------------------------------------- floor work
def _sit_floor(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return _pick(rng, [[("sit", "down on the floor"), ("get", "back up")],
                           [("sit", "on the ground"), ("stand", "up")],
                           [("sit", "down on the floor")]])  # fmt: skip
    how = "cross-legged" if p["legs"] == "crossed" else "with the legs stretched out"
    return _pick(
        rng,
        [[("sit", f"down on the floor {how}"), ("stand", "up again")], [("sit", f"{how} on the ground"), ("get", "up")],
         [("lower", f"to the floor and sits {how}"), ("stand", "back up")],
         [("sit", f"on the floor {how} for a while"), ("rise", "to the feet")]],
    )  # fmt: skip


def _lie_down(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return _pick(rng, [[("lie", "down"), ("get", "back up")], [("lie", "down on the floor")],
                           [("lie", "on the back"), ("stand", "up")]])  # fmt: skip
    return _pick(
        rng,
        [[("sit", "down and lies on the back"), ("get", "up again")],
         [("lie", "down flat on the back"), ("sit", "up and stands")],
         [("get", "down on the floor, lying on the back"), ("stand", "back up")],
         [("lie", "down on the ground for a moment"), ("get", "back to the feet")]],
    )  # fmt: skip


def _crawl(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
    if not detail:
        return _pick(rng, [[("crawl", "forward")], [("crawl", "on hands and knees")], [("get", "down and crawls")],
                           [("crawl", "on all fours")]])  # fmt: skip
    return _pick(
        rng,
        [[("get", "down on all fours"), ("crawl", "forward")],
         [("crawl", "forward on hands and knees"), ("stand", "up")],
         [("drop", "to the hands and knees"), ("crawl", "a short way forward")],
         [("kneel", "down"), ("crawl", "forward on all fours before standing up")],
         [("crawl", f"about {p['distance']:.1f} meters on hands and knees")]],
    )  # fmt: skip


PHRASES: dict[str, Callable[[dict, np.random.Generator, bool], Phrase]] = {
    "walk_circle": _walk_circle, "walk_curve": _walk_curve, "zigzag": _zigzag, "walk_diagonal": _walk_diagonal,
    "stop_and_go": _stop_and_go, "walk_stop": _walk_stop, "start_walking": _start_walking,
    "walk_sideways": _walk_sideways, "walk_backward_curve": _walk_backward_curve, "spin": _spin,
    "jog_in_place": _jog_in_place, "march_in_place": _march_in_place, "stairs_in_place": _stairs_in_place,
    "skip": _skip, "jumping_jacks": _jumping_jacks, "jump_side": _jump_side, "jump_turn": _jump_turn,
    "lunge": _lunge, "balance": _balance, "stumble": _stumble, "crouch_walk": _crouch_walk,
    "sit_floor": _sit_floor, "lie_down": _lie_down, "crawl": _crawl,
}  # fmt: skip


def _tidy(phrase: Callable[[dict, np.random.Generator, bool], Phrase]) -> Callable:
    """A phrase function whose clauses carry no doubled or trailing spaces (left by empty adverbs)."""

    def tidied(p: dict, rng: np.random.Generator, detail: bool) -> Phrase:
        return [(verb, " ".join(rest.split())) for verb, rest in phrase(p, rng, detail)]

    return tidied


def register(verbs: dict, keywords: dict, phrases: dict) -> None:
    """Add this module's verbs, family keywords and phrase functions to captions.py's tables."""
    for verb, forms in VERBS.items():
        verbs.setdefault(verb, forms)
    keywords.update(KEYWORDS)
    phrases.update({family: _tidy(phrase) for family, phrase in PHRASES.items()})
