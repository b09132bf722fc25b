"""Segments on disk: the documented record schema, mcap readability, torn tails, corruption."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from replay_helpers import transition_arrays

from seasnake.services.replay.records import (
    TRANSITIONS_SCHEMA,
    TransitionBlock,
    decode_record,
    encode_record,
)
from seasnake.services.replay.recovery import CorruptSegment, recover, scan_segment
from seasnake.services.replay.storage import SEGMENT_DIR, SegmentWriter


def block(seq: int, count: int = 16) -> TransitionBlock:
    return TransitionBlock(
        "actor-1", "env", "seasnake/SnakeWindows-v0", seq, transition_arrays(count, tag=float(seq))
    )


def write_segment(directory, seqs, commit_every=1, finish=True):
    writer = SegmentWriter(directory, segment_bytes=1 << 30)
    for number, seq in enumerate(seqs):
        writer.write([block(seq)])
        if (number + 1) % commit_every == 0:
            writer.commit(fsync=False)
    if finish:
        writer.close()
    return writer


def test_record_matches_its_json_schema_and_round_trips():
    original = block(3)
    data = encode_record(original)
    jsonschema.validate(json.loads(data), TRANSITIONS_SCHEMA)
    decoded = decode_record(data)
    assert decoded.key == ("actor-1", 3)
    for name, array in original.arrays.items():
        np.testing.assert_array_equal(decoded.arrays[name], array)
        assert decoded.arrays[name].dtype == array.dtype


def test_segment_is_a_complete_mcap_file_with_schema(tmp_path):
    write_segment(tmp_path, range(5))
    (path,) = tmp_path.glob("*.mcap")
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 5
        (schema,) = summary.schemas.values()
        (channel,) = summary.channels.values()
        assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
        messages = [message for _, _, message in reader.iter_messages()]
    for message in messages:  # self-describing: the file's own schema validates its messages
        jsonschema.validate(json.loads(message.data), json.loads(schema.data))
    assert [decode_record(m.data).seq for m in messages] == [0, 1, 2, 3, 4]
    scan = scan_segment(path.read_bytes())
    assert scan.complete and scan.lost_bytes == 0 and len(scan.blocks) == 5


def test_segments_rotate_by_size(tmp_path):
    writer = SegmentWriter(tmp_path, segment_bytes=20_000)
    for seq in range(12):
        writer.write([block(seq, count=64)])
        writer.commit(fsync=False)
    writer.close()
    paths = sorted(tmp_path.glob("*.mcap"))
    assert len(paths) >= 3 and writer.rotations >= 2
    seqs = [b.seq for path in paths for b in scan_segment(path.read_bytes()).blocks]
    assert seqs == list(range(12))


def test_every_truncation_point_recovers_the_complete_messages(tmp_path):
    write_segment(tmp_path, range(6), finish=False)
    (path,) = tmp_path.glob("*.mcap")
    data = path.read_bytes()
    full = scan_segment(data)
    assert not full.complete and len(full.blocks) == 6
    previous = 0
    for cut in range(0, len(data), 97):
        scan = scan_segment(data[:cut])
        seqs = [b.seq for b in scan.blocks]
        assert seqs == list(range(len(seqs)))
        assert len(seqs) >= previous
        previous = len(seqs)
        assert scan.lost_bytes <= cut


def test_recover_repairs_a_footerless_segment_and_quarantines_garbage(tmp_path):
    segments = tmp_path / SEGMENT_DIR
    write_segment(segments, range(4), finish=False)
    (torn,) = segments.glob("*.mcap")
    torn.write_bytes(torn.read_bytes() + b"\x05\x40\x00\x00")  # a partial record at the end
    write_segment(segments, range(10, 13))
    (segments / "transitions-000099.mcap").write_bytes(b"this is not an mcap file at all")
    report = recover(tmp_path)
    assert sorted(b.seq for b in report.blocks) == [0, 1, 2, 3, 10, 11, 12]
    assert [q["file"].endswith("transitions-000099.mcap") for q in report.quarantined] == [True]
    assert report.truncated[0]["lost_bytes"] == 4
    assert (tmp_path / "quarantine" / "transitions-000099.mcap").exists()
    assert "magic" in (tmp_path / "quarantine" / "transitions-000099.mcap.reason").read_text()
    assert scan_segment(torn.read_bytes()).complete  # rewritten as a complete file
    again = recover(tmp_path)
    assert not again.truncated and not again.quarantined and len(again.blocks) == 7


def test_a_flipped_byte_inside_a_chunk_is_corruption(tmp_path):
    write_segment(tmp_path, range(3))
    (path,) = tmp_path.glob("*.mcap")
    data = bytearray(path.read_bytes())
    middle = data.find(b'"seq":1')
    data[middle + 20] ^= 0x20
    with pytest.raises(CorruptSegment):
        scan_segment(bytes(data))
