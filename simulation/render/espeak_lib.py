"""The espeak-ng library through ctypes, standard library only.

``speak(library, data, text, voice, pitch, speed)`` initialises libespeak-ng in synchronous mode,
collects the samples its synthesis callback hands over and returns them as 16-bit PCM bytes at
the library's rate. The library keeps state across utterances (the phase of its pitch flutter is
a static that nothing resets), so the same sentence comes out slightly different depending on
what was said before; run as a script, one utterance per process, it is the same every time:

    python -I -S espeak_lib.py LIBRARY DATA VOICE PITCH SPEED < text  > pcm

writes ``<rate as 4 bytes little-endian><int16 samples>`` to stdout, or one line on stderr and
exit code 1.
"""

from __future__ import annotations

import ctypes
import sys
from typing import Any

# espeak_lib.h
AUDIO_OUTPUT_SYNCHRONOUS = 2
RATE, PITCH = 1, 3
CHARS_UTF8, PHONEMES, ENDPAUSE = 1, 0x100, 0x1000
POS_CHARACTER = 1
SYNTH_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.c_void_p)


class EspeakError(Exception):
    """The library did not load, start, know the voice or speak."""


def _bind(library: str) -> ctypes.CDLL:
    lib = ctypes.CDLL(library)
    lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
    lib.espeak_Initialize.restype = ctypes.c_int
    lib.espeak_Info.argtypes = [ctypes.c_void_p]
    lib.espeak_Info.restype = ctypes.c_char_p
    lib.espeak_SetSynthCallback.argtypes = [SYNTH_CALLBACK]
    lib.espeak_SetSynthCallback.restype = None
    lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
    lib.espeak_SetVoiceByName.restype = ctypes.c_int
    lib.espeak_SetParameter.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
    lib.espeak_SetParameter.restype = ctypes.c_int
    lib.espeak_Synth.argtypes = [
        ctypes.c_char_p,
        ctypes.c_size_t,
        ctypes.c_uint,
        ctypes.c_int,
        ctypes.c_uint,
        ctypes.c_uint,
        ctypes.c_void_p,
        ctypes.c_void_p,
    ]
    lib.espeak_Synth.restype = ctypes.c_int
    lib.espeak_Synchronize.argtypes = []
    lib.espeak_Synchronize.restype = ctypes.c_int
    return lib


def version(library: str) -> str:
    """The library's version string (``espeak_Info``), without starting synthesis."""
    try:
        lib = _bind(library)
    except (OSError, AttributeError) as exc:
        raise EspeakError(f"the espeak-ng library {library} does not load: {exc}") from None
    return (lib.espeak_Info(None) or b"").decode(errors="replace")


def speak(library: str, data: str, text: str, voice: str, pitch: int, speed: int) -> tuple[bytes, int]:
    """16-bit PCM of ``text`` and its sample rate (``speed`` in words per minute, ``pitch`` 0..99)."""
    try:
        lib = _bind(library)
    except (OSError, AttributeError) as exc:
        raise EspeakError(f"the espeak-ng library {library} does not load: {exc}") from None
    rate = lib.espeak_Initialize(AUDIO_OUTPUT_SYNCHRONOUS, 0, data.encode(), 0)
    if rate <= 0:
        raise EspeakError(f"the espeak-ng library did not start with its data {data} ({rate})")
    chunks: list[bytes] = []

    def on_samples(wav: Any, count: int, _events: Any) -> int:
        if count > 0 and wav:
            chunks.append(ctypes.string_at(wav, 2 * count))
        return 0  # go on

    callback = SYNTH_CALLBACK(on_samples)
    lib.espeak_SetSynthCallback(callback)
    if lib.espeak_SetVoiceByName(voice.encode()) != 0:
        raise EspeakError(f"espeak-ng has no voice {voice!r}")
    lib.espeak_SetParameter(RATE, int(speed), 0)
    lib.espeak_SetParameter(PITCH, int(pitch), 0)
    raw = text.encode("utf-8") + b"\0"
    flags = CHARS_UTF8 | PHONEMES | ENDPAUSE  # as the espeak-ng program passes them
    code = lib.espeak_Synth(raw, len(raw), 0, POS_CHARACTER, 0, flags, None, None)
    lib.espeak_Synchronize()
    if code != 0:
        raise EspeakError(f"espeak-ng did not speak ({code})")
    return b"".join(chunks), rate


def main(argv: list[str]) -> int:
    if len(argv) != 5:
        print("usage: espeak_lib.py LIBRARY DATA VOICE PITCH SPEED < text", file=sys.stderr)
        return 2
    library, data, voice, pitch, speed = argv
    try:
        pcm, rate = speak(library, data, sys.stdin.read(), voice, int(pitch), int(speed))
    except (EspeakError, ValueError) as exc:
        print(exc, file=sys.stderr)
        return 1
    sys.stdout.buffer.write(rate.to_bytes(4, "little") + pcm)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
