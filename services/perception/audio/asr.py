"""Speech recognition backends behind one protocol, chosen by name from a registry.

* ``pocketsphinx`` (default, embedded): the English acoustic model, dictionary and general
  language model ship inside the wheel. Given a ``vocabulary`` (the scene's object labels,
  people's names) it also builds, on the fly, a *scene* language model: a bigram model of
  that vocabulary, a fixed list of common words of the gaze-shift setting and sentence
  templates ("look at the red cup", "hello alice", ...). The scene model alone forces speech
  far outside the setting onto scene words; the *combined* model mixes it with general
  English (the general model's most frequent words as a unigram background), so words
  outside the scene compete with the scene words instead of being replaced by them.
  ``open_stream`` with ``language_model="combined"`` (the default) decodes each stretch with
  the general model and with the combined one and takes the general model's words, except
  where the combined one heard a scene word (``MergedStream``).
  A JSGF word loop was tried first: as accurate, but 20-40x slower than real time.
* ``whisper``: faster-whisper with a CTranslate2 Whisper model directory the user provides
  (``model_dir``); the vocabulary becomes the initial prompt.

Before recognition a stream may pass its audio through a Wiener noise suppressor whose noise
spectrum comes from the non-voiced audio before the segment (``denoise.py``).
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
import os
import re
import tempfile
import threading
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Protocol

import numpy as np

from common.audio import BUS_RATE, resample
from common.errors import ConfigError, RejectedInput
from common.optional import require
from services.perception.audio.decoder_process import DecoderHost

log = logging.getLogger(__name__)

# Words a person says to or near a robot head in a gaze-shift scene; every scene LM holds them.
COMMON_WORDS = tuple(
    """a an the this that these those here there please robot hello hi hey me you can see is are
    on it my your what where and to at of in with do could would will i we he she they him her them
    his its our come go give take pass bring put point show find watch turn over left right front behind
    near next yes no okay thanks thank good morning now just look looking one two big small little
    red green blue yellow orange purple pink white black brown grey gray cup book bottle ball box
    table phone glass mug""".split()
)
# Everyday things people name at a table: the 80 COCO object categories (a standard list of
# common objects) plus a few small tabletop things. The scene LM always holds them, so a
# scene whose objects are known only by colour and size still decodes "banana" or "remote".
HOUSEHOLD_OBJECTS = tuple(
    """person, bicycle, car, motorcycle, airplane, bus, train, truck, boat, traffic light, fire hydrant,
    stop sign, parking meter, bench, bird, cat, dog, horse, sheep, cow, elephant, bear, zebra, giraffe,
    backpack, umbrella, handbag, tie, suitcase, frisbee, skis, snowboard, sports ball, kite, baseball bat,
    baseball glove, skateboard, surfboard, tennis racket, bottle, wine glass, cup, fork, knife, spoon, bowl,
    banana, apple, sandwich, orange, broccoli, carrot, hot dog, pizza, donut, cake, chair, couch,
    potted plant, bed, dining table, toilet, tv, laptop, mouse, remote, keyboard, cell phone, microwave,
    oven, toaster, sink, refrigerator, book, clock, vase, scissors, teddy bear, hair drier, toothbrush,
    lamp, pen, pencil, plate, mug, notebook, box, block, cube, toy, keys, wallet, paper, tablet, camera,
    glasses, ball, phone, glass""".split(",")
)
HOUSEHOLD_OBJECTS = tuple(" ".join(item.split()) for item in HOUSEHOLD_OBJECTS)
SIZE_WORDS = ("small", "medium", "large", "little", "big", "tall", "short")
# The things and their colours and sizes among COMMON_WORDS: scene words in any scene.
SCENE_COMMON_WORDS = (
    *"red green blue yellow orange purple pink white black brown grey gray".split(),
    *"cup book bottle ball box table phone glass mug".split(),
    *SIZE_WORDS,
)
# Words that never count as scene words when the combined model's words are merged into the
# general model's: articles, pronouns, prepositions, conjunctions and auxiliaries.
FUNCTION_WORDS = frozenset(
    """a an the this that these those here there it its i me my you your he him his she her we our they
    them their is are was were be been am do does did have has had can could would will shall should may
    might must of to in on at by for from with as and or but not no so if then than what where who which
    how when why up down out over""".split()
)
FILLERS = frozenset({"<s>", "</s>", "<sil>", "[noise]", "<unk>"})
Word = tuple[str, float, float]  # (word, start_s, end_s) from the start of a stream
_WORD = re.compile(r"[a-z']+")


class SpeechRecognizer(Protocol):
    """Transcribes mono int16 samples to lower-case text ('' when nothing was recognised)."""

    name: str

    def transcribe(self, pcm: np.ndarray, sample_rate: int, vocabulary: list[str] | None = None) -> str: ...


class RecognitionStream(Protocol):
    """Incremental recognition of one stretch of audio (16 kHz int16, fed in order)."""

    def feed(self, pcm: np.ndarray) -> None: ...

    def words(self) -> list[Word]:
        """The words recognised so far (best path; later audio may still change the last ones)."""
        ...

    def finish(self) -> list[Word]:
        """End the stretch; the final words."""
        ...


def unsearched_s(stream: RecognitionStream) -> float:
    """Seconds of audio fed to ``stream`` and not searched yet (``finish`` searches them all;
    0 for a stream that searches as it is fed)."""
    return float(getattr(stream, "unsearched_s", 0.0))


class BufferedStream:
    """A stream for recognisers that only transcribe whole utterances: words come at ``finish``,
    as one item spanning the stretch."""

    def __init__(self, recognizer: SpeechRecognizer, vocabulary: list[str] | None = None):
        self.recognizer, self.vocabulary = recognizer, vocabulary
        self.parts: list[np.ndarray] = []
        self.unsearched_s = 0.0  # all of it: transcribed at ``finish``

    def feed(self, pcm: np.ndarray) -> None:
        self.parts.append(np.asarray(pcm, dtype=np.int16))
        self.unsearched_s += len(pcm) / BUS_RATE

    def words(self) -> list[Word]:
        return []

    def finish(self) -> list[Word]:
        pcm = np.concatenate(self.parts) if self.parts else np.zeros(0, np.int16)
        text = self.recognizer.transcribe(pcm, BUS_RATE, self.vocabulary)
        return [(text, 0.0, len(pcm) / BUS_RATE)] if text else []


class MergedStream:
    """Two streams on the same audio, one with the general LM and one with the combined LM
    (scene + general English); their words are merged (``merge_words``): the general
    model's, except where the combined model heard a scene word with a posterior of at
    least ``min_posterior`` that the general model did not: it replaces the general words
    it overlaps in time.

    Measured on real read speech (docs/perception.md, "Speech recognition"): out-of-domain
    speech keeps about the general model's word error, and more scene words come through
    in noise.
    """

    def __init__(
        self, general: RecognitionStream, combined: RecognitionStream, scene: Iterable[str], min_posterior: float = 0.3
    ):
        self.streams = (general, combined)
        self.scene = frozenset(scene) - FUNCTION_WORDS
        self.min_posterior = min_posterior

    def feed(self, pcm: np.ndarray) -> None:
        for st in self.streams:
            st.feed(pcm)

    @property
    def unsearched_s(self) -> float:
        return max(unsearched_s(st) for st in self.streams)

    def _merge(self, general: list, combined: list) -> list[Word]:
        return [w[:3] for w in merge_words(general, combined, self.scene, self.min_posterior)]

    def words(self) -> list[Word]:
        general, combined = (st.scored_words() for st in self.streams)  # type: ignore[attr-defined]
        return self._merge(general, combined)

    def finish(self) -> list[Word]:
        general_stream, combined_stream = self.streams
        try:
            general_stream.finish()
        finally:  # the other decoder's utterance is ended even when the first fails
            combined_stream.finish()
        general, combined = (st.scored_words() for st in self.streams)  # type: ignore[attr-defined]
        return self._merge(general, combined)


def merge_words(
    general: list[tuple[str, float, float, float]],
    combined: list[tuple[str, float, float, float]],
    scene: Iterable[str],
    min_posterior: float = 0.3,
) -> list[tuple[str, float, float, float]]:
    """The general hypothesis with the combined one's scene words put in: a scene word
    (in ``scene``) with a posterior of at least ``min_posterior`` that no general word
    overlapping it (by half the shorter of the two) already is replaces those general words,
    or goes in between them when none overlaps."""
    scene = set(scene)
    out = list(general)
    for word, a, b, p in combined:
        if word not in scene or p < min_posterior:
            continue
        hit = [i for i, (_, ga, gb, _) in enumerate(out) if min(b, gb) - max(a, ga) > 0.5 * min(b - a, gb - ga)]
        if any(out[i][0] == word for i in hit):
            continue
        for i in reversed(hit):
            out.pop(i)
        out.append((word, a, b, p))
        out.sort(key=lambda w: w[1])
    return out


class DenoisedStream:
    """A stream whose audio first goes through a ``denoise.NoiseSuppressor`` (word times are
    unchanged: the suppressor only delays its output by at most 16 ms, flushed at the end)."""

    def __init__(self, stream: RecognitionStream, suppressor):
        self.stream, self.suppressor = stream, suppressor

    def feed(self, pcm: np.ndarray) -> None:
        out = self.suppressor.process(_check_pcm(np.asarray(pcm)))
        if len(out):
            self.stream.feed(out)

    def words(self) -> list[Word]:
        return self.stream.words()

    @property
    def unsearched_s(self) -> float:
        return unsearched_s(self.stream)

    def finish(self) -> list[Word]:
        try:
            rest = self.suppressor.flush()
            if len(rest):
                self.stream.feed(rest)
        except Exception:
            self.stream.finish()  # the utterance is ended whatever the rest did
            raise
        return self.stream.finish()


LANGUAGE_MODELS = ("combined", "both", "scene", "general")


def open_stream(
    recognizer: SpeechRecognizer,
    vocabulary: list[str] | None = None,
    language_model: str = "combined",
    noise: np.ndarray | None = None,
    denoise_floor: float = 0.1,
    min_posterior: float = 0.3,
    scene: Iterable[str] | None = None,
) -> RecognitionStream:
    """A recognition stream of ``recognizer`` (its own when it has one, else a BufferedStream).

    ``language_model``: "combined" (default; "both" is the same) merges the general LM's
    words with the scene words of the combined LM (``MergedStream``; needs a vocabulary and
    a recogniser that streams with posteriors, else the general LM alone); "scene" (the
    vocabulary's scene LM alone) or "general" (the recogniser's own LM, vocabulary ignored).
    ``noise``: int16 samples the voice activity detector marked non-voiced, just before the
    stretch; with at least ~0.1 s of them the stream's audio is Wiener-filtered against their
    spectrum (``denoise.py``) with the gain floor ``denoise_floor``; None: no filtering.
    ``min_posterior``: the combined model's scene words need at least this posterior to go in;
    ``scene``: the words that may go in (default: all of the vocabulary's).
    """
    if language_model not in LANGUAGE_MODELS:
        raise ConfigError(f"unknown language model {language_model!r}; known: {list(LANGUAGE_MODELS)}")
    make = getattr(recognizer, "stream", None)
    if make is None:
        stream: RecognitionStream = BufferedStream(recognizer, None if language_model == "general" else vocabulary)
    elif language_model == "general" or not vocabulary:
        stream = make(None)
    elif language_model == "scene":
        stream = make(vocabulary)
    else:
        streams = make(None, combined=vocabulary)
        if isinstance(streams, tuple):
            merge = words_of(vocabulary) if scene is None else [w for w in words_of(vocabulary) if w in set(scene)]
            stream = MergedStream(*streams, scene=merge, min_posterior=min_posterior)
        else:
            stream = streams
    if noise is not None and make is not None:
        from services.perception.audio.denoise import NoiseSuppressor, noise_spectrum

        try:
            power = noise_spectrum(noise)
            if power is not None:
                stream = DenoisedStream(stream, NoiseSuppressor(power, floor=denoise_floor))
        except Exception:
            stream.finish()  # its utterance was started: it must not stay open
            raise
    return stream


def scene_words(labels: Iterable[str]) -> list[str]:
    """Words worth favouring from perception's own labels: colours, sizes and names of things
    ("small red object" → small, red), not the generic nouns "object" and "person"."""
    generic = {"object", "person", "in", "a", "the", "of"}
    return [w for w in words_of(labels) if w not in generic]


def words_of(phrases: Iterable[str]) -> list[str]:
    """Lower-case words of a list of phrases, in first-seen order, without duplicates."""
    seen: dict[str, None] = {}
    for phrase in phrases:
        for w in _WORD.findall(phrase.lower()):
            seen.setdefault(w.strip("'"), None)
    return [w for w in seen if w]


TEMPLATES = (
    "look at the {}",
    "look at {}",
    "please look at the {}",
    "can you see the {}",
    "where is the {}",
    "hello {}",
    "hi {}",
    "this is the {}",
    "the {} is here",
    "pass me the {}",
    "give me the {}",
    "{}",
)
PHRASES = (
    "hello robot",
    "hi robot",
    "can you see me",
    "look at me",
    "look here",
    "look over there",
    "hello",
    "thank you",
    "yes",
    "no",
    "okay",
    "good morning",
    "come here",
    "what is that",
    "over here",
)


def scene_sentences(vocabulary: Iterable[str]) -> list[list[str]]:
    """Training sentences of the scene language model: templates filled with the vocabulary."""
    items = [" ".join(words_of([v])) for v in vocabulary]
    sentences = [t.format(v).split() for t in TEMPLATES for v in items if v]
    return sentences + [p.split() for p in PHRASES]


def bigram_arpa(
    sentences: list[list[str]],
    words: Iterable[str],
    discount: float = 0.5,
    background: dict[str, float] | None = None,
    scene_weight: float = 1.0,
) -> str:
    """ARPA text of a bigram model: absolute discounting backed off to add-one unigrams.

    Every word of ``words`` gets a unigram, so any sequence of them stays decodable. With a
    ``background`` (word -> probability, e.g. general English unigrams) the model is the
    interpolation ``scene_weight`` · scene + (1 − ``scene_weight``) · background: every
    n-gram's probability is mixed and the back-off weights are computed again so that each
    history's probabilities still add up to one.
    """
    uni: Counter[str] = Counter()
    bi: Counter[tuple[str, str]] = Counter()
    for sentence in sentences:
        toks = ["<s>", *sentence, "</s>"]
        uni.update(toks[1:])
        bi.update(zip(toks[:-1], toks[1:]))
    vocab = sorted(set(words) | {w for s in sentences for w in s})
    total = sum(uni.values()) + len(vocab) + 1
    p_uni = {w: (uni[w] + 1) / total for w in [*vocab, "</s>"]}
    lam = 1.0 if not background else float(scene_weight)
    bg_total = sum(background.values()) if background else 1.0
    bg = {w: p / bg_total for w, p in (background or {}).items()}

    def mixed(p_scene: float, w: str) -> float:
        return lam * p_scene + (1.0 - lam) * bg.get(w, 0.0)

    p1 = {w: mixed(p_uni.get(w, 0.0), w) for w in [*sorted(set(vocab) | set(bg)), "</s>"]}
    following: dict[str, dict[str, int]] = defaultdict(dict)
    for (a, b), c in bi.items():
        following[a][b] = c
    backoff: dict[str, float] = {}
    bigrams: list[tuple[str, str, float]] = []
    for h, nexts in following.items():
        n = sum(nexts.values())
        probs = {w: mixed((c - discount) / n, w) for w, c in nexts.items()}
        backoff[h] = (1.0 - sum(probs.values())) / max(1.0 - sum(p1.get(w, 0.0) for w in probs), 1e-9)
        bigrams += [(h, w, p) for w, p in probs.items()]
    lines = ["\\data\\", f"ngram 1={len(p1) + 1}", f"ngram 2={len(bigrams)}", "", "\\1-grams:"]
    lines.append(f"-99.0000\t<s>\t{math.log10(backoff.get('<s>', 1.0)):.4f}")
    for w, p in p1.items():
        lines.append(f"{math.log10(max(p, 1e-99)):.4f}\t{w}\t{math.log10(backoff.get(w, 1.0)):.4f}")
    lines += ["", "\\2-grams:"] + [f"{math.log10(p):.4f}\t{a} {b}" for a, b, p in bigrams]
    return "\n".join([*lines, "", "\\end\\", ""])


def general_unigrams(pocketsphinx_module, n: int) -> dict[str, float]:
    """The ``n`` most probable words of the wheel's general English language model that the
    dictionary can pronounce, with their unigram probabilities (read once per process)."""
    return dict(_general_unigrams(pocketsphinx_module, n))


@functools.lru_cache(maxsize=4)
def _general_unigrams(ps, n: int) -> tuple[tuple[str, float], ...]:
    model = Path(ps.get_model_path("en-us"))
    lm = ps.NGramModel.readfile(str(model / "en-us.lm.bin"))
    unknown = lm.prob(["<unk>"])
    probs: dict[str, float] = {}
    with open(model / "cmudict-en-us.dict") as f:
        for line in f:
            word = line.split(" ", 1)[0]
            if "(" in word or not _WORD.fullmatch(word):
                continue
            logp = lm.prob([word])  # natural log in units of 1e-4 (the model's log base 1.0001)
            if logp > unknown:
                probs[word] = math.exp(logp * math.log(1.0001))
    return tuple(sorted(probs.items(), key=lambda item: -item[1])[:n])


def _check_pcm(pcm: np.ndarray) -> np.ndarray:
    x = np.asarray(pcm)
    if x.ndim != 1 or x.dtype != np.int16:
        raise RejectedInput(f"speech recognition expects 1-D int16 samples, got {x.dtype} {x.shape}")
    return x


CMN_KEYWORD = "hello"  # the one word of the decoder that estimates a cepstral mean (its search is cheap)

ScoredWord = tuple[str, float, float, float]  # (word, start_s, end_s, posterior)


class PocketSphinxStream:
    """Streaming decoding with pocketsphinx: audio is searched as it is fed; ``words`` reads
    the current best path with word times (10 ms frames). The first ``lookahead`` samples are
    held, not searched: once they are in (or at the end, if sooner) the search runs on them
    from ``estimate_cmn(samples)`` (the decoder's own mean where that gives none), and until
    then the stream reports no words. (A search from the decoder's own mean before the
    estimate would be thrown away: it cost as much again as the search that counts.)

    A decoder error never leaves the decoder's utterance open: the stream ends it (as far as
    the decoder still can), is closed (later feeds are ignored, ``finish`` gives no words),
    ``on_error(decoder)`` is called so that the owner stops reusing that decoder, and the
    error is raised to the caller."""

    def __init__(
        self,
        decoder: object,
        lock: threading.Lock,
        estimate_cmn=None,
        lookahead: int = 0,
        on_error=None,
    ):
        self._decoder, self._lock, self._on_error = decoder, lock, on_error
        self._estimate = estimate_cmn if lookahead > 0 else None
        self._lookahead = int(lookahead)
        self._held: list[np.ndarray] = []  # the lookahead's audio, not searched yet
        self._held_n = 0
        self._open = False
        self._final: list[ScoredWord] = []
        with self._lock:
            try:
                decoder.start_utt()  # type: ignore[attr-defined]
            except Exception:
                self._failed()
                raise
        self._open = True

    def _failed(self) -> None:
        """After a decoder error (the lock held): end the utterance if it may be open, close
        the stream and hand the decoder back as broken."""
        self._open, self._held, self._estimate = False, [], None
        try:
            self._decoder.end_utt()  # type: ignore[attr-defined]
        except Exception:  # no utterance was open, or the decoder is beyond use
            pass
        if self._on_error is not None:
            self._on_error(self._decoder)

    def _search_held(self) -> None:
        """Estimate the cepstral mean from the held audio and search that audio from it."""
        x = np.concatenate(self._held)
        estimate, self._held, self._held_n, self._estimate = self._estimate, [], 0, None
        cmn = estimate(x) if estimate is not None else None
        with self._lock:
            try:
                if cmn:  # set between utterances (the open one has no audio yet)
                    self._decoder.end_utt()  # type: ignore[attr-defined]
                    self._decoder.set_cmn(cmn)  # type: ignore[attr-defined]
                    self._decoder.start_utt()  # type: ignore[attr-defined]
                self._decoder.process_raw(x.tobytes(), False, False)  # type: ignore[attr-defined]
            except Exception:
                self._failed()
                raise

    def feed(self, pcm: np.ndarray) -> None:
        x = _check_pcm(np.asarray(pcm))
        if not self._open or not len(x):
            return
        if self._estimate is not None:
            self._held.append(x)
            self._held_n += len(x)
            if self._held_n >= self._lookahead:
                self._search_held()
            return
        with self._lock:
            try:
                self._decoder.process_raw(x.tobytes(), False, False)  # type: ignore[attr-defined]
            except Exception:
                self._failed()
                raise

    def _scored(self) -> list[ScoredWord]:
        out = []
        for seg in self._decoder.seg() or ():  # type: ignore[attr-defined]  # None when the search found no path
            word = seg.word.split("(")[0].lower()
            if word not in FILLERS and not word.startswith("["):
                out.append((word, seg.start_frame / 100.0, (seg.end_frame + 1) / 100.0, float(seg.prob)))
        return out

    def scored_words(self) -> list[ScoredWord]:
        """The words with their posterior probabilities (final ones once finished; while open
        the search's best path, whose words have no posterior yet: 1). Nothing while the
        stream still waits for its cepstral mean: that search is redone from the estimate, and
        the words of the decoder's own mean were wrong in half the first utterances."""
        with self._lock:
            if not self._open:
                return list(self._final)
            return [] if self._estimate is not None else [(w, a, b, 1.0) for w, a, b, _ in self._scored()]

    def words(self) -> list[Word]:
        return [w[:3] for w in self.scored_words()] if self._open else []

    @property
    def unsearched_s(self) -> float:
        return self._held_n / BUS_RATE if self._estimate is not None else 0.0

    def finish(self) -> list[Word]:
        if self._open and self._held:
            self._search_held()
        with self._lock:
            if not self._open:
                return []
            try:
                self._decoder.end_utt()  # type: ignore[attr-defined]
            except Exception:
                self._failed()
                raise
            self._open = False
            self._final = self._scored()
            return [w[:3] for w in self._final]


class PocketSphinxRecognizer:
    """Embedded CMU PocketSphinx 5 (English model from the wheel).

    ``max_hmm_per_frame`` bounds the search per 10 ms frame (speed); ``pad_s`` of faint
    dither is added around each utterance so its edges decode cleanly. The combined language
    model mixes the scene LM (weight ``scene_weight``) with the ``background_words`` most
    frequent words of the general model as unigrams. ``own_process``: the decoders run in a
    process of their own (``decoder_process``; pocketsphinx keeps the interpreter lock while it
    decodes, which stalls every other thread of this one). Further keyword options are
    pocketsphinx decoder settings (``fwdflat``, ``bestpath``, ``beam``, ...).
    """

    name = "pocketsphinx"
    max_cached = 8

    def __init__(
        self,
        max_hmm_per_frame: int = 3000,
        pad_s: float = 0.3,
        common_words: Iterable[str] = COMMON_WORDS,
        background_words: int = 5000,
        scene_weight: float = 0.8,
        cmn_lookahead_s: float = 1.5,
        own_process: bool = False,
        **decoder_options: object,
    ):
        self._ps = require("pocketsphinx", "pip install pocketsphinx")
        self._maxhmmpf = int(max_hmm_per_frame)
        self._options = decoder_options
        self._host = DecoderHost() if own_process else None
        self._keyword_dir: tempfile.TemporaryDirectory | None = None  # the cepstral mean's keyword dictionary
        self._decoder = self._new_decoder()
        self._common = list(common_words)
        self._background_words, self._scene_weight = int(background_words), float(scene_weight)
        self._pad = np.random.default_rng(0).normal(0.0, 20.0, int(pad_s * BUS_RATE)).astype(np.int16)
        self._scene: dict[str, object] = {}
        self._stream_scene: dict[str, object] = {}
        self._stream_default: object | None = None
        self._lookahead = int(cmn_lookahead_s * BUS_RATE)
        self._lock = threading.Lock()
        self._stream_lock = threading.Lock()
        self.decoder_errors = 0  # stream decoders that failed and were replaced

    def _new_decoder(self, stream: bool = False, second_pass: bool = False, **files: str) -> object:
        """A decoder on the general LM, or on the given ``lm`` and ``dict`` files. The flat-lexicon
        second pass at an utterance's end runs only with ``second_pass`` (the scene LM alone): on
        the read-speech recordings it lowered neither the general LM's word error nor the scene
        words the combined LM adds in 10 dB white and pink noise (the same figures with and
        without), and it delays the words at a segment's end (about 150 ms for the combined LM).
        A ``stream``'s decoder runs in the decoder process with ``own_process``; the one for
        dictionary lookups and batch ``transcribe`` stays here (lookups are many and short)."""
        options = {"samprate": BUS_RATE, "loglevel": "FATAL", "maxhmmpf": self._maxhmmpf, "fwdflat": second_pass}
        options.update({**self._options, **files})
        if stream and self._host is not None:
            return self._host.decoder(**options)
        return self._ps.Decoder(**options)

    def known(self, word: str) -> bool:
        """Whether the pronunciation dictionary has ``word``."""
        return self._decoder.lookup_word(word) is not None

    def pronunciations(self, word: str) -> list[str]:
        """Dictionary lines ``word PHONES`` (alternates as ``word(2)``) from the full dictionary."""
        lines, n = [], 1
        while (phones := self._decoder.lookup_word(word if n == 1 else f"{word}({n})")) is not None:
            lines.append(f"{word if n == 1 else f'{word}({n})'} {phones}")
            n += 1
        return lines

    def _scene_decoder(
        self,
        vocabulary: list[str],
        cache: dict[str, object] | None = None,
        combined: bool = False,
        stream: bool = False,
    ) -> object:
        """A decoder on the scene LM of ``vocabulary`` (``combined``: mixed with the general
        model's most frequent words) with a dictionary of its words only.

        Loading an LM into the full 130k-word dictionary takes seconds; a small dictionary
        makes a new vocabulary cost ~15 ms (~0.1 s combined). Decoders are cached per
        vocabulary (LRU).
        """
        unknown = [w for w in words_of(vocabulary) if not self.known(w)]
        if unknown:
            log.debug("words not in the pronunciation dictionary, left out of the scene LM: %s", unknown)
        known = [v for v in vocabulary if all(self.known(w) for w in words_of([v]))]
        words = [w for w in words_of([*known, *self._common]) if self.known(w)]
        tag = f"#combined{self._background_words}:{self._scene_weight}" if combined else ""
        key = hashlib.sha1(("|".join(sorted(known)) + "#" + " ".join(sorted(words)) + tag).encode()).hexdigest()
        scene = self._scene if cache is None else cache
        if key in scene:
            scene[key] = scene.pop(key)  # most recently used last
            return scene[key]
        background = general_unigrams(self._ps, self._background_words) if combined else None
        with tempfile.TemporaryDirectory(prefix="rgs-scene-lm-") as tmp:
            lm, dic = os.path.join(tmp, "scene.lm"), os.path.join(tmp, "scene.dict")
            with open(lm, "w") as f:
                f.write(
                    bigram_arpa(scene_sentences(known), words, background=background, scene_weight=self._scene_weight)
                )
            lexicon = sorted(set(words) | set(background or ()))
            with open(dic, "w") as f:
                f.write("\n".join(line for w in lexicon for line in self.pronunciations(w)) + "\n")
            decoder = self._new_decoder(stream=stream, second_pass=not combined, lm=lm, dict=dic)
        scene[key] = decoder
        while len(scene) > self.max_cached:
            scene.pop(next(iter(scene)))
        return decoder

    def _estimate_cmn(self, pcm: np.ndarray) -> str | None:
        """The cepstral mean of ``pcm``: pocketsphinx's batch normalisation over it, on a fresh
        decoder that spots one keyword. The mean does not depend on the search, and pocketsphinx
        searches at the utterance's end even for audio fed without one: with the general model
        that cost about 0.2 s per second of audio, the keyword's search 0.04 s. A fresh decoder
        each time: one that has estimated before gives a slightly different mean for the same
        audio."""
        try:
            decoder = self._keyword_decoder()
            decoder.start_utt()  # type: ignore[attr-defined]
            try:
                decoder.process_raw(pcm.tobytes(), True, True)  # type: ignore[attr-defined]
                return decoder.get_cmn()  # type: ignore[attr-defined]
            finally:  # never leave the utterance open
                decoder.end_utt()  # type: ignore[attr-defined]
        except AttributeError:  # an older pocketsphinx: the decoder's own mean
            return None
        except Exception as exc:
            log.warning("cepstral mean estimation failed (%s: %s): the decoder's own mean", type(exc).__name__, exc)
            return None

    def _keyword_decoder(self) -> object:
        """A decoder that spots one word (``CMN_KEYWORD``) with a dictionary of that word only
        (made in ~15 ms), in the decoder process with ``own_process`` (every stream estimates
        its mean: here, its search would hold the interpreter lock ~0.05 s per second of
        audio). The dictionary file is written once, for the recogniser's life."""
        if self._keyword_dir is None:
            with self._lock:
                lines = self.pronunciations(CMN_KEYWORD)
            self._keyword_dir = tempfile.TemporaryDirectory(prefix="rgs-cmn-")
            with open(os.path.join(self._keyword_dir.name, "word.dict"), "w") as f:
                f.write("\n".join(lines) + "\n")
        options = {**self._options, "samprate": BUS_RATE, "loglevel": "FATAL", "keyphrase": CMN_KEYWORD}
        options.update({"dict": os.path.join(self._keyword_dir.name, "word.dict"), "lm": None})
        if self._host is not None:
            return self._host.decoder(**options)
        return self._ps.Decoder(**options)

    def _discard(self, decoder: object) -> None:
        """A stream's decoder failed: it is not used again (the next stream gets a new one)."""
        self.decoder_errors += 1
        with self._lock:
            if self._stream_default is decoder:
                self._stream_default = None
            for key in [k for k, d in self._stream_scene.items() if d is decoder]:
                del self._stream_scene[key]
        log.warning("speech decoder failed: it is replaced for the next utterance")

    def _general_stream_decoder(self) -> object:
        if self._stream_default is None:
            self._stream_default = self._new_decoder(stream=True)
        return self._stream_default

    def stream(
        self, vocabulary: list[str] | None = None, combined: list[str] | None = None
    ) -> PocketSphinxStream | tuple[PocketSphinxStream, PocketSphinxStream]:
        """A streaming decoder: the general LM, or the scene LM of ``vocabulary``; with
        ``combined`` (a vocabulary) a pair of streams on the same audio, general LM and
        combined LM, for ``MergedStream``. Streams have their own decoders, so ``transcribe``
        may run beside them; one stream (or pair) at a time per recogniser. Every stream
        searches its first ``cmn_lookahead_s`` of audio again from their own cepstral mean
        (one estimate for the two of a pair, so they see the same features): a mean carried
        from the last utterance fits the next speaker, microphone or room badly. A decoder
        that failed is replaced (``PocketSphinxStream``); one that fails to start an
        utterance is replaced at once and the stream started on the new one."""
        estimated: dict[int, str | None] = {}

        def estimate_once(x: np.ndarray) -> str | None:  # the two of a pair hold the same audio
            if len(x) not in estimated:
                estimated[len(x)] = self._estimate_cmn(x)
            return estimated[len(x)]

        options = {"estimate_cmn": estimate_once, "lookahead": self._lookahead, "on_error": self._discard}

        def started(decoder_of) -> PocketSphinxStream:
            try:
                return PocketSphinxStream(decoder_of(), self._stream_lock, **options)
            except Exception as exc:  # discarded by on_error: one try on a new decoder
                log.warning("speech decoder did not start (%s: %s): retrying on a new one", type(exc).__name__, exc)
                return PocketSphinxStream(decoder_of(), self._stream_lock, **options)

        if combined:

            def scene_decoder() -> object:
                with self._lock:
                    return self._scene_decoder(combined, cache=self._stream_scene, combined=True, stream=True)

            general = started(self._general_stream_decoder)
            try:
                return general, started(scene_decoder)
            except Exception:
                general.finish()  # its utterance was started: it must not stay open
                raise

        def decoder() -> object:
            if not vocabulary:
                return self._general_stream_decoder()
            with self._lock:
                return self._scene_decoder(vocabulary, cache=self._stream_scene, stream=True)

        return started(decoder)

    def transcribe(self, pcm: np.ndarray, sample_rate: int, vocabulary: list[str] | None = None) -> str:
        x = resample(_check_pcm(pcm), sample_rate, BUS_RATE)
        if len(x) < BUS_RATE // 10:
            return ""
        x = np.concatenate([self._pad, x, self._pad])
        with self._lock:
            decoder = self._scene_decoder(vocabulary) if vocabulary else self._decoder
            try:
                decoder.start_utt()  # type: ignore[attr-defined]
                try:
                    decoder.process_raw(x.tobytes(), full_utt=True)  # type: ignore[attr-defined]
                finally:  # never leave the utterance open
                    decoder.end_utt()  # type: ignore[attr-defined]
            except Exception:  # the decoder is not used again
                if decoder is self._decoder:
                    self._decoder = self._new_decoder()
                else:
                    self._scene = {k: d for k, d in self._scene.items() if d is not decoder}
                raise
            hyp = decoder.hyp()  # type: ignore[attr-defined]
        return " ".join(hyp.hypstr.split()) if hyp is not None else ""


class WhisperRecognizer:
    """faster-whisper on a CTranslate2 Whisper model directory given by the user."""

    name = "whisper"

    def __init__(
        self,
        model_dir: str | None = None,
        device: str = "cpu",
        compute_type: str = "int8",
        language: str = "en",
        beam_size: int = 1,
    ):
        if not model_dir or not Path(model_dir).is_dir():
            raise ConfigError(f"whisper needs model_dir: a CTranslate2 Whisper model folder (got {model_dir!r})")
        fw = require("faster_whisper", "pip install 'rgs[whisper]'")
        self._model = fw.WhisperModel(str(model_dir), device=device, compute_type=compute_type)
        self._language = language
        self._beam = int(beam_size)
        self._lock = threading.Lock()

    def transcribe(self, pcm: np.ndarray, sample_rate: int, vocabulary: list[str] | None = None) -> str:
        x = resample(_check_pcm(pcm), sample_rate, BUS_RATE).astype(np.float32) / 32768.0
        prompt = ", ".join(vocabulary) if vocabulary else None
        with self._lock:
            segments, _ = self._model.transcribe(
                x, language=self._language, beam_size=self._beam, initial_prompt=prompt, vad_filter=False
            )
            text = " ".join(s.text for s in segments)
        return " ".join(_WORD.findall(text.lower()))


RECOGNIZERS: dict[str, Callable[..., SpeechRecognizer]] = {
    "pocketsphinx": PocketSphinxRecognizer,
    "whisper": WhisperRecognizer,
}


def make_recognizer(name: str = "pocketsphinx", **options: object) -> SpeechRecognizer:
    """Build a recognizer by registry name; options go to its constructor."""
    try:
        factory = RECOGNIZERS[name]
    except KeyError:
        raise ConfigError(f"unknown speech recognizer {name!r}; known: {sorted(RECOGNIZERS)}") from None
    return factory(**options)


def word_error_rate(reference: str, hypothesis: str) -> float:
    """Word-level Levenshtein distance divided by the reference length."""
    ref, hyp = _WORD.findall(reference.lower()), _WORD.findall(hypothesis.lower())
    d = list(range(len(hyp) + 1))
    for i, r in enumerate(ref, 1):
        prev, d[0] = d[0], i
        for j, h in enumerate(hyp, 1):
            prev, d[j] = d[j], min(d[j] + 1, d[j - 1] + 1, prev + (r != h))
    return d[len(hyp)] / max(len(ref), 1)
