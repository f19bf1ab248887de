"""Long WAV files are read in blocks: reading one takes about the memory of its samples, never
a float64 copy of the whole file."""

from __future__ import annotations

import tracemalloc
import wave

import numpy as np
import pytest

from common.audio import read_wav, wav_blocks
from common.errors import ConfigError


def _silent_wav(path, minutes: float, rate: int = 16000, channels: int = 1) -> int:
    frames = int(minutes * 60 * rate)
    block = np.zeros(rate * 10 * channels, dtype="<i2").tobytes()
    with wave.open(str(path), "wb") as w:
        w.setnchannels(channels)
        w.setsampwidth(2)
        w.setframerate(rate)
        written = 0
        while written < frames:
            n = min(rate * 10, frames - written)
            w.writeframes(block[: n * 2 * channels])
            written += n
    return frames


def test_a_20_minute_wav_is_read_in_about_its_own_memory(tmp_path):
    path = tmp_path / "silence.wav"
    frames = _silent_wav(path, 20, channels=2)
    tracemalloc.start()
    try:
        pcm, rate = read_wav(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert rate == 16000 and len(pcm) == frames and pcm.dtype == np.int16 and not pcm.any()
    # the int16 samples themselves (38 MB), plus one block's temporaries
    assert peak < pcm.nbytes + 16 * 2**20, f"peak {peak / 2**20:.0f} MiB for {pcm.nbytes / 2**20:.0f} MiB of samples"


def test_blocks_stream_the_file_and_a_truncated_one_is_an_error(tmp_path):
    path = tmp_path / "tone.wav"
    rate = 8000
    x = (np.sin(np.arange(rate * 3) * 0.05) * 10000).astype(np.int16)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(x.tobytes())
    blocks = list(wav_blocks(path, block_frames=5000))
    assert [len(b) for b in blocks] == [5000] * 4 + [4000]
    assert np.array_equal(np.concatenate(blocks), x)
    assert np.array_equal(read_wav(path)[0], x)
    data = path.read_bytes()
    (tmp_path / "cut.wav").write_bytes(data[: len(data) // 2])
    with pytest.raises(ConfigError, match="truncated"):
        read_wav(tmp_path / "cut.wav")
