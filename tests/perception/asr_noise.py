"""The scene-word measurement in 10 dB noise of test_perception_asr, run in a process of its own
per noise colour so that the two colours and the module's other recognitions share the cores:
each process has its own pocketsphinx recogniser."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import Future, ProcessPoolExecutor


def scene_recall_in_noise(kind: str, draws: int = 1) -> dict[str, float]:
    """Scene-word recall of the general and the combined language model over ``draws`` noise
    draws of ``kind`` noise at 10 dB SNR, the recordings' content words as the scene vocabulary."""
    from services.perception.audio import make_recognizer
    from services.perception.audio.bench import content_words, recognise, recordings, scene_recall

    recognizer = make_recognizer("pocketsphinx")
    items = recordings()
    refs = [text for _, _, text, _ in items]
    vocab = content_words(refs)
    got: dict[str, float] = {}
    for lm in ("general", "combined"):
        hyps, all_refs = [], []
        for seed in range(draws):
            hyps += recognise(items, lm, vocab if lm == "combined" else [], recognizer, kind, seed)
            all_refs += refs
        got[lm] = scene_recall(all_refs, hyps, vocab)
    return got


class NoiseJobs:
    """``scene_recall_in_noise`` for each of ``kinds``, started now in spawned processes."""

    def __init__(self, kinds: list[str]):
        self._pool = ProcessPoolExecutor(max(1, len(kinds)), mp_context=multiprocessing.get_context("spawn"))
        self._jobs: dict[str, Future] = {kind: self._pool.submit(scene_recall_in_noise, kind) for kind in kinds}

    def result(self, kind: str, timeout_s: float = 280.0) -> dict[str, float]:
        if kind not in self._jobs:  # not started with the module: measured here
            return scene_recall_in_noise(kind)
        return self._jobs[kind].result(timeout=timeout_s)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
