"""Speech for ``speak`` events (espeak-ng), room noise, and the mouth-opening envelope.

espeak-ng writes 22.05 kHz WAV; it is resampled to the bus rate (16 kHz). Renders are cached
on disk by (text, voice, pitch, speed, espeak version) under ``$RGS_CACHE_DIR/espeak`` (default
``~/.cache/rgs/espeak``) and in memory, so repeated scenarios and tests do not call espeak again.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from common.audio import BUS_RATE, load_bus_audio, read_wav, write_wav
from common.errors import MissingDependency, RgsError

log = logging.getLogger(__name__)


def espeak_binary() -> str | None:
    return shutil.which("espeak-ng")


@lru_cache(maxsize=1)
def espeak_version() -> str:
    exe = espeak_binary()
    if exe is None:
        return ""
    return subprocess.run([exe, "--version"], capture_output=True, text=True, check=False).stdout.strip()


def cache_dir(override: str | os.PathLike | None = None) -> Path:
    base = Path(override) if override else Path(os.environ.get("RGS_CACHE_DIR", Path.home() / ".cache" / "rgs"))
    return base / "espeak"


_MEMORY: dict[str, np.ndarray] = {}


def synthesize(
    text: str, voice: str = "en-us", pitch: int = 50, speed: int = 165, cache: str | os.PathLike | None = None
) -> np.ndarray:
    """16 kHz mono int16 speech of ``text`` by espeak-ng (cached on disk and in memory)."""
    exe = espeak_binary()
    if exe is None:
        raise MissingDependency("espeak-ng is not installed: apt-get install espeak-ng (needed for speak events)")
    key = hashlib.sha1(f"{text}|{voice}|{pitch}|{speed}|{espeak_version()}".encode()).hexdigest()
    if key in _MEMORY:
        return _MEMORY[key]
    path = cache_dir(cache) / f"{key}.wav"
    if path.is_file():
        try:
            pcm, rate = read_wav(path)
            if rate == BUS_RATE:
                _MEMORY[key] = pcm
                return pcm
        except RgsError:
            log.warning("ignoring a corrupt espeak cache entry %s", path)
    with tempfile.TemporaryDirectory(prefix="rgs-espeak-") as tmp:
        raw = Path(tmp) / "say.wav"
        cmd = [exe, "-v", voice, "-p", str(pitch), "-s", str(speed), "-w", str(raw), text]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0 or not raw.is_file():
            raise RgsError(f"espeak-ng failed ({done.returncode}): {done.stderr.strip()}")
        pcm = load_bus_audio(raw)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        part = path.with_suffix(f".{os.getpid()}.part")
        write_wav(part, pcm, BUS_RATE)
        os.replace(part, path)
    except OSError as exc:
        log.debug("espeak cache not written (%s)", exc)
    _MEMORY[key] = pcm
    return pcm


def pink_noise(n: int, rms: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` samples of 1/f noise with the given RMS (float, full scale = 1)."""
    if n == 0:
        return np.zeros(0)
    spectrum = np.fft.rfft(rng.normal(0.0, 1.0, n))
    f = np.fft.rfftfreq(n, 1.0 / BUS_RATE)
    f[0] = f[1] if n > 1 else 1.0
    y = np.fft.irfft(spectrum / np.sqrt(f), n)
    return y / (np.std(y) + 1e-12) * rms


def envelope(pcm: np.ndarray, hop_s: float = 0.02) -> np.ndarray:
    """Mouth opening 0..1 per ``hop_s`` from the speech loudness (RMS, normalised, smoothed)."""
    hop = int(BUS_RATE * hop_s)
    n = len(pcm) // hop
    if n == 0:
        return np.zeros(1)
    frames = pcm[: n * hop].astype(np.float64).reshape(n, hop) / 32768.0
    rms = np.sqrt(np.mean(frames**2, axis=1))
    ref = np.percentile(rms, 90) + 1e-9
    env = np.clip((rms / ref - 0.08) / 0.92, 0.0, 1.0)
    return np.convolve(env, [0.25, 0.5, 0.25], mode="same")
