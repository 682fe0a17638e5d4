"""Rewrite a bag whose recorder was killed (no MCAP summary, no metadata.yaml) as a
closed bag that every tool opens; cut a bag whose writing failed to its readable part;
no rclpy."""

from __future__ import annotations

from pathlib import Path

from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from sil_bag.reader import iter_time_ordered, read_bag, walk_records
from sil_bag.writer import BagWriter


def recover_bag(path: Path | str, output: Path | str | None = None, *,
                overwrite: bool = False) -> tuple[Path, int, list[str]]:
    """Copy every message that can be read from ``path`` into a new closed bag.

    Returns (output path, messages written, notes of the reader). The default output is
    ``<bag>_recovered`` beside the input; the input is never modified.
    """
    bag = read_bag(path)
    source = bag.path if bag.path.is_dir() else bag.path.with_suffix('')
    target = Path(output) if output is not None else source.with_name(source.name + '_recovered')
    if target.resolve() in (bag.path.resolve(), bag.mcap_path.resolve(),
                            bag.mcap_path.parent.resolve()):
        raise ValueError(f'{target}: is the bag being recovered; give another -o')
    count = 0
    with BagWriter(target, bag.types, overwrite=overwrite,
                   custom_data={'recovered_from': str(bag.mcap_path)}) as writer:
        for log_time_ns, topic, data in iter_time_ordered(bag):
            writer.write(topic, log_time_ns, data)
            count += 1
    return target, count, bag.notes


def cut_to_complete_records(mcap_path: Path | str) -> tuple[int, int]:
    """Truncate an MCAP file after its last complete record (a write that failed halfway
    leaves a partial one; cutting it also gives the space back on a full disk).

    Returns (messages the file still holds, last log time ns of them, 0 if none)."""
    messages, last_ns, cut = 0, 0, None
    with Path(mcap_path).open('r+b') as stream:
        for _, record, end in walk_records(stream):
            inner = [record]
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception:  # noqa: BLE001 - a bad chunk holds nothing readable
                    inner = []
            for item in inner:
                if isinstance(item, Message):
                    messages += 1
                    last_ns = max(last_ns, item.log_time)
            cut = end
        if cut is not None:
            stream.truncate(cut)
    return messages, last_ns
