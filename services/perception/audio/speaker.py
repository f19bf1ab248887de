"""Active speaker from voice activity and mouth motion together.

A single microphone gives no direction, so the speaker is the visible person whose mouth
moves while voice is active, and moves more then than when the room is quiet.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence

import numpy as np

TrackId = Hashable


def _inside(t: np.ndarray, segments: Sequence[tuple[float, float]]) -> np.ndarray:
    mask = np.zeros(t.shape, dtype=bool)
    for start, end in segments:
        mask |= (t >= start) & (t <= end)
    return mask


def mouth_motion(
    samples: Sequence[tuple[float, float]], segments: Sequence[tuple[float, float]]
) -> tuple[float, float]:
    """(motion while voice is active, motion otherwise): mean |Δopenness| per sample pair.

    ``samples`` are (t_s, openness) pairs of one track in time order; a pair belongs to the
    voiced part when its later sample lies inside a voice segment.
    """
    arr = np.asarray(sorted(samples), dtype=np.float64).reshape(-1, 2)
    if len(arr) < 2:
        return 0.0, 0.0
    change = np.abs(np.diff(arr[:, 1]))
    voiced = _inside(arr[1:, 0], segments)
    on = float(change[voiced].mean()) if voiced.any() else 0.0
    off = float(change[~voiced].mean()) if (~voiced).any() else 0.0
    return on, off


def active_speaker(
    voice_segments: Sequence[tuple[float, float]],
    mouth_openness: Mapping[TrackId, Sequence[tuple[float, float]]],
    min_motion: float = 0.02,
    min_ratio: float = 1.5,
) -> TrackId | None:
    """The track whose mouth moves most while voice is active, or None.

    ``voice_segments``: [(start_s, end_s)] on the same clock as the openness samples.
    ``mouth_openness``: track id → [(t_s, openness)], openness being the lip gap divided by
    the mouth width (any consistent unit works). A track qualifies when its mean change
    during voice is at least ``min_motion`` and ``min_ratio`` times its change outside voice
    (a person chewing or smiling all along does not qualify). None when nobody qualifies
    or there was no voice.
    """
    if not voice_segments:
        return None
    best, best_score = None, 0.0
    for track, samples in mouth_openness.items():
        on, off = mouth_motion(samples, voice_segments)
        if on < min_motion or on < min_ratio * off:
            continue
        score = on - off
        if score > best_score:
            best, best_score = track, score
    return best
