"""Speech recognition backends behind one protocol, chosen by name from a registry.

* ``pocketsphinx`` (default, embedded): the English acoustic model and language model ship
  inside the wheel. With the default language model the word error on synthetic speech is
  high; given a ``vocabulary`` (the scene's object labels, people's names), it decodes with
  a small bigram language model built on the fly from that vocabulary, a fixed list of
  common words of the gaze-shift setting and sentence templates ("look at the red cup",
  "hello alice", ...). That lowers the word error a lot on in-domain speech; speech far
  outside the setting is then forced onto scene words (see docs/perception-capture.md).
  A JSGF word loop was tried first: as accurate, but 20-40x slower than real time.
* ``whisper``: faster-whisper with a CTranslate2 Whisper model directory the user provides
  (``model_dir``); the vocabulary becomes the initial prompt.
"""

from __future__ import annotations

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


class BufferedStream:
    """A stream for recognisers that only transcribe whole utterances: words come at ``finish``,
    as one item spanning the stretch."""

    def __init__(self, recognizer: SpeechRecognizer, vocabulary: list[str] | None = None):
        self.recognizer, self.vocabulary = recognizer, vocabulary
        self.parts: list[np.ndarray] = []

    def feed(self, pcm: np.ndarray) -> None:
        self.parts.append(np.asarray(pcm, dtype=np.int16))

    def words(self) -> list[Word]:
        return []

    def finish(self) -> list[Word]:
        pcm = np.concatenate(self.parts) if self.parts else np.zeros(0, np.int16)
        text = self.recognizer.transcribe(pcm, BUS_RATE, self.vocabulary)
        return [(text, 0.0, len(pcm) / BUS_RATE)] if text else []


class DualStream:
    """Two streams on the same audio, one with the scene LM and one with the general LM; the
    words come from the one whose current hypothesis scores higher (``score()``).

    The scene LM decodes referring speech ("look at the red cup") far better and forces
    everything else onto scene words; the general LM is the reverse. On espeak-ng speech of
    the reasoner suite's 55 sentences plus referring phrases the higher score picked the
    better of the two in most sentences (docs/perception-capture.md).
    """

    def __init__(self, scene: RecognitionStream, general: RecognitionStream):
        self.streams = (scene, general)

    def feed(self, pcm: np.ndarray) -> None:
        for st in self.streams:
            st.feed(pcm)

    def _best(self) -> RecognitionStream:
        return max(self.streams, key=lambda st: st.score())  # type: ignore[attr-defined]

    def words(self) -> list[Word]:
        return self._best().words()

    def finish(self) -> list[Word]:
        done = [st.finish() for st in self.streams]
        best = max(range(2), key=lambda i: self.streams[i].score())  # type: ignore[attr-defined]
        return done[best]


LANGUAGE_MODELS = ("both", "scene", "general")


def open_stream(
    recognizer: SpeechRecognizer, vocabulary: list[str] | None = None, language_model: str = "both"
) -> RecognitionStream:
    """A recognition stream of ``recognizer`` (its own when it has one, else a BufferedStream).

    ``language_model``: "scene" (the vocabulary's scene LM), "general" (the recogniser's own
    LM, vocabulary ignored) or "both" (a DualStream; needs a vocabulary and a streaming
    recogniser with scores, else the scene LM alone).
    """
    if language_model not in LANGUAGE_MODELS:
        raise ConfigError(f"unknown language model {language_model!r}; known: {list(LANGUAGE_MODELS)}")
    make = getattr(recognizer, "stream", None)
    if make is None:
        return BufferedStream(recognizer, None if language_model == "general" else vocabulary)
    if language_model == "general" or not vocabulary:
        return make(None)
    scene = make(vocabulary)
    if language_model == "both" and hasattr(scene, "score"):
        return DualStream(scene, make(None))
    return scene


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


def bigram_arpa(sentences: list[list[str]], words: Iterable[str], discount: float = 0.5) -> str:
    """ARPA text of a bigram model: absolute discounting backed off to add-one unigrams.

    Every word of ``words`` gets a unigram, so any sequence of them stays decodable.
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
    following: dict[str, dict[str, int]] = defaultdict(dict)
    for (a, b), c in bi.items():
        following[a][b] = c
    backoff: dict[str, float] = {}
    bigrams: list[tuple[str, str, float]] = []
    for h, nexts in following.items():
        n = sum(nexts.values())
        probs = {w: (c - discount) / n for w, c in nexts.items()}
        backoff[h] = (1.0 - sum(probs.values())) / max(1.0 - sum(p_uni.get(w, 0.0) for w in probs), 1e-9)
        bigrams += [(h, w, p) for w, p in probs.items()]
    lines = ["\\data\\", f"ngram 1={len(p_uni) + 1}", f"ngram 2={len(bigrams)}", "", "\\1-grams:"]
    lines.append(f"-99.0000\t<s>\t{math.log10(backoff.get('<s>', 1.0)):.4f}")
    for w, p in p_uni.items():
        lines.append(f"{math.log10(p):.4f}\t{w}\t{math.log10(backoff.get(w, 1.0)):.4f}")
    lines += ["", "\\2-grams:"] + [f"{math.log10(p):.4f}\t{a} {b}" for a, b, p in bigrams]
    return "\n".join([*lines, "", "\\end\\", ""])


def _check_pcm(pcm: np.ndarray) -> np.ndarray:
    x = np.asarray(pcm)
    if x.ndim != 1 or x.dtype != np.int16:
        raise RejectedInput(f"speech recognition expects 1-D int16 samples, got {x.dtype} {x.shape}")
    return x


class PocketSphinxStream:
    """Streaming decoding with pocketsphinx: audio is searched as it is fed; ``words`` reads
    the current best path with word times (10 ms frames)."""

    def __init__(self, decoder: object, lock: threading.Lock):
        self._decoder, self._lock = decoder, lock
        with self._lock:
            decoder.start_utt()  # type: ignore[attr-defined]
        self._open = True
        self._score = float("-inf")

    def score(self) -> float:
        """pocketsphinx's score of the current best hypothesis (``Hypothesis.score``), -inf without one."""
        with self._lock:
            hyp = self._decoder.hyp()  # type: ignore[attr-defined]
        return float(hyp.score) if hyp is not None else self._score

    def feed(self, pcm: np.ndarray) -> None:
        x = _check_pcm(np.asarray(pcm))
        if self._open and len(x):
            with self._lock:
                self._decoder.process_raw(x.tobytes(), False, False)  # type: ignore[attr-defined]

    def _words(self) -> list[Word]:
        out = []
        for seg in self._decoder.seg() or ():  # type: ignore[attr-defined]  # None when the search found no path
            word = seg.word.split("(")[0].lower()
            if word not in FILLERS and not word.startswith("["):
                out.append((word, seg.start_frame / 100.0, (seg.end_frame + 1) / 100.0))
        return out

    def words(self) -> list[Word]:
        with self._lock:
            return self._words() if self._open else []

    def finish(self) -> list[Word]:
        with self._lock:
            if not self._open:
                return []
            self._decoder.end_utt()  # type: ignore[attr-defined]
            self._open = False
            hyp = self._decoder.hyp()  # type: ignore[attr-defined]
            self._score = float(hyp.score) if hyp is not None else float("-inf")
            return self._words()


