"""Speech for ``speak`` events (espeak-ng), room noise, and the mouth-opening envelope.

One speech engine for every machine: the espeak-ng library shipped in the ``espeakng-loader``
wheel (a pip dependency, so no system package is needed), driven through ctypes in synchronous
mode; the ``espeak-ng`` program is used only where that wheel is absent. The engine speaks at its
own rate (22.05 kHz), resampled to the bus rate (16 kHz). Renders are cached on disk by (text,
voice, pitch, speed, engine and its version) under ``$RGS_CACHE_DIR/espeak`` (default
``~/.cache/rgs/espeak``) and in memory, so repeated scenarios and tests do not synthesise again.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Protocol

import numpy as np

from common.audio import BUS_RATE, load_bus_audio, read_wav, resample, write_wav
from common.errors import MissingDependency, RgsError
from simulation.render import espeak_lib

log = logging.getLogger(__name__)
INSTALL = "pip install espeakng-loader==0.2.4 (or apt-get install espeak-ng)"


class Engine(Protocol):
    name: str  # which engine and its version, for messages and the cache key

    def speak(self, text: str, voice: str, pitch: int, speed: int) -> np.ndarray:
        """16 kHz mono int16 speech."""
        ...


class LibraryEngine:
    """libespeak-ng through ctypes (``espeak_lib``), one utterance per short child process.

    The library keeps state from one utterance to the next (its pitch-flutter phase), so each
    one is spoken by a fresh process: the same sentence is the same sound whatever came before,
    and a fault in the library cannot take the calling service down."""

    def __init__(self, library: str, data: str) -> None:
        self.library, self.data = library, data
        try:
            self.version = espeak_lib.version(library)
        except espeak_lib.EspeakError as exc:
            raise MissingDependency(f"{exc}: {INSTALL}") from None
        self.name = f"libespeak-ng {self.version}"

    def speak(self, text: str, voice: str, pitch: int, speed: int) -> np.ndarray:
        cmd = [sys.executable, "-I", "-S", espeak_lib.__file__, self.library, self.data, voice, str(pitch), str(speed)]
        done = subprocess.run(cmd, input=text.encode("utf-8"), capture_output=True, check=False)
        if done.returncode != 0 or len(done.stdout) < 4:
            raise RgsError(f"espeak-ng failed ({done.returncode}): {done.stderr.decode(errors='replace').strip()}")
        rate = int.from_bytes(done.stdout[:4], "little")
        return resample(np.frombuffer(done.stdout[4:], np.int16), rate, BUS_RATE)


class ProgramEngine:
    """The ``espeak-ng`` program (a system package), writing a WAV file per sentence."""

    def __init__(self, exe: str) -> None:
        self.exe = exe
        done = subprocess.run([exe, "--version"], capture_output=True, text=True, check=False)
        self.version = done.stdout.split("Data at")[0].strip()  # "eSpeak NG text-to-speech: 1.51"
        self.name = f"espeak-ng program {self.version}"

    def speak(self, text: str, voice: str, pitch: int, speed: int) -> np.ndarray:
        with tempfile.TemporaryDirectory(prefix="rgs-espeak-") as tmp:
            raw = Path(tmp) / "say.wav"
            cmd = [self.exe, "-v", voice, "-p", str(pitch), "-s", str(speed), "-w", str(raw), text]
            done = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if done.returncode != 0 or not raw.is_file():
                raise RgsError(f"espeak-ng failed ({done.returncode}): {done.stderr.strip()}")
            return load_bus_audio(raw)


def wheel_paths() -> tuple[str, str] | None:
    """The library and data folder of the ``espeakng-loader`` wheel, or None where it is absent."""
    try:
        import espeakng_loader
    except ImportError:
        return None
    try:
        library, data = espeakng_loader.get_library_path(), espeakng_loader.get_data_path()
    except (RuntimeError, OSError) as exc:
        log.warning("espeakng-loader is installed but incomplete: %s", exc)
        return None
    return (library, data) if Path(library).is_file() else None


def _find_engine() -> Engine | None:
    paths = wheel_paths()
    if paths is not None:
        try:
            return LibraryEngine(*paths)
        except MissingDependency as exc:
            log.warning("the espeak-ng library of espeakng-loader does not load (%s); trying the program", exc)
    exe = shutil.which("espeak-ng")
    return ProgramEngine(exe) if exe else None


_ENGINE_LOCK = threading.Lock()
_ENGINE: list[Engine] = []  # the one engine of this process, once found


def speech_engine() -> Engine | None:
    """The engine this process speaks with (found once), or None where there is none at all."""
    with _ENGINE_LOCK:
        if not _ENGINE:
            found = _find_engine()
            if found is None:
                return None
            _ENGINE.append(found)
        return _ENGINE[0]


def require_engine() -> Engine:
    """The speech engine, or MissingDependency saying what to install."""
    engine = speech_engine()
    if engine is None:
        raise MissingDependency(
            f"no speech engine for speak events: neither the espeak-ng library nor program; {INSTALL}"
        )
    return engine


def cache_dir(override: str | os.PathLike | None = None) -> Path:
    base = Path(override) if override else Path(os.environ.get("RGS_CACHE_DIR", Path.home() / ".cache" / "rgs"))
    return base / "espeak"


_MEMORY: dict[str, np.ndarray] = {}


def synthesize(
    text: str, voice: str = "en-us", pitch: int = 50, speed: int = 165, cache: str | os.PathLike | None = None
) -> np.ndarray:
    """16 kHz mono int16 speech of ``text`` by espeak-ng (cached on disk and in memory)."""
    engine = require_engine()
    key = hashlib.sha1(f"{text}|{voice}|{pitch}|{speed}|{engine.name}".encode()).hexdigest()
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
    pcm = engine.speak(text, voice, pitch, speed)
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
