from __future__ import annotations

import importlib.util
import pathlib

from services.memory.journal import read_frames
from services.memory.settings import Settings
from services.memory.store import MemoryStore

_spec = importlib.util.spec_from_file_location("memory_helpers", pathlib.Path(__file__).with_name("helpers.py"))
H = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(H)


def store(path, **kw) -> MemoryStore:
    return MemoryStore(Settings(log_path=str(path), **kw))


def test_restart_resumes_the_history(tmp_path):
    log = tmp_path / "mem" / "history.log"
    first = store(log, k=4)
    for c in range(7):
        first.add(H.scene(c, text=f"hi {c}"))
        first.add(H.target(c))
    before = first.history(images=True)
    first.close()
    second = store(log, k=4)
    after = second.history(images=True)
    assert second.resumed > 0
    assert after.model_dump(exclude={"stamp_ns"}) == before.model_dump(exclude={"stamp_ns"})
    assert after.previous_scene.image == b"\xff\xd8jpeg"
    second.close()


def test_a_torn_tail_is_skipped_and_the_rest_kept(tmp_path):
    log = tmp_path / "history.log"
    s = store(log, k=5)
    for c in range(3):
        s.add(H.scene(c))
    s.close()
    with open(log, "ab") as f:
        f.write(b"\xf5RG\x1e\x00\x00\x01\x00garbage")  # a record header promising more than is there
    messages, skipped = read_frames(log)
    assert skipped == 1 and [m.cycle for m in messages] == [0, 1, 2]
    resumed = store(log, k=5)
    assert resumed.history().last_cycle == 2
    assert (tmp_path / "history.log.damaged").exists()  # the damaged file is kept, the log rewritten
    resumed.add(H.scene(3))
    resumed.close()
    assert read_frames(log) == (read_frames(log)[0], 0) and [m.cycle for m in read_frames(log)[0]] == [0, 1, 2, 3]


def test_a_corrupt_record_is_skipped_and_the_later_ones_kept(tmp_path):
    log = tmp_path / "history.log"
    s = store(log, k=5)
    for c in range(3):
        s.add(H.scene(c))
    s.close()
    data = bytearray(log.read_bytes())
    data[-3] ^= 0xFF  # flip bits in the last frame: CRC mismatch
    log.write_bytes(bytes(data))
    assert [m.cycle for m in read_frames(log)[0]] == [0, 1]


def test_compaction_keeps_the_log_to_the_window(tmp_path):
    log = tmp_path / "history.log"
    s = store(log, k=3, compact_every=5)
    for c in range(40):
        s.add(H.scene(c))
    s.close()
    cycles = [m.cycle for m in read_frames(log)[0]]
    assert len(cycles) < 10 and cycles[-1] == 39
    assert store(log, k=3).history().last_cycle == 39


def test_images_can_be_left_out_of_the_log(tmp_path):
    log = tmp_path / "history.log"
    s = store(log, k=3, log_images=False)
    s.add(H.scene(0))
    assert s.history(images=True).previous_scene.image == b"\xff\xd8jpeg"  # kept in memory
    s.close()
    assert read_frames(log)[0][0].image is None


def test_no_log_path_keeps_nothing_on_disk(tmp_path):
    s = MemoryStore(Settings(log_path=None))
    s.add(H.scene(0))
    assert s.journal is None and s.history().last_cycle == 0


def test_a_log_of_the_earlier_format_is_read_and_rewritten(tmp_path):
    import struct
    import zlib

    from common.codec import encode

    log = tmp_path / "history.log"
    with open(log, "wb") as f:  # the earlier format: length | crc32(payload) | payload, no header
        for c in range(3):
            payload = encode(H.scene(c))
            f.write(struct.pack(">II", len(payload), zlib.crc32(payload)) + payload)
    resumed = store(log, k=5)
    assert resumed.history().last_cycle == 2
    resumed.close()
    assert log.read_bytes().startswith(b"RGSJRNL1") and [m.cycle for m in read_frames(log)[0]] == [0, 1, 2]
