"""The words the caption modules share: clauses and phrases, counts in words, a random choice, a head
clause joined to its details (captions, captions_arms)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# A verb phrase as (verb, rest) clauses, so that a template can use either the third person or the gerund.
Clause = tuple[str, str]
Phrase = list[Clause]
_NUMBERS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven",
            "twelve", "thirteen", "fourteen", "fifteen", "sixteen")  # fmt: skip


def pick(rng: np.random.Generator, options: Sequence):
    """One of options, drawn by rng."""
    return options[int(rng.integers(len(options)))]


def number_word(n: int) -> str:
    """English word for a small count."""
    return _NUMBERS[n] if 0 <= n < len(_NUMBERS) else str(n)


def count_times(n: int) -> str:
    """once, twice, three times ..."""
    return {1: "once", 2: "twice"}.get(n, f"{number_word(n)} times")


def join(head: Clause, extra: list[Clause]) -> Phrase:
    """A head clause with optional trailing detail: verb-less details attach to it, others follow."""
    verb, rest = head
    phrase: Phrase = [(verb, rest)]
    for extra_verb, extra_rest in extra:
        if extra_verb:
            phrase.append((extra_verb, extra_rest))
        else:
            verb, rest = phrase[-1]
            phrase[-1] = (verb, f"{rest} {extra_rest}".strip())
    return phrase
