"""The small rendered scenario the whole-system tests run: alice speaks, bob enters at cycle 2 and
is the one to look at (H2)."""

from __future__ import annotations

import textwrap


def newcomer_scene(name: str, speak_cycle: int = 1) -> str:
    """The scenario's YAML under ``name``, alice speaking in ``speak_cycle``."""
    return textwrap.dedent(
        f"""
        name: {name}
        regularity: H2
        cycles: 4
        people:
          - {{id: alice, head: [1.25, 0.30, 0.12]}}
          - {{id: bob, head: [1.35, -0.36, 0.14], present_from: 2}}
        objects:
          - {{id: cup, label: red cup, position: [0.65, -0.12, -0.25]}}
        events:
          - {{cycle: {speak_cycle}, actor: alice, action: speak, text: "hello robot"}}
        expect: {{t0: 2, target: bob}}
        """
    )
