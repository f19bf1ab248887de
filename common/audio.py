"""WAV input/output and resampling to the bus format (16 kHz mono int16).

Only the standard library's ``wave`` module and scipy are used: PCM WAV files of 8, 16, 24
or 32 bits, any rate, any channel count (channels are averaged to mono).
"""

from __future__ import annotations

import math
import wave
from collections.abc import Iterator
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from common.errors import ConfigError

BUS_RATE = 16000
Pcm = NDArray[np.int16]  # mono samples at their rate


def _pcm_to_float(raw: bytes, width: int) -> NDArray[np.float64]:
    """Little-endian PCM samples of ``width`` bytes → float64 in [-1, 1)."""
    if width == 1:  # 8-bit WAV is unsigned
        return (np.frombuffer(raw, np.uint8).astype(np.float64) - 128.0) / 128.0
    if width == 2:
        return np.frombuffer(raw, "<i2").astype(np.float64) / 32768.0
    if width == 3:
        b = np.frombuffer(raw, np.uint8).reshape(-1, 3).astype(np.int32)
        v = b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16)
        v = np.where(v >= 1 << 23, v - (1 << 24), v)
        return v.astype(np.float64) / float(1 << 23)
    if width == 4:
        return np.frombuffer(raw, "<i4").astype(np.float64) / float(1 << 31)
    raise ConfigError(f"unsupported WAV sample width {width} bytes")


BLOCK_FRAMES = 1 << 16  # WAV frames read and converted at a time (a second or so: memory stays small)


def wav_info(path: str | Path) -> tuple[int, int]:
    """(sample rate, frames) of a PCM WAV file, from its header; ConfigError as ``read_wav``."""
    with _open_wav(Path(path)) as w:
        return w.getframerate(), w.getnframes()


def _open_wav(path: Path) -> wave.Wave_read:
    if not path.is_file():
        raise ConfigError(f"WAV file {path} does not exist")
    try:
        w = wave.open(str(path), "rb")
    except (wave.Error, EOFError) as exc:
        raise ConfigError(f"{path} is not a readable PCM WAV file: {exc}") from None
    if w.getframerate() <= 0 or w.getnchannels() <= 0:
        w.close()
        raise ConfigError(f"{path}: invalid WAV header (rate {w.getframerate()}, channels {w.getnchannels()})")
    return w


def wav_blocks(path: str | Path, block_frames: int = BLOCK_FRAMES) -> Iterator[Pcm]:
    """A PCM WAV file as consecutive blocks of mono int16 samples at its own rate, read and
    converted ``block_frames`` at a time (an hour-long file never sits in memory as floats).
    ConfigError naming the file when it is missing, not a WAV, empty or truncated."""
    path = Path(path)
    with _open_wav(path) as w:
        channels, width, n = w.getnchannels(), w.getsampwidth(), w.getnframes()
        if width not in (1, 2, 3, 4):
            raise ConfigError(f"unsupported WAV sample width {width} bytes")
        frame_bytes, got = width * channels, 0
        while got < n:
            try:
                raw = w.readframes(min(block_frames, n - got))
            except (wave.Error, EOFError) as exc:
                raise ConfigError(f"{path} is not a readable PCM WAV file: {exc}") from None
            usable = len(raw) - len(raw) % frame_bytes
            if usable == 0:
                break
            got += usable // frame_bytes
            yield float_to_int16(_pcm_to_float(raw[:usable], width).reshape(-1, channels).mean(axis=1))
        if got == 0:
            raise ConfigError(f"{path}: WAV file has no audio samples")
        if got < n:
            raise ConfigError(f"{path}: WAV file is truncated ({got} of {n} frames)")


def read_wav(path: str | Path) -> tuple[Pcm, int]:
    """Read a PCM WAV file as (mono int16 samples, sample rate), converted in blocks
    (``wav_blocks``): the memory it takes is about that of the samples it returns.

    Raises ConfigError naming the file when it is missing, empty, not a WAV or truncated.
    """
    rate, n = wav_info(path)
    out = np.empty(n, dtype=np.int16)
    at = 0
    for block in wav_blocks(path):
        out[at : at + len(block)] = block
        at += len(block)
    return out[:at], rate


def write_wav(path: str | Path, pcm: NDArray[Any], sample_rate: int = BUS_RATE) -> None:
    """Write mono int16 samples as a 16-bit PCM WAV file."""
    pcm = np.asarray(pcm, dtype=np.int16)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(int(sample_rate))
        w.writeframes(pcm.astype("<i2").tobytes())


def float_to_int16(x: NDArray[np.floating[Any]]) -> Pcm:
    """Float samples in [-1, 1] → int16 (clipped)."""
    return cast(Pcm, np.clip(np.round(np.asarray(x, dtype=np.float64) * 32768.0), -32768, 32767).astype(np.int16))


def resample(pcm: NDArray[Any], rate_in: int, rate_out: int = BUS_RATE) -> Pcm:
    """Polyphase resampling of int16 samples (exact rational ratio, e.g. 22050 → 16000)."""
    if rate_in == rate_out:
        return np.asarray(pcm, dtype=np.int16)
    from scipy.signal import resample_poly

    g = math.gcd(int(rate_in), int(rate_out))
    y = resample_poly(np.asarray(pcm, dtype=np.float64), rate_out // g, rate_in // g)
    return cast(Pcm, np.clip(np.round(y), -32768, 32767).astype(np.int16))


def load_bus_audio(path: str | Path) -> Pcm:
    """A WAV file as 16 kHz mono int16 (resampled when needed)."""
    pcm, rate = read_wav(path)
    return resample(pcm, rate, BUS_RATE)