class PocketSphinxRecognizer:
    """Embedded CMU PocketSphinx 5 (English model from the wheel).

    ``max_hmm_per_frame`` bounds the search per 10 ms frame (speed); ``pad_s`` of faint dither is added around each utterance so its edges decode cleanly.
    """

    name = "pocketsphinx"
    max_cached = 8

    def __init__(self, max_hmm_per_frame: int = 3000, pad_s: float = 0.3, common_words: Iterable[str] = COMMON_WORDS):
        self._ps = require("pocketsphinx", "pip install pocketsphinx")
        self._maxhmmpf = int(max_hmm_per_frame)
        self._decoder = self._ps.Decoder(samprate=BUS_RATE, loglevel="FATAL", maxhmmpf=self._maxhmmpf)
        self._common = list(common_words)
        self._pad = np.random.default_rng(0).normal(0.0, 20.0, int(pad_s * BUS_RATE)).astype(np.int16)
        self._scene: dict[str, object] = {}
        self._stream_scene: dict[str, object] = {}
        self._stream_default: object | None = None
        self._lock = threading.Lock()
        self._stream_lock = threading.Lock()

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

    def _scene_decoder(self, vocabulary: list[str], cache: dict[str, object] | None = None) -> object:
        """A decoder on the scene LM of ``vocabulary`` with a dictionary of its words only.

        Loading an LM into the full 130k-word dictionary takes seconds; a small dictionary
        makes a new vocabulary cost ~15 ms. Decoders are cached per vocabulary (LRU).
        """
        unknown = [w for w in words_of(vocabulary) if not self.known(w)]
        if unknown:
            log.debug("words not in the pronunciation dictionary, left out of the scene LM: %s", unknown)
        known = [v for v in vocabulary if all(self.known(w) for w in words_of([v]))]
        words = [w for w in words_of([*known, *self._common]) if self.known(w)]
        key = hashlib.sha1(("|".join(sorted(known)) + "#" + " ".join(sorted(words))).encode()).hexdigest()
        scene = self._scene if cache is None else cache
        if key in scene:
            scene[key] = scene.pop(key)  # most recently used last
            return scene[key]
        with tempfile.TemporaryDirectory(prefix="rgs-scene-lm-") as tmp:
            lm, dic = os.path.join(tmp, "scene.lm"), os.path.join(tmp, "scene.dict")
            with open(lm, "w") as f:
                f.write(bigram_arpa(scene_sentences(known), words))
            with open(dic, "w") as f:
                f.write("\n".join(line for w in words for line in self.pronunciations(w)) + "\n")
            decoder = self._ps.Decoder(samprate=BUS_RATE, loglevel="FATAL", lm=lm, dict=dic, maxhmmpf=self._maxhmmpf)
        scene[key] = decoder
        while len(scene) > self.max_cached:
            scene.pop(next(iter(scene)))
        return decoder

    def stream(self, vocabulary: list[str] | None = None) -> PocketSphinxStream:
        """A streaming decoder (scene LM when a vocabulary is given). It has its own decoder,
        so ``transcribe`` may run beside it; one stream at a time per recogniser."""
        if vocabulary:
            with self._lock:
                decoder = self._scene_decoder(vocabulary, cache=self._stream_scene)
        else:
            if self._stream_default is None:
                self._stream_default = self._ps.Decoder(samprate=BUS_RATE, loglevel="FATAL", maxhmmpf=self._maxhmmpf)
            decoder = self._stream_default
        return PocketSphinxStream(decoder, self._stream_lock)

    def transcribe(self, pcm: np.ndarray, sample_rate: int, vocabulary: list[str] | None = None) -> str:
        x = resample(_check_pcm(pcm), sample_rate, BUS_RATE)
        if len(x) < BUS_RATE // 10:
            return ""
        x = np.concatenate([self._pad, x, self._pad])
        with self._lock:
            decoder = self._scene_decoder(vocabulary) if vocabulary else self._decoder
            decoder.start_utt()  # type: ignore[attr-defined]
            decoder.process_raw(x.tobytes(), full_utt=True)  # type: ignore[attr-defined]
            decoder.end_utt()  # type: ignore[attr-defined]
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
