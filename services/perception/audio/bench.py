"""Speech benchmark of ``rgs bench perception``: voice detection cost and word error of
recognition on spoken sentences (the renderer's espeak-ng voice) in light noise, with the
default language model beside the scene language model."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from services.perception.audio import VoiceActivityDetector, make_recognizer, word_error_rate

SENTENCES = [
    "look at the red cup",
    "please look at the blue book on the table",
    "hello robot can you see me",
    "alice look at the green bottle",
    "can you see the red cup",
]
VOCAB = ["red cup", "blue book", "green bottle", "alice", "bob"]


def _timed(fn: Callable[[], Any], n: int) -> dict[str, float]:
    ms = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ms.append((time.perf_counter() - t) * 1000)
    return {"median_ms": round(float(np.median(ms)), 3), "p99_ms": round(float(np.percentile(ms, 99)), 3), "n": n}


def bench_speech() -> dict[str, Any]:
    """Voice detection and recognition on spoken sentences in light noise, beside plain webrtcvad."""
    import webrtcvad

    from simulation.render.voice import synthesize

    rng = np.random.default_rng(0)
    speech = [synthesize(s) for s in SENTENCES]
    padded = [
        np.clip(
            np.concatenate([np.zeros(5000), x, np.zeros(5000)]) + rng.normal(0, 100, len(x) + 10000), -32768, 32767
        ).astype(np.int16)
        for x in speech
    ]
    seconds = sum(len(x) for x in padded) / 16000
    vad, raw = VoiceActivityDetector(), webrtcvad.Vad(2)
    allx = np.concatenate(padded)
    gated = _timed(lambda: vad.segments(allx, 16000), 5)
    frames = [allx[i : i + 480].tobytes() for i in range(0, len(allx) - 480, 480)]
    plain = _timed(lambda: [raw.is_speech(f, 16000) for f in frames], 5)
    rec = make_recognizer()
    rows: dict[str, Any] = {
        "audio_s": round(seconds, 2),
        "vad_gated_ms_per_s": round(gated["median_ms"] / seconds, 3),
        "vad_webrtc_only_ms_per_s": round(plain["median_ms"] / seconds, 3),
    }
    for name, vocab in (("asr_default_lm", None), ("asr_scene_lm", VOCAB)):
        t = time.perf_counter()
        wer = [word_error_rate(s, rec.transcribe(x, 16000, vocab)) for s, x in zip(SENTENCES, padded)]
        rows[name] = {
            "wer": round(float(np.mean(wer)), 3),
            "real_time_factor": round((time.perf_counter() - t) / seconds, 3),
        }
    return rows
