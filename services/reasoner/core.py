"""The in-process reasoner: ``Reasoner(settings).reason(scene, history) -> GazeTarget``.

One cycle: the rule reasoner observes the scene (it always does, so it is ready as fallback and
keeps persistence state); with a VLM configured, the prompt is synthesised and the VLM asked
within the time budget (measured from the cycle's start); its answer is validated against the
candidates. Any fault falls back to the rules, counted by kind and logged (never the key).
The chosen candidate becomes the GazeTarget: box, 2-D point (face-box centre for people),
3-D point in the base frame from the candidate's anchor. Without depth for it, the last 3-D
point of the same track (at most ``max_depth_age`` cycles old) is used; otherwise the target is
published as ``hold`` without a 3-D point, so motion keeps the current gaze.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout

from common.errors import ConfigError
from common.messages import Candidate, GazeTarget, InteractionHistory, SceneObservation
from services.reasoner.prompt import build_prompt
from services.reasoner.rules import Decision, RuleReasoner
from services.reasoner.settings import Settings
from services.reasoner.vlm import VlmAnswer, VlmClient, VlmFault

log = logging.getLogger(__name__)


def target_point(c: Candidate) -> tuple[float, float]:
    """u_t^{g,2d}: the face-box centre for people, the candidate's gaze point otherwise (pixels)."""
    if c.category == "person" and c.face_box is not None:
        x0, y0, x1, y1 = c.face_box
        return ((x0 + x1) / 2, (y0 + y1) / 2)
    return c.point_2d


