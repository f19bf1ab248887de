"""Matching referring expressions in (noisy) ASR text against candidate labels.

Labels come in two styles and the matcher reads both:

* **Named** labels, from a detector or a simulator: ``"red cup"``, ``"toy car"``, person names
  (``"carol"``). A label's head noun (its last word) counts double: "cup" alone names the red
  cup, "red" alone does not.
* **Descriptive** labels, from perception's depth segmenter and clothing colour:
  ``"small red object"``, ``"medium blue object"``, ``"person in orange"``. The segmenter cannot
  name things, so the noun people say ("the red *ball*") tells nothing; the colour must be heard
  (it weighs two thirds) and the size word counts when heard (a contradicting size word,
  "the big red one" for a small object, costs its third). A person in orange is referred to
  by the colour in a clothing phrase ("the one in orange", "the guy in the orange shirt").

ASR makes word errors, so a label word matches a heard word when they are equal up to
synonyms (``little`` = ``small``, ``gray`` = ``grey``), homophones of colour words (``read`` for
``red``), or close in spelling: ``difflib`` ratio at or above a threshold, one substituted
letter at most for three-letter words, one substituted vowel for longer words ("bawl" for
"bowl"). A word matched only approximately counts for FUZZY_WEIGHT of an exact one, so a
near-miss alone ("plan" for "plant") does not name a two-word label.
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
VOWELS = frozenset("aeiou")

# colour words perception's colour namer can produce, and what people (and ASR) say for them
COLOURS = frozenset("red orange yellow green cyan blue purple pink black white grey brown gold silver beige".split())
COLOUR_ALIASES = {
    "gray": "grey",
    "violet": "purple",
    "lilac": "purple",
    "navy": "blue",
    "turquoise": "cyan",
    "golden": "gold",
    "crimson": "red",
    "scarlet": "red",
    "read": "red",
    "blew": "blue",
    "wight": "white",
    "grean": "green",
}
SIZE_WORDS = {
    "small": "small",
    "little": "small",
    "tiny": "small",
    "mini": "small",
    "smaller": "small",
    "smallest": "small",
    "medium": "medium",
    "middle": "medium",
    "mid": "medium",
    "large": "large",
    "big": "large",
    "huge": "large",
    "giant": "large",
    "bigger": "large",
    "biggest": "large",
    "larger": "large",
    "largest": "large",
}
GENERIC_NOUNS = frozenset("object objects thing things item items".split())
PERSON_NOUNS = frozenset("person man woman guy lady girl boy one someone somebody fellow".split())
CLOTHES = frozenset("shirt tshirt t jacket top sweater jumper dress coat hoodie suit clothes blouse vest".split())
CLOTHING_MARKERS = frozenset("in wearing dressed with".split())
# utterances made only of these are back-channels: they do not take the turn
BACKCHANNELS = frozenset(
    "oh ah aha hmm hm mm mhm mmm uh um huh wow whoa yeah yep yes ok okay right interesting really sure cool "
    "nice oops uhhuh".split()
)
# words that make an utterance point at something in view ("look at that", "over there")
DEICTIC_WORDS = frozenset("look there here".split())
DEICTIC_PAIRS = frozenset({("this", "one"), ("that", "one"), ("see", "this"), ("see", "that")})


def tokens(text: str) -> list[str]:
    """Lower-case words of a text (punctuation dropped)."""
    return _WORD.findall(text.lower())


def canonical(word: str) -> str:
    """A word with colour and size synonyms mapped to one spelling ("gray" -> "grey", "big" -> "large")."""
    word = COLOUR_ALIASES.get(word, word)
    return SIZE_WORDS.get(word, word)


def similar(a: str, b: str, threshold: float = 0.8) -> bool:
    """Whether two words are the same word up to ASR spelling noise."""
    if a == b or canonical(a) == canonical(b):
        return True
    if min(len(a), len(b)) <= 3:  # short words: one substituted letter at most ("cap" for "cup")
        return len(a) == len(b) == 3 and sum(x != y for x, y in zip(a, b)) == 1
    if len(a) == len(b) and a[0] == b[0]:  # one vowel heard as another ("bawl" for "bowl")
        diff = [(x, y) for x, y in zip(a, b) if x != y]
        if len(diff) == 1 and diff[0][0] in VOWELS and diff[0][1] in VOWELS:
            return True
    return SequenceMatcher(None, a, b).ratio() >= threshold


def _best_position(word: str, heard: list[str], threshold: float) -> tuple[int, float] | None:
    """Where ``word`` was heard (exact match, synonyms included, first) and the weight of that match."""
    target = canonical(word)
    exact = next((i for i, h in enumerate(heard) if canonical(h) == target), None)
    if exact is not None:
        return exact, 1.0
    near = next((i for i, h in enumerate(heard) if similar(word, h, threshold)), None)
    return (near, FUZZY_WEIGHT) if near is not None else None


@dataclass(frozen=True)
class LabelMatch:
    score: float  # weighted fraction of the label's words that were heard, 0..1
    positions: tuple[int, ...]  # where in ``heard`` the matched words are


@dataclass(frozen=True)
class LabelParts:
    """A label split into what can be heard of it."""

    words: tuple[str, ...]  # content words, stopwords dropped
    colours: tuple[str, ...]  # canonical colour words
    size: str | None  # small | medium | large
    descriptive: bool  # a colour-and-size description ("small red object", "person in orange")


def parse_label(label: str) -> LabelParts:
    words = tuple(w for w in tokens(label) if w not in STOPWORDS)
    colours = tuple(canonical(w) for w in words if canonical(w) in COLOURS)
    size = next((SIZE_WORDS[w] for w in words if w in SIZE_WORDS), None)
    descriptive = not words or words[-1] in GENERIC_NOUNS or words[0] == "person"
    return LabelParts(words, colours, size, descriptive)


def is_person_description(label: str) -> bool:
    """Whether a person label is a description ("person", "person in orange"), not a name."""
    words = tokens(label)
    return not words or words[0] == "person"


def _named_match(words: tuple[str, ...], heard: list[str], threshold: float) -> LabelMatch:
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


def _descriptive_match(parts: LabelParts, heard: list[str], threshold: float) -> LabelMatch:
    """Colour weighs 2, size 1 (not heard: half credit; a contradicting size word: none)."""
    if not parts.colours:
        return LabelMatch(0.0, ())  # "object" or "small object": nothing in speech can single it out
    found = _best_position(parts.colours[0], heard, threshold)
    if found is None:
        return LabelMatch(0.0, ())
    positions = [found[0]]
    size_credit = 0.5
    heard_sizes = [(i, SIZE_WORDS[h]) for i, h in enumerate(heard) if h in SIZE_WORDS]
    if parts.size is not None and heard_sizes:
        same = [i for i, s in heard_sizes if s == parts.size]
        size_credit = 1.0 if same else 0.0
        positions += same[:1]
    return LabelMatch((2.0 * found[1] + size_credit) / 3.0, tuple(positions))


def match_label(label: str, heard: list[str], threshold: float = 0.8) -> LabelMatch:
    """How well ``heard`` names an object ``label``, 0..1 (named or descriptive, see the module)."""
    parts = parse_label(label)
    if not parts.words:
        return LabelMatch(0.0, ())
    if parts.descriptive:
        return _descriptive_match(parts, heard, threshold)
    return _named_match(parts.words, heard, threshold)


def names_person(name: str, heard: list[str], threshold: float = 0.8) -> int | None:
    """Position of a deictic mention of a person in ``heard``, or None.

    A name is a reference when one of NAME_MARKERS stands within the three words before it
    ("this is Carol"); a name that opens an utterance without such a word is taken as a
    vocative, not a reference. A description "person in <colour>" is referred to by the colour
    in a clothing phrase: "in"/"wearing" or a person noun within three words before it, or a
    garment right after it ("the one in orange", "the orange shirt").
    """
    if is_person_description(name):
        return _names_clothing(parse_label(name), heard)
    target = tokens(name)
    if not target:
        return None
    for i, word in enumerate(heard):
        if similar(target[0], word, threshold) and any(w in NAME_MARKERS for w in heard[max(0, i - 3) : i]):
            return i
    return None


def _names_clothing(parts: LabelParts, heard: list[str]) -> int | None:
    if not parts.colours:
        return None
    for i, word in enumerate(heard):
        if canonical(word) != parts.colours[0]:
            continue
        before, after = heard[max(0, i - 3) : i], heard[i + 1 : i + 3]
        if any(w in CLOTHING_MARKERS or w in PERSON_NOUNS for w in before) or any(w in CLOTHES for w in after):
            return i
    return None


def is_backchannel(words: list[str]) -> bool:
    """An utterance of back-channel words only ("oh", "hmm", "wow"): a listener's signal, not a turn."""
    return bool(words) and len(words) <= 3 and all(w in BACKCHANNELS for w in words)


def is_deictic(words: list[str]) -> bool:
    """Words that point at something in view without naming it ("look at that", "over there")."""
    return any(w in DEICTIC_WORDS for w in words) or any(p in DEICTIC_PAIRS for p in zip(words, words[1:]))
