"""WAV input/output and resampling to the bus format (16 kHz mono int16).

Only the standard library's ``wave`` module and scipy are used: PCM WAV files of 8, 16, 24
or 32 bits, any rate, any channel count (channels are averaged to mono).
"""

from __future__ import annotations

import math
import wave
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


def read_wav(path: str | Path) -> tuple[Pcm, int]:
    """Read a PCM WAV file as (mono int16 samples, sample rate).

    Raises ConfigError naming the file when it is missing, empty, not a WAV or truncated.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"WAV file {path} does not exist")
    try:
        with wave.open(str(path), "rb") as w:
            channels, width, rate, n = w.getnchannels(), w.getsampwidth(), w.getframerate(), w.getnframes()
            raw = w.readframes(n)
    except (wave.Error, EOFError) as exc:
        raise ConfigError(f"{path} is not a readable PCM WAV file: {exc}") from None
    if rate <= 0 or channels <= 0:
        raise ConfigError(f"{path}: invalid WAV header (rate {rate}, channels {channels})")
    usable = len(raw) - len(raw) % (width * channels)
    if usable == 0:
        raise ConfigError(f"{path}: WAV file has no audio samples")
    if usable < n * width * channels:
        raise ConfigError(f"{path}: WAV file is truncated ({usable // (width * channels)} of {n} frames)")
    mono = _pcm_to_float(raw[:usable], width).reshape(-1, channels).mean(axis=1)
    return float_to_int16(mono), rate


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
