"""Rewrite a bag whose recorder was killed (no MCAP summary, no metadata.yaml) as a
closed bag that every tool opens (a bag whose writing failed is cut to its readable part
by ``sil_bag.writer.cut_to_complete_records``); no rclpy."""

from __future__ import annotations

from pathlib import Path

from sil_bag.reader import iter_time_ordered, read_bag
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
            count += writer.write(topic, log_time_ns, data)    # False only after a write error
    return target, count, bag.notes
