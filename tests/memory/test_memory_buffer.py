from __future__ import annotations

from common.history import MemoryBuffer


def _helpers():
    import importlib.util
    import pathlib

    spec = importlib.util.spec_from_file_location("memory_helpers", pathlib.Path(__file__).with_name("helpers.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


H = _helpers()


def fill(buf: MemoryBuffer, cycles) -> None:
    for c in cycles:
        buf.add_scene(H.scene(c, text=f"words {c}"))
        buf.add_target(H.target(c))


def test_history_holds_the_last_k_cycles_oldest_first():
    buf = MemoryBuffer(k=10)
    fill(buf, range(25))
    hist = buf.history()
    assert [e.cycle for e in hist.entries] == list(range(15, 25))
    assert hist.last_cycle == 24 and hist.previous_scene.cycle == 24 and hist.previous_target.cycle == 24
    assert hist.entries[-1].transcript == "words 24" and hist.entries[-1].target_track == "t1"
    assert hist.entries[-1].target_regularity == "H3"


def test_before_excludes_the_current_cycle():
    buf = MemoryBuffer(k=3)
    fill(buf, range(6))
    hist = buf.history(before=5)
    assert hist.last_cycle == 4 and [e.cycle for e in hist.entries] == [2, 3, 4]
    assert buf.history(before=0).last_cycle is None and buf.history(before=0).entries == []


def test_images_only_on_request():
    buf = MemoryBuffer(k=2)
    fill(buf, range(3))
    assert buf.history().previous_scene.image is None
    assert buf.history(images=True).previous_scene.image == b"\xff\xd8jpeg"


def test_out_of_order_duplicates_and_late_cycles():
    buf = MemoryBuffer(k=3)
    for c in (5, 3, 4, 6):
        assert buf.add_scene(H.scene(c))
    assert not buf.add_scene(H.scene(4))  # identical duplicate
    assert buf.stats.duplicates == 1
    assert buf.add_scene(H.scene(4, stamp_ns=99_000_000))  # re-published: replaces
    assert not buf.add_scene(H.scene(1, stamp_ns=1))  # older than the window and older stamp: late
    assert buf.stats.late_dropped == 1
    assert [e.cycle for e in buf.history().entries] == [4, 5, 6]
    assert buf.add_target(H.target(5))  # a late target slots into its cycle
    assert next(e for e in buf.history().entries if e.cycle == 5).target_mark == 1


def test_restarted_cycle_count_starts_a_new_epoch():
    buf = MemoryBuffer(k=3)
    fill(buf, range(10, 20))
    assert buf.add_scene(H.scene(0, stamp_ns=10**12))  # far behind, but newer than everything held
    assert buf.stats.epochs == 1
    assert [e.cycle for e in buf.history().entries] == [0]


def test_k_zero_keeps_only_the_previous_cycle():
    buf = MemoryBuffer(k=0)
    fill(buf, range(4))
    hist = buf.history()
    assert hist.entries == [] and hist.previous_scene.cycle == 3