class Reasoner:
    """Gaze-target selection for one robot: VLM when configured, the rules otherwise and as fallback."""

    def __init__(self, settings: Settings | None = None, client: VlmClient | None = None):
        self.settings = (settings or Settings()).resolved()
        self.rules = RuleReasoner(self.settings.rules)
        self.stats: Counter[str] = Counter()
        self.client = client
        self._pool: ThreadPoolExecutor | None = None
        self._started = False
        if self.client is None and self.settings.uses_vlm:
            self.client = self._make_client()
        if self.client is not None:
            self._pool = ThreadPoolExecutor(self.settings.workers, thread_name_prefix="vlm")

    def _make_client(self) -> VlmClient:
        s = self.settings
        if not s.base_url or not s.model:
            raise ConfigError("reasoner: the VLM backend needs base_url and model (or a preset)")
        log.info(
            "VLM %s at %s (format %s, key %s)", s.model, s.base_url, s.response_format, "set" if s.api_key else "none"
        )
        return VlmClient(
            s.base_url, s.model, s.api_key, s.response_format or "auto", s.temperature, s.max_tokens, s.image_detail
        )

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        if self.client is not None:
            self.client.close()

    # ------------------------------------------------------------------ one cycle
    def wants_history(self) -> bool:
        """Whether the next ``reason`` uses a history: the first cycle's (the rules' warm start
        after a restart) and every cycle's with a VLM (its prompt). The rules keep their own
        state from cycle to cycle, so asking the memory each cycle would only add latency."""
        return not self._started or self.client is not None

    def reason(
        self, scene: SceneObservation, history: InteractionHistory | None = None, started: float | None = None
    ) -> GazeTarget:
        """The gaze target of one cycle; ``started`` is the cycle's time.monotonic() start."""
        t0 = time.monotonic() if started is None else started
        scene = self._within_reach(scene)
        if not self._started and history is not None:
            self.rules.warm_start(history)
        self._started = True
        self.rules.observe(scene)
        self.stats["cycles"] += 1
        if self.client is not None and scene.candidates:
            answer = self._ask_vlm(scene, history, t0)
            if answer is not None:
                return self._from_vlm(scene, answer, t0)
        decision = self.rules.decide()
        self.rules.commit(decision.canonical, decision.regularity)
        return self._from_rules(scene, decision, t0)

    def _within_reach(self, scene: SceneObservation) -> SceneObservation:
        """The scene without candidates placed beyond any gaze target (a bad depth or a forged scene)."""
        limit = self.settings.max_target_m
        far = [c.mark for c in scene.candidates if c.point_3d is not None and math.dist(c.point_3d, (0, 0, 0)) > limit]
        if not far:
            return scene
        self.stats["out_of_reach"] += len(far)
        log.warning("cycle %d: marks %s are over %g m away: not gaze targets", scene.cycle, far, limit)
        kept = [c for c in scene.candidates if c.mark not in far]
        return scene.model_copy(update={"candidates": kept})

    def _ask_vlm(self, scene: SceneObservation, history: InteractionHistory | None, t0: float) -> VlmAnswer | None:
        s = self.settings
        deadline = t0 + s.budget_s
        prompt = build_prompt(scene, history, s.template, s.cycle_s, s.previous_image)
        try:
            future: Future = self._pool.submit(self.client.choose, prompt, scene.candidates, deadline)
            try:
                answer = future.result(timeout=max(0.0, deadline - time.monotonic()))
            except FutureTimeout:
                raise VlmFault("slow", f"no valid answer within the {s.budget_s:.2f} s budget") from None
        except VlmFault as fault:
            self.stats["fallback"] += 1
            self.stats[f"fallback_{fault.kind}"] += 1
            log.warning("cycle %d: VLM fault, falling back to rules (%s)", scene.cycle, fault)
            return None
        self.stats["vlm"] += 1
        return answer

    # ------------------------------------------------------------------ targets
    def _from_vlm(self, scene: SceneObservation, answer: VlmAnswer, t0: float) -> GazeTarget:
        cand = scene.candidate(answer.mark)
        canonical = self.rules.canonical(cand.track_id)
        regularity = self.rules.regularity_of(canonical)
        self.rules.commit(canonical, regularity if regularity != "none" else "vlm")
        reason = f"[{cand.mark}] {answer.reason}".strip()
        return self._target(scene, cand, canonical, "vlm", regularity, reason, t0)

    def _from_rules(self, scene: SceneObservation, d: Decision, t0: float) -> GazeTarget:
        if d.canonical is None:
            self.stats["hold"] += 1
            return GazeTarget(cycle=scene.cycle, source="hold", reason=d.reason, latency_s=time.monotonic() - t0)
        cand = scene.candidate(d.mark) if d.mark is not None else None
        if cand is None:
            return self._hold_missing(scene, d, t0)
        return self._target(scene, cand, d.canonical, "rules", d.regularity, d.reason, t0)

    def _hold_missing(self, scene: SceneObservation, d: Decision, t0: float) -> GazeTarget:
        """The chosen track is not detected this cycle: hold it at its last known place."""
        info = self.rules.track_info(d.canonical)
        self.stats["hold"] += 1
        return GazeTarget(
            cycle=scene.cycle,
            track_id=d.track,
            category=info.category,
            label=info.label,
            regularity=d.regularity,
            box=info.box,
            point_2d=info.point_2d,
            point_3d=info.point_3d,
            source="hold",
            reason=d.reason,
            latency_s=time.monotonic() - t0,
        )

    def _target(
        self,
        scene: SceneObservation,
        cand: Candidate,
        canonical: str,
        source: str,
        regularity: str,
        reason: str,
        t0: float,
    ) -> GazeTarget:
        point_3d = cand.point_3d
        if point_3d is None:
            point_3d, note = self._stand_in_depth(scene.cycle, canonical)
            reason += note
            if point_3d is None:
                source = "hold"
        if source == "hold":
            self.stats["hold"] += 1
        elif source == "rules":
            self.stats["rules"] += 1
        return GazeTarget(
            cycle=scene.cycle,
            mark=cand.mark,
            track_id=cand.track_id,
            category=cand.category,
            label=cand.label,
            regularity=regularity if regularity in ("H1", "H2", "H3", "H4", "idle", "persist") else "none",
            box=cand.box,
            point_2d=target_point(cand),
            point_3d=point_3d,
            source=source,  # type: ignore[arg-type]
            reason=reason,
            latency_s=time.monotonic() - t0,
        )

    def _stand_in_depth(self, cycle: int, canonical: str) -> tuple[tuple[float, float, float] | None, str]:
        info = self.rules.track_info(canonical)
        if info is not None and info.point_3d is not None and info.point_3d_cycle is not None:
            age = cycle - info.point_3d_cycle
            if 0 < age <= self.settings.max_depth_age:
                return info.point_3d, f"; no depth this cycle: 3-D point from cycle {info.point_3d_cycle}"
        return None, "; no depth for it: holding the current gaze"
