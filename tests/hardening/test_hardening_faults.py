"""The fault suite: one ``rgs up --profile local`` stack (tests/hardening/stack.py) taken through
a stall of perception and of memory, clock skew, forged but schema-valid messages on every key
the stack subscribes to, floods, kill -9 of each service and of the router, and the e-stop; the
memory journal read back at the end.

After each fault: every service alive in ``rgs status``, no traceback in any log, no joint state
beyond the robot file's limits, and a GazeShift executed from a scene that came after the fault.
The measured recovery times go to ``faults.json`` in the run's folder (the same sequence as a
benchmark: ``python -m tests.hardening.stack --out FILE``)."""

from __future__ import annotations

import json
import time

import pytest

from tests.hardening import stack as faults

pytestmark = pytest.mark.slow
RECOVERY_BOUND_S = 10.0  # generous on loaded CI machines; the measured figures go to the JSON file
ESTOP_BOUND_S = 0.1


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out: dict = {}
    yield out
    path = tmp_path_factory.mktemp("faults") / "faults.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"recovery times in {path}: {json.dumps(out)}")


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    s = faults.Stack(tmp_path_factory.mktemp("stack"))
    try:
        s.start()
        yield s
    finally:
        s.kill()


@pytest.mark.parametrize("service", ["perception", "memory"])
def test_a_stalled_service_catches_up_and_the_loop_goes_on(stack, results, service):
    got = results[f"stall_{service}"] = faults.fault_stall(stack, service)
    first = got["first_scene_s"] if service == "perception" else got["caught_up_s"]
    assert first <= RECOVERY_BOUND_S and got["executed_shift_s"] <= RECOVERY_BOUND_S, got


def test_messages_stamped_a_day_off_are_refused_and_the_loop_goes_on(stack, results):
    got = results["clock_skew"] = faults.fault_clock_skew(stack)
    assert got["executed_shift_s"] <= RECOVERY_BOUND_S, got


def test_forged_extreme_messages_on_every_key_break_nothing(stack, results):
    results["forged"] = faults.fault_forged(stack)


def test_a_flood_of_targets_and_audio_breaks_nothing(stack, results):
    results["flood"] = faults.fault_flood(stack)


@pytest.mark.parametrize("service", [*faults.SERVICES, "router"])
def test_a_service_killed_is_restarted_and_the_loop_goes_on(stack, results, service):
    results[f"kill_{service}"] = faults.fault_kill(stack, service)


def test_the_estop_still_stops_the_head_after_everything(stack, results):
    got = results["estop"] = faults.fault_estop(stack)
    assert got["estop_to_state_s"] <= ESTOP_BOUND_S, got


def test_the_journal_reads_back_whole(stack, results):
    """Stop the stack: ``rgs up`` exits 0, and the memory journal holds the last scenes it took
    with no damaged range."""
    assert stack.watcher is not None
    stopping = time.monotonic()
    seen = [s.message for s in stack.watcher.since(stopping - 10.0, "scene")][:-1]  # the last may be in flight
    assert seen, "no scene in the last 10 s"
    assert stack.stop() == 0, stack.tail()
    assert not stack.tracebacks(), stack.tracebacks()
    journal = results["journal"] = faults.read_journal(stack)
    assert journal["skipped"] == 0, journal["stderr"]
    held = {(r.get("cycle"), r.get("stamp_ns")) for r in journal["plain"] if r.get("kind") == "SceneObservation"}
    lost = [m.cycle for m in seen if (m.cycle, m.stamp_ns) not in held]
    assert not lost, f"scenes missing from the journal: {lost}"
    del journal["plain"]
