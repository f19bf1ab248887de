"""Matching referring expressions in (noisy) ASR text against object labels and person names.

ASR makes word errors, so a label word matches a heard word when they are equal or close in
spelling (``difflib`` ratio at or above a threshold, one substituted letter at most for
three-letter words). A label's head noun (its last word) counts double: "cup" alone names the red cup,
"red" alone does not. A word matched only approximately counts for FUZZY_WEIGHT of an exact one,
so a near-miss alone ("plan" for "plant") does not name a two-word label.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from difflib import SequenceMatcher

_WORD = re.compile(r"[a-z0-9']+")
FUZZY_WEIGHT = 0.75
STOPWORDS = frozenset("a an the of to and or my your his her their its this that these those on in at".split())
# words before a name that make it a deictic reference ("this is Carol"), not a vocative ("Carol, ...")
NAME_MARKERS = frozenset(
    "this is meet hello hi welcome introduce friend colleague look see there here with to at".split()
)


def tokens(text: str) -> list[str]:
    """Lower-case words of a text (punctuation dropped)."""
    return _WORD.findall(text.lower())


def similar(a: str, b: str, threshold: float = 0.8) -> bool:
    """Whether two words are the same word up to ASR spelling noise."""
    if a == b:
        return True
    if min(len(a), len(b)) <= 3:  # short words: one substituted letter at most ("cap" for "cup")
        return len(a) == len(b) == 3 and sum(x != y for x, y in zip(a, b)) == 1
    return SequenceMatcher(None, a, b).ratio() >= threshold


def _best_position(word: str, heard: list[str], threshold: float) -> tuple[int, float] | None:
    """Where ``word`` was heard (exact match first) and the weight of that match."""
    exact = next((i for i, h in enumerate(heard) if h == word), None)
    if exact is not None:
        return exact, 1.0
    near = next((i for i, h in enumerate(heard) if similar(word, h, threshold)), None)
    return (near, FUZZY_WEIGHT) if near is not None else None


@dataclass(frozen=True)
class LabelMatch:
    score: float  # weighted fraction of the label's words that were heard, 0..1
    positions: tuple[int, ...]  # where in ``heard`` the matched words are


def match_label(label: str, heard: list[str], threshold: float = 0.8) -> LabelMatch:
    """How well ``heard`` names ``label`` (head noun weight 2, modifiers weight 1)."""
    words = [w for w in tokens(label) if w not in STOPWORDS]
    if not words:
        return LabelMatch(0.0, ())
    total = matched = 0.0
    positions = []
    for i, word in enumerate(words):
        weight = 2.0 if i == len(words) - 1 else 1.0
        total += weight
        found = _best_position(word, heard, threshold)
        if found is not None:
            matched += weight * found[1]
            positions.append(found[0])
    return LabelMatch(matched / total, tuple(positions))


def names_person(name: str, heard: list[str], threshold: float = 0.8) -> int | None:
    """Position of a deictic mention of ``name`` in ``heard`` ("this is Carol"), or None.

    A name is a reference when one of NAME_MARKERS stands within the three words before it;
    a name that opens an utterance without such a word is taken as a vocative, not a reference.
    """
    target = tokens(name)
    if not target:
        return None
    for i, word in enumerate(heard):
        if similar(target[0], word, threshold) and any(w in NAME_MARKERS for w in heard[max(0, i - 3):i]):
            return i
    return None
