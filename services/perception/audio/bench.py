"""Speech benchmark of ``rgs bench perception``: voice detection cost and word error of
recognition on spoken sentences (the renderer's espeak-ng voice) in light noise, with the
default language model beside the scene language model; and voice detection in broadband
noise (``detection_in_noise``): real read speech (tests/data/speech, espeak-ng sentences
where that folder is absent) mixed with white and pink noise at 10 and 5 dB SNR over the
speech's power, Silero beside the webrtc backend in the same run, with their false alarms
and recognised words on noise alone; and recognition of the real recordings through the
service's own speech path (``recognition``): word error clean and in 10 dB white and pink
noise with the general and the combined language model, scene-word recall, the word error
with scene words none of them says, the real-time factor and the latency from the end of a
voiced segment to its words."""

from __future__ import annotations

import json
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from common.benchmark import timed
from services.perception.audio import VoiceActivityDetector, make_recognizer, word_error_rate

RATE = 16000
RECORDINGS = Path(__file__).resolve().parents[3] / "tests" / "data" / "speech"
NOISES = ("white", "pink")
SNRS_DB = (10.0, 5.0)
BACKENDS = ("silero", "webrtc")

SENTENCES = [
    "look at the red cup",
    "please look at the blue book on the table",
    "hello robot can you see me",
    "alice look at the green bottle",
    "can you see the red cup",
]
VOCAB = ["red cup", "blue book", "green bottle", "alice", "bob"]


def colored_noise(kind: str, n: int, seed: int) -> np.ndarray:
    """Unit-RMS white, pink (1/f power) or brown (1/f^2) noise of ``n`` samples."""
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, 1 / RATE)
    f[0] = f[1]
    power = {"white": 0.0, "pink": 1.0, "brown": 2.0}[kind]
    y = np.fft.irfft(np.fft.rfft(rng.normal(0, 1, n)) / f ** (power / 2), n)
    return y / np.std(y)


def mix_at_snr(speech: np.ndarray, span_s: tuple[float, float], kind: str, snr_db: float, seed: int) -> np.ndarray:
    """``speech`` plus noise ``snr_db`` below the speech's power over ``span_s`` (its words)."""
    x = speech.astype(np.float64)
    voiced = x[int(span_s[0] * RATE) : int(span_s[1] * RATE)]
    noise = colored_noise(kind, len(x), seed) * np.sqrt(np.mean(voiced**2) / 10 ** (snr_db / 10))
    return np.clip(np.round(x + noise), -32768, 32767).astype(np.int16)


