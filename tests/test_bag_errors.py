"""A truncated, empty or foreign file given to replay, analyze, plot or recover gets one
line on stderr naming the file and the problem, exit status 2, and no traceback."""

from __future__ import annotations

import pytest
from test_bag_support import write_synthetic_bag

from fdi_evaluation.cli import analyze_main, plot_main
from sil_bag.cli import recover_main
from sil_bag.nodes import replay

TOOLS = {
    'replay': lambda path: replay.main(['replay', str(path)]),
    'analyze': lambda path: analyze_main([str(path)]),
    'plot': lambda path: plot_main([str(path), '-o', str(path) + '_figures']),
    'recover': lambda path: recover_main([str(path), '-o', str(path) + '_recovered']),
}


def _bad_files(tmp_path):
    good = tmp_path / 'good'
    write_synthetic_bag(good, range(0, 50))
    mcap_bytes = (good / 'good.mcap').read_bytes()
    (tmp_path / 'empty.mcap').write_bytes(b'')
    (tmp_path / 'foreign.mcap').write_text('this is not a bag\n')
    (tmp_path / 'header_only.mcap').write_bytes(mcap_bytes[:30])
    (tmp_path / 'no_mcap').mkdir()
    (tmp_path / 'bad_metadata').mkdir()
    (tmp_path / 'bad_metadata' / 'metadata.yaml').write_text('just: [a, list\n')
    (tmp_path / 'sqlite_bag').mkdir()
    (tmp_path / 'sqlite_bag' / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n'
        '  relative_file_paths: [x.db3]\n')
    return {
        'empty.mcap': 'empty file',
        'foreign.mcap': 'not an MCAP file',
        'header_only.mcap': 'truncated before its first message',
        'no_mcap': 'not a bag',
        'bad_metadata': 'unreadable',
        'sqlite_bag': "storage 'sqlite3' is not mcap",
        'missing': 'no such file or directory',
    }


@pytest.mark.parametrize('tool', sorted(TOOLS))
def test_bad_file_gives_one_line_error(tool, tmp_path, capsys):
    for name, problem in _bad_files(tmp_path).items():
        status = TOOLS[tool](tmp_path / name)
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert status == 2, (tool, name, captured)
        assert len(lines) == 1 and 'Traceback' not in captured.err, (tool, name, lines)
        assert name in lines[0] and problem in lines[0], (tool, name, lines)


def test_analysis_of_a_bag_without_the_monitor_inputs_is_a_one_line_error(tmp_path, capsys):
    from sil_bag.writer import BagWriter
    from sil_common import cdr
    with BagWriter(tmp_path / 'clock_only', {'/clock': 'rosgraph_msgs/msg/Clock'}) as writer:
        writer.write('/clock', 0, cdr.encode_clock(0))
    assert analyze_main([str(tmp_path / 'clock_only')]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and 'clock_only' in error[0] and '/building/measurement' in error[0]
