"""``rgs bench reasoning``: what the reasoner adds to a cycle beyond the VLM call.

Measured per cycle on simulated scenes of the public suite (with rendered marked images):

* ``baseline``: decode the scene's wire bytes and encode a GazeTarget — the floor of any
  reasoner service;
* ``rules``: the full rule reasoner cycle (Reasoner.reason with the rules backend);
* ``vlm_overhead``: a VLM cycle against a local chat-completions double that answers at once,
  minus the HTTP exchange itself (prompt synthesis, image data URLs, request body, thread
  hand-off, parsing, validation, target) — the figure the target (<= 5 ms) is about;
* ``memory``: MemoryBuffer add + history(images) per cycle.
"""

from __future__ import annotations

import json
import platform
import statistics
import time
from pathlib import Path

from common.codec import decode, encode
from common.history import MemoryBuffer
from common.messages import GazeTarget, SceneObservation
from common.scenario import load_suite
from services.reasoner.core import Reasoner
from services.reasoner.settings import Settings as ReasonerSettings
from services.reasoner.vlm_double import ChatServer
from simulation.observations import NoiseConfig, simulate

TARGET_MS = 5.0


def _summary(samples_s: list[float]) -> dict[str, float]:
    ms = sorted(1000 * s for s in samples_s)
    p99 = ms[min(len(ms) - 1, int(round(0.99 * (len(ms) - 1))))]
    return {
        "n": len(ms),
        "median_ms": round(statistics.median(ms), 4),
        "p99_ms": round(p99, 4),
        "mean_ms": round(statistics.fmean(ms), 4),
    }


def _scenes(suite: Path, per_regularity: int, seed: int) -> list[list[SceneObservation]]:
    runs = []
    scenarios = load_suite(suite)
    for reg in ("H1", "H2", "H3", "H4"):
        for sc in [s for s in scenarios if s.regularity == reg][:per_regularity]:
            runs.append([c.scene for c in simulate(sc, NoiseConfig(), seed, render=True)])
    return runs


def _baseline(runs: list[list[SceneObservation]]) -> list[float]:
    out = []
    for run in runs:
        for scene in run:
            wire = encode(scene)
            t = time.perf_counter()
            got = decode(wire, SceneObservation)
            encode(GazeTarget(cycle=got.cycle, source="rules"))
            out.append(time.perf_counter() - t)
    return out


def _rules(runs: list[list[SceneObservation]]) -> list[float]:
    out = []
    for run in runs:
        reasoner, memory = Reasoner(ReasonerSettings(backend="rules")), MemoryBuffer(10)
        for scene in run:
            history = memory.history(before=scene.cycle)
            t = time.perf_counter()
            target = reasoner.reason(scene, history)
            out.append(time.perf_counter() - t)
            memory.add_scene(scene), memory.add_target(target)
    return out


def _vlm(runs: list[list[SceneObservation]]) -> tuple[list[float], list[float], int]:
    overhead, http, fallbacks = [], [], 0
    with ChatServer() as server:
        settings = ReasonerSettings(
            backend="vlm", base_url=server.base_url, model="double", budget_s=1.0, response_format="json_schema"
        )
        for run in runs:
            reasoner, memory = Reasoner(settings), MemoryBuffer(10)
            calls: list[float] = []
            choose = reasoner.client.choose

            def timed(*a, _choose=choose, _calls=calls):
                answer = _choose(*a)
                _calls.append(answer.latency_s)
                return answer

            reasoner.client.choose = timed
            for scene in run:
                history = memory.history(before=scene.cycle)
                n = len(calls)
                t = time.perf_counter()
                target = reasoner.reason(scene, history)
                total = time.perf_counter() - t
                if len(calls) > n:
                    overhead.append(total - calls[-1])
                    http.append(calls[-1])
                memory.add_scene(scene), memory.add_target(target)
            fallbacks += reasoner.stats["fallback"]
            reasoner.close()
    return overhead, http, fallbacks


def _memory(runs: list[list[SceneObservation]]) -> list[float]:
    out = []
    for run in runs:
        memory = MemoryBuffer(10)
        for scene in run:
            t = time.perf_counter()
            memory.add_scene(scene)
            memory.history(before=scene.cycle + 1, images=True)
            out.append(time.perf_counter() - t)
    return out


def run_bench(suite: Path, out: Path, per_regularity: int = 6, seed: int = 0) -> dict:
    runs = _scenes(suite, per_regularity, seed)
    base = _summary(_baseline(runs))
    rules = _summary(_rules(runs))
    overhead_s, http_s, fallbacks = _vlm(runs)
    vlm, http = _summary(overhead_s), _summary(http_s)
    memory = _summary(_memory(runs))
    result = {
        "what": "per-cycle reasoner cost beyond the VLM call",
        "machine": {"python": platform.python_version(), "platform": platform.platform()},
        "cycles": sum(len(r) for r in runs),
        "baseline": base,
        "rules": rules,
        "vlm_overhead": vlm,
        "vlm_http_local": http,
        "memory": memory,
        "vlm_fallbacks": fallbacks,
        "ratios_to_baseline": {
            k: round(v["median_ms"] / base["median_ms"], 2)
            for k, v in (("rules", rules), ("vlm_overhead", vlm), ("memory", memory))
        },
        "target_ms": TARGET_MS,
        "target_met": vlm["p99_ms"] <= TARGET_MS and rules["p99_ms"] <= TARGET_MS,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    return result


def format_bench(result: dict) -> str:
    rows = [
        ("baseline (decode scene + encode target)", "baseline"),
        ("rules cycle", "rules"),
        ("VLM cycle minus HTTP exchange", "vlm_overhead"),
        ("(local HTTP exchange)", "vlm_http_local"),
        ("memory add + history", "memory"),
    ]
    lines = [f"{'per cycle':<42} {'median ms':>10} {'p99 ms':>9} {'x baseline':>11}"]
    base = result["baseline"]["median_ms"]
    for name, key in rows:
        r = result[key]
        lines.append(f"{name:<42} {r['median_ms']:>10.3f} {r['p99_ms']:>9.3f} {r['median_ms'] / base:>11.1f}")
    lines.append(
        f"cycles {result['cycles']}, VLM fallbacks {result['vlm_fallbacks']}, target <= {TARGET_MS} ms: "
        f"{'met' if result['target_met'] else 'MISSED'}"
    )
    return "\n".join(lines)
