"""Speech recognition survives faults in a real perception process (``rgs run perception``
with speech on) on a real ``rgs router``: a real recording sent as the bus's 40 ms audio
chunks at real rate, colour frames beside it; a chunk stamped 1 s ahead, a run of lost
chunks or a chunk overlapping the one before comes just before the speaker starts, and the
sentence's scene words come out in the scenes' transcripts after it."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from common.audio import read_wav
from common.messages import AudioChunk
from tests.perception.process import LIGHT, FrameFeeder, Perception, S, audio_chunks

pytestmark = pytest.mark.slow  # real-time audio: about 10 s a case, and the models load first
CARDS = Path(__file__).parents[1] / "data" / "speech" / "cards-005.wav"  # eight of spades four of clubs seven of hearts
SCENE = ("spades", "clubs", "hearts")
CHUNK_NS = 40_000_000


@pytest.fixture(scope="module")
def cards() -> np.ndarray:
    return read_wav(CARDS)[0]


def room(seconds: float, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 30.0, int(seconds * 16000)).astype(np.int16)


def send(p: Perception, pcm: np.ndarray, fault=None) -> tuple[int, int]:
    """``pcm`` as 40 ms chunks stamped from now, at real rate; ``fault(i, chunk)``: the chunks sent
    in place of chunk ``i``. (first stamp, stamp just past the last)."""
    chunks = audio_chunks(pcm, time.time_ns(), first_index=int(time.time_ns() // CHUNK_NS))
    start = time.monotonic()
    for i, chunk in enumerate(chunks):
        for c in fault(i, chunk) if fault is not None else [chunk]:
            p.put("audio", c)
        time.sleep(max(0.0, start + (i + 1) * 0.04 - time.monotonic()))
    return chunks[0].stamp_ns, chunks[-1].stamp_ns + CHUNK_NS


def settle(p: Perception, end_ns: int) -> None:
    """Read the scenes until the words of audio that ended at ``end_ns`` have surely come (words
    recognised too late for their window come with the next scene)."""
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        if p.next_scene(timeout_s=max(0.1, deadline - time.monotonic())).window_start_ns > end_ns + 2 * S:
            return
    raise AssertionError("perception stopped publishing scenes")


def heard(p: Perception, after_ns: int, until_ns: int) -> tuple[Counter[str], list[str]]:
    """Scene words in the transcripts of the scenes whose windows end after ``after_ns``, read until
    one ends past ``until_ns``."""
    words: Counter[str] = Counter()
    texts = []
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        scene = p.next_scene(timeout_s=max(0.1, deadline - time.monotonic()))
        if scene.window_end_ns > after_ns:
            texts.append(scene.transcript)
            words.update(w for w in scene.transcript.split() if w in SCENE)
        if scene.window_end_ns >= until_ns:
            break
    return words, texts


@pytest.fixture(scope="module")
def perception(module_router_process, tmp_path_factory, cards):
    endpoint = module_router_process
    p = Perception(
        endpoint,
        tmp_path_factory.mktemp("speech") / "perception.log",
        [*LIGHT, "--speech-vocabulary", ",".join(SCENE)],
        True,
    )
    feeder = FrameFeeder(p).start()
    try:
        p.next_scene(timeout_s=60)
        _, end = send(p, np.concatenate([room(1.0, 1), cards, room(1.0, 2)]))  # the recogniser's first sentence
        settle(p, end)
        yield p
    finally:
        feeder.stop()
        p.close()


@pytest.mark.parametrize("kind", ["ahead", "gap", "overlap"])
def test_the_next_sentence_is_heard_after_a_jump_in_the_audio_stamps(perception, cards, kind: str) -> None:
    at = 25 - 5 if kind != "gap" else 25 - 12  # speech starts at chunk 25 (1 s)

    def fault(i: int, chunk: AudioChunk) -> list[AudioChunk]:
        if kind == "ahead" and i == at:
            return [chunk.model_copy(update={"stamp_ns": chunk.stamp_ns + S}), chunk]
        if kind == "gap" and at <= i < at + 10:
            return []  # lost on the way
        if kind == "overlap" and i == at:
            return [chunk.model_copy(update={"stamp_ns": chunk.stamp_ns - 3 * CHUNK_NS // 2})]
        return [chunk]

    first, end = send(perception, np.concatenate([room(1.0, 3), cards, room(1.5, 4)]), fault)
    words, texts = heard(perception, first + at * CHUNK_NS, end + 2 * S)
    settle(perception, end)
    assert words == {w: 1 for w in SCENE}, (texts, perception.log()[-3000:])
    assert "speech recognition failed" not in perception.log()
