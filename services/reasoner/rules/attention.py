"""H4 cues: joint attention and gaze following.

An entity that at least ``min_joint_lookers`` people look at is a joint-attention cue (one
sustained looker is a weak gaze-following cue). Looks persist: a person's last reported gaze
target stands for ``look_persist`` cycles (a look whose target is not detected keeps it), so
lookers reported in different cycles still make joint attention.
"""

from __future__ import annotations

from services.reasoner.rules.context import Part


class Attention(Part):
    """Reported looks, and the cues on what people look at."""

    def look(self, actor: str, target: str | None) -> None:
        """A reported look; one whose target is not detected keeps the looker's last target if that is missing too."""
        st = self.state
        if target is None:
            last = st.gaze.get(actor)
            if last is None or last[1] in st.present:
                return
            target = last[1]
        st.gaze[actor] = (st.cycle, target)
        st.looks.append((st.cycle, actor, target))

    def joint_attention(self) -> None:
        st, s = self.state, self.settings
        lookers = self._lookers()
        now = {target for c, _, target in st.looks if c == st.cycle}
        counts = {t: len(w) for t, w in lookers.items() if t in st.present and t in now}
        joint = [t for t, n in counts.items() if n >= s.min_joint_lookers]
        for target, who in lookers.items():  # insertion order: deterministic whatever the hash seed
            if target not in counts:
                continue
            if len(who) >= s.min_joint_lookers:
                strength = s.strengths["joint_attention"] + 0.03 * (len(who) - s.min_joint_lookers)
                names = ", ".join(sorted(self.ctx.name(w) for w in who))
                tied = sum(1 for t in joint if counts[t] == counts[target]) > 1
                self.ctx.add_cue(
                    "joint_attention", target, f"is looked at by {names} (joint attention)", strength, ambiguous=tied
                )
            else:
                self.ctx.add_cue("gaze_follow", target, f"is looked at by {self.ctx.name(next(iter(who)))}")

    def _lookers(self) -> dict[str, set[str]]:
        """Per target, who looked at it within the look window or still holds it as their last gaze target."""
        st = self.state
        lookers: dict[str, set[str]] = {}
        for _, looker, target in st.looks:
            lookers.setdefault(target, set()).add(looker)
        for looker, (_, target) in st.gaze.items():
            lookers.setdefault(target, set()).add(looker)
        return lookers