def _speech_set() -> tuple[str, list[tuple[np.ndarray, tuple[float, float]]]]:
    """(source, [(samples with 0.5 s of silence around, words span in s)])."""
    pad = np.zeros(RATE // 2, np.int16)
    meta_file = RECORDINGS / "transcripts.json"
    if meta_file.is_file():
        from common.audio import read_wav

        meta = json.loads(meta_file.read_text())
        out = []
        for name, m in meta.items():
            if m["speech_s"]:
                pcm, _ = read_wav(RECORDINGS / name)
                out.append((np.concatenate([pad, pcm, pad]), (m["speech_s"][0] + 0.5, m["speech_s"][1] + 0.5)))
        return "tests/data/speech (read speech)", out
    from simulation.render.voice import synthesize

    out = []
    for s in SENTENCES:
        pcm = synthesize(s)
        loud = np.flatnonzero(np.abs(pcm.astype(np.int32)) > 0.05 * np.abs(pcm.astype(np.int32)).max())
        out.append((np.concatenate([pad, pcm, pad]), (0.5 + loud[0] / RATE, 0.5 + loud[-1] / RATE)))
    return "espeak-ng sentences", out


def _words_from_noise(backend: str, recognizer) -> tuple[int, int]:
    """(words the speech tracker reports, recognition streams it opens) on 4.5 s of white,
    pink and brown noise at -40, -20 and -6 dBFS (40 ms chunks, 1.5 s windows)."""
    from common.messages import AudioChunk
    from services.perception.speech import SpeechSettings, SpeechTracker

    words, opened, S, chunk = 0, [], 1_000_000_000, RATE // 25
    for kind in ("white", "pink", "brown"):
        x = np.concatenate(
            [colored_noise(kind, int(1.5 * RATE), i) * 10 ** (db / 20) for i, db in enumerate((-40, -20, -6))]
        )
        pcm = np.clip(np.round(x * 32768), -32768, 32767).astype(np.int16)
        tracker = SpeechTracker(SpeechSettings(vad=backend, asr_wait_s=10.0))
        tracker._make_recognizer = lambda: recognizer
        make_stream = tracker._stream
        tracker._stream = lambda vocabulary, make=make_stream: opened.append(1) or make(vocabulary)
        try:
            i = 0
            for w in range(3):
                end = int((w + 1) * 1.5 * S)
                while i * chunk < len(pcm) and i * chunk * S // RATE < end:
                    data = pcm[i * chunk : (i + 1) * chunk].tobytes()
                    tracker.add(AudioChunk(index=i, stamp_ns=i * chunk * S // RATE, sample_rate=RATE, data=data))
                    i += 1
                result = tracker.close_window(end - int(1.5 * S), end, {}, VOCAB)
                words += sum(len(text.split()) for text, _, _ in result.texts)
        finally:
            if tracker._worker is not None:  # end an open stream: the next tracker shares the recogniser
                tracker._worker.request(True, []).result(timeout=30.0)
            tracker.close()
    return words, len(opened)


def _run_as_in_the_tracker(vad: VoiceActivityDetector, pcm: np.ndarray) -> None:
    """A streaming backend on 40 ms chunks; one that takes buffers on 1.5 s windows."""
    if vad.streams:
        stream, chunk = vad.stream(), RATE // 25
        for i in range(0, len(pcm), chunk):
            stream.push(pcm[i : i + chunk], RATE)
    else:
        window = int(1.5 * RATE)
        for i in range(0, len(pcm), window):
            vad.segments(pcm[i : i + window], RATE)


def detection_in_noise(draws: int = 10, recognizer=None) -> dict[str, Any]:
    """Per backend: the share of (recording, noise draw) trials in which speech is found (a
    segment overlapping the words), per noise colour and SNR; the median and largest onset
    error (s) where found; segments found on noise alone (white, pink, brown at -60 to -3
    dBFS, 3 draws of 2 s each); ms per second of audio (Silero streamed in 40 ms chunks,
    webrtc on whole 1.5 s windows); and, given a recogniser, the words the speech tracker
    reports on noise alone and the recognition streams it opens there."""
    source, speech = _speech_set()
    out: dict[str, Any] = {"speech": source, "recordings": len(speech), "draws": draws, "snr_db": list(SNRS_DB)}
    noise_only = [
        np.clip(np.round(colored_noise(kind, 2 * RATE, seed) * 10 ** (db / 20) * 32768), -32768, 32767).astype(np.int16)
        for kind in ("white", "pink", "brown")
        for db in (-60, -40, -25, -12, -3)
        for seed in range(3)
    ]
    allx = np.concatenate([x for x, _ in speech])
    seconds = len(allx) / RATE
    for backend in BACKENDS:
        row: dict[str, Any] = {}
        for kind in NOISES:
            for snr in SNRS_DB:
                found, errors = 0, []
                for pcm, span in speech:
                    for seed in range(draws):
                        vad = VoiceActivityDetector(backend)
                        hits = [
                            (a, b)
                            for a, b in vad.segments(mix_at_snr(pcm, span, kind, snr, seed), RATE)
                            if b > span[0] and a < span[1]
                        ]
                        found += bool(hits)
                        if hits:
                            errors.append(abs(hits[0][0] - span[0]))
                row[f"{kind}_{snr:g}db"] = {
                    "rate": round(found / (len(speech) * draws), 3),
                    "onset_error_median_s": round(float(np.median(errors)), 3) if errors else None,
                    "onset_error_max_s": round(float(np.max(errors)), 3) if errors else None,
                }
        row["noise_only_segments"] = sum(len(VoiceActivityDetector(backend).segments(x, RATE)) for x in noise_only)
        vad = VoiceActivityDetector(backend)
        row["ms_per_s"] = round(timed(partial(_run_as_in_the_tracker, vad, allx), 3)["median_ms"] / seconds, 3)
        if recognizer is not None:
            row["words_from_noise_only"], row["asr_streams_on_noise_only"] = _words_from_noise(backend, recognizer)
        out[backend] = row
    return out


# Words of the recordings that are not scene-like (besides asr.FUNCTION_WORDS): adverbs and
# verbs. The rest — nouns, adjectives, numbers, names — is the scene vocabulary of the
# scene-word check (no recording names a thing on a table, so its own content words stand in).
NOT_SCENE_WORDS = frozenset("go like still made ill unless rather much more even himself".split())
OOD_VOCABULARY = VOCAB  # scene words that none of the recordings says


def recordings() -> list[tuple[str, np.ndarray, str, tuple[float, float]]]:
    """(name, samples, transcript, words span in s) of every read-speech recording of
    tests/data/speech (transcripts.json and recognition.json)."""
    from common.audio import read_wav

    out = []
    for meta_name in ("transcripts.json", "recognition.json"):
        meta = json.loads((RECORDINGS / meta_name).read_text())
        for name, m in meta.items():
            if m["speech_s"]:
                out.append((name, read_wav(RECORDINGS / name)[0], m["text"], tuple(m["speech_s"])))
    return out


def content_words(texts: list[str]) -> list[str]:
    """The scene vocabulary of the scene-word check: the texts' words less function words."""
    from services.perception.audio.asr import FUNCTION_WORDS, words_of

    return [w for w in words_of(texts) if w not in FUNCTION_WORDS | NOT_SCENE_WORDS]


def pooled_wer(refs: list[str], hyps: list[str]) -> float:
    """Word errors over all references divided by their words."""
    n = sum(len(r.split()) for r in refs)
    return sum(word_error_rate(r, h) * len(r.split()) for r, h in zip(refs, hyps)) / max(n, 1)


def scene_recall(refs: list[str], hyps: list[str], vocabulary: list[str]) -> float:
    """Share of the references' words in ``vocabulary`` that the hypotheses have (counted)."""
    from collections import Counter

    v, hit, total = set(vocabulary), 0, 0
    for r, h in zip(refs, hyps):
        want, got = Counter(w for w in r.split() if w in v), Counter(h.split())
        total += sum(want.values())
        hit += sum(min(c, got[w]) for w, c in want.items())
    return hit / max(total, 1)


def recognise(
    items, language_model: str, vocabulary: list[str], recognizer, kind: str | None = None, seed: int = 0, **settings
) -> list[str]:
    """Transcripts of ``items`` (from ``recordings()``) through the service's speech path
    (``speech.transcribe_recording``), with 1 s of silence before each, in ``kind`` noise at
    10 dB SNR over the speech's power (None: clean)."""
    from services.perception.speech import SpeechSettings, transcribe_recording

    out = []
    for i, (_, pcm, _, span) in enumerate(items):
        x = np.concatenate([np.zeros(RATE, np.int16), pcm])
        if kind is not None:
            x = mix_at_snr(x, (span[0] + 1.0, span[1] + 1.0), kind, 10.0, 1000 * seed + i)
        s = SpeechSettings(asr_wait_s=30.0, language_model=language_model, **settings)
        out.append(transcribe_recording(x, RATE, s, vocabulary, recognizer=recognizer).transcript)
    return out


def recognition_latency(items, vocabulary: list[str], recognizer, cycle_s: float = 1.5) -> dict[str, Any]:
    """Fed at real time (as a microphone would, 40 ms chunks, 1.5 s windows, the service's
    0.08 s wait at a close): seconds from the chunk that ends a voiced segment to its words
    (``segment_end_to_words_s``), from the end of the last word to its words
    (``speech_end_to_words_s``, the voice detector's closing silence included), and how many
    cycles after the one in which the last word ended its words were ready for (0: the same,
    1: the next)."""
    from services.perception.speech import SpeechSettings, transcribe_recording

    lead = 0.5
    seg, speech, late = [], [], []
    for _, pcm, _, span in items:
        x = np.concatenate([np.zeros(int(lead * RATE), np.int16), pcm])
        heard = transcribe_recording(x, RATE, SpeechSettings(), vocabulary, recognizer=recognizer, pace=1.0)
        seg += heard.latencies_s
        if heard.ready_s:
            end, ready = span[1] + lead, heard.ready_s[-1]
            speech.append(ready - end)
            late.append(int(ready // cycle_s) - int(end // cycle_s))

    def pct(v: list[float]) -> dict[str, Any]:
        if not v:
            return {"p50": None, "p95": None, "n": 0}
        return {"p50": round(float(np.percentile(v, 50)), 3), "p95": round(float(np.percentile(v, 95)), 3), "n": len(v)}

    return {
        "segment_end_to_words_s": pct(seg),
        "speech_end_to_words_s": pct(speech),
        "cycles_late": {str(k): late.count(k) for k in sorted(set(late))},
    }


def first_utterance(
    items, vocabulary: list[str], recognizer, lead_s: float = 1.0, gap_s: float = 1.5
) -> dict[str, Any]:
    """Word error of a recogniser's first utterance beside the same sentence said again: each
    recording twice in faint room noise through the service's speech path, on a fresh
    tracker (the first utterance of a process; the second finds the decoders warm)."""
    from services.perception.speech import SpeechSettings, transcribe_recording

    refs, first, again = [], [], []
    for i, (_, pcm, text, _) in enumerate(items):
        n = int((lead_s + len(pcm) / RATE + gap_s) * RATE)
        x = np.concatenate([np.zeros(int(lead_s * RATE), np.int16), pcm, np.zeros(int(gap_s * RATE), np.int16), pcm])
        room = np.round(colored_noise("pink", len(x), i) * 30).astype(np.int16)
        heard = transcribe_recording(x + room, RATE, SpeechSettings(asr_wait_s=30.0), vocabulary, recognizer=recognizer)
        split = (n - int(0.3 * RATE)) / RATE  # the second saying starts at n (its pre-roll before)
        refs.append(text)
        first.append(" ".join(t for t, at in heard.texts if at < split))
        again.append(" ".join(t for t, at in heard.texts if at >= split))
    return {"wer_first": round(pooled_wer(refs, first), 3), "wer_again": round(pooled_wer(refs, again), 3)}


def recognition(draws: int = 2, recognizer=None, latency: bool = True) -> dict[str, Any]:
    """Word error and scene words on the real recordings: clean and in 10 dB white and pink
    noise (``draws`` noise draws each), general vs combined language model (the latter with
    the recordings' content words as the scene vocabulary); the combined model with scene
    words that none of the recordings says (out-of-domain speech); the recogniser's real-time
    factor (combined model, noise suppression on, wall clock, this machine); and, fed at real
    time, the latencies of ``recognition_latency``."""
    from services.perception.audio.asr import open_stream

    rec = recognizer or make_recognizer()
    items = recordings()
    refs = [t for _, _, t, _ in items]
    vocab = content_words(refs)
    out: dict[str, Any] = {"recordings": len(items), "words": sum(len(r.split()) for r in refs), "draws": draws}
    out["scene_vocabulary"] = vocab
    for kind in (None, "white", "pink"):
        row: dict[str, Any] = {}
        for lm in ("general", "combined"):
            hyps, all_refs = [], []
            for seed in range(1 if kind is None else draws):
                hyps += recognise(items, lm, vocab if lm == "combined" else [], rec, kind, seed)
                all_refs += refs
            row[lm] = {
                "wer": round(pooled_wer(all_refs, hyps), 3),
                "scene_recall": round(scene_recall(all_refs, hyps, vocab), 3),
            }
        out["clean" if kind is None else f"{kind}_10db"] = row
    default = recognise(items, "combined", [], rec)
    ood = recognise(items, "combined", list(OOD_VOCABULARY), rec)
    out["clean"]["combined_default_vocabulary"] = {"wer": round(pooled_wer(refs, default), 3)}
    out["clean"]["combined_ood_vocabulary"] = {
        "wer": round(pooled_wer(refs, ood), 3),
        "vocabulary": list(OOD_VOCABULARY),
    }
    busy, audio = 0.0, 0.0
    room = np.round(colored_noise("pink", RATE // 2, 0) * 30).astype(np.int16)  # faint room noise: the filter runs
    for _, pcm, _, _ in items:
        t = time.perf_counter()
        st = open_stream(rec, vocab, "combined", noise=room)
        for i in range(0, len(pcm), RATE // 25):
            st.feed(pcm[i : i + RATE // 25])
        st.finish()
        busy += time.perf_counter() - t
        audio += len(pcm) / RATE
    out["real_time_factor"] = round(busy / audio, 3)
    out["first_utterance"] = first_utterance(items, vocab, rec)
    if latency:
        out["latency"] = recognition_latency(items, vocab, rec)
    return out


def bench_speech() -> dict[str, Any]:
    """Voice detection and recognition on spoken sentences in light noise, beside plain
    webrtcvad; voice detection in broadband noise, Silero beside webrtc."""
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
    vad, raw = VoiceActivityDetector("webrtc"), webrtcvad.Vad(2)
    allx = np.concatenate(padded)
    gated = timed(lambda: vad.segments(allx, 16000), 5)
    frames = [allx[i : i + 480].tobytes() for i in range(0, len(allx) - 480, 480)]
    plain = timed(lambda: [raw.is_speech(f, 16000) for f in frames], 5)
    rec = make_recognizer()
    silero = VoiceActivityDetector("silero")
    rows: dict[str, Any] = {
        "audio_s": round(seconds, 2),
        "vad_gated_ms_per_s": round(gated["median_ms"] / seconds, 3),
        "vad_webrtc_only_ms_per_s": round(plain["median_ms"] / seconds, 3),
        "vad_silero_ms_per_s": round(timed(lambda: silero.segments(allx, 16000), 5)["median_ms"] / seconds, 3),
    }
    for name, vocab in (("asr_default_lm", None), ("asr_scene_lm", VOCAB)):
        t = time.perf_counter()
        wer = [word_error_rate(s, rec.transcribe(x, 16000, vocab)) for s, x in zip(SENTENCES, padded)]
        rows[name] = {
            "wer": round(float(np.mean(wer)), 3),
            "real_time_factor": round((time.perf_counter() - t) / seconds, 3),
        }
    rows["detection_in_noise"] = detection_in_noise(recognizer=rec)
    rows["recognition"] = recognition(recognizer=rec)
    return rows
