from __future__ import annotations

from collections import Counter

import yaml

from common.scenario import load_suite
from services.reasoner.evaluate import SUITE
from simulation.suite_gen import _FlowDumper, generate


def test_public_suite_has_at_least_20_valid_varied_scenarios_per_regularity():
    scenarios = load_suite(SUITE)
    per = Counter(s.regularity for s in scenarios)
    assert all(per[r] >= 20 for r in ("H1", "H2", "H3", "H4")), per
    for reg in ("H1", "H2", "H3", "H4"):
        group = [s for s in scenarios if s.regularity == reg]
        assert len({len(s.people) for s in group}) >= 3  # 1-4 people (H3/H4 need two or more)
        assert len({s.expect.t0 for s in group}) >= 3  # different timings
        assert any(len(s.objects) >= 3 for s in group)  # distractors
    texts = {e.text for s in scenarios for e in s.events if e.action == "speak"}
    assert len(texts) > 40  # different phrasings
    assert len({s.name for s in scenarios}) == len(scenarios)


def test_committed_suite_is_what_the_seeded_generator_writes():
    docs = generate(seed=6, per_regularity=24)
    for reg, items in docs.items():
        for doc in items:
            committed = yaml.safe_load((SUITE / reg / f"{doc['name']}.yaml").read_text())
            assert committed == yaml.safe_load(yaml.dump(doc, Dumper=_FlowDumper, sort_keys=False))
