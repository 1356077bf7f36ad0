"""Full disk: a session whose output disk fills up stops, says so, and leaves a readable bag.

The session folder is on a 40 MiB tmpfs mounted by the test (root needed, else skipped),
filled up to leave ``min_free_bytes`` (4 MiB here) plus a few MiB: the scan fills the rest
within seconds. The recorder must close the bag before the disk is full (what stays free is
read from the file system, not from the recorder), the runner must stop the scan and exit 1
with "the disk is full", the summary must not say success, and the bag must read back with
rosbags (``metadata.yaml`` written, every cloud decodes, no recovery needed).
"""
from __future__ import annotations

import json
from pathlib import Path

import support.reliability as rh
import support.sessions as ss
from casescan_common.testing import fill_to, free_bytes, small_tmpfs
from support.reliability import no_stray_processes  # noqa: F401

TABLE = rh.CaseTable('full disk')
_print_table = rh.table_fixture(TABLE)

MIN_FREE = 4 * 2**20
#: Free space above ``MIN_FREE`` when the session starts (the scan writes ~0.5 MB/s).
HEADROOM = 5 * 2**20


def test_full_disk_stops_the_session_with_a_readable_bag(tmp_path: Path) -> None:
    """The recorder closes the bag in time; the runner exits 1 saying the disk is full."""
    from rosbags.highlevel import AnyReader

    config = ss.session_config(tmp_path, recorder={'min_free_bytes': MIN_FREE})
    with small_tmpfs(tmp_path / 'disk', 40) as disk:
        fill_to(disk, MIN_FREE + HEADROOM)
        run = ss.SessionRun(config, disk / 'session', args=(*ss.QUICK, '--no-report'))
        code = run.finish(240.0)
        out = run.output()
        free_after = free_bytes(disk)
        bag = disk / 'session' / 'bag'
        closed = (bag / 'metadata.yaml').exists()
        summary = json.loads((bag / 'recorder_summary.json').read_text())
        session = json.loads((disk / 'session' / 'session.json').read_text())
        stamps = []
        if closed:
            with AnyReader([bag]) as reader:
                for conn, _, raw in reader.messages():
                    msg = reader.deserialize(raw, conn.msgtype)  # every message decodes
                    if conn.msgtype == 'sensor_msgs/msg/PointCloud2':
                        assert len(msg.data) == msg.width * msg.height * msg.point_step
                        stamps.append((msg.header.stamp.sec, msg.header.stamp.nanosec))
        rec_log = (disk / 'session' / 'logs' / 'recorder.log').read_text()
    topic = '/casescan/points'
    TABLE.add('session on a 40 MiB tmpfs, 9 MiB free at the start, min_free_bytes 4 MiB',
              f'exit {code}; bag closed={closed}, {len(stamps)} clouds readable; '
              f'{free_after / 2**20:.1f} MiB left free',
              f"{summary['unwritten'].get(topic, 0)} clouds received after the stop not "
              'written (disk full: expected)')
    assert code == 1, out[-4000:]
    assert 'the disk is full' in out, out[-4000:]
    assert 'result: success' not in out and 'result: FAILED: the disk is full' in out, \
        out[-3000:]
    assert 'No space left' not in out + rec_log, rec_log[-3000:]
    assert free_after >= MIN_FREE - 2**18, free_after  # closed before the disk was full
    assert closed, rec_log[-3000:]
    assert len(stamps) == summary['written'][topic] > 0
    assert stamps == sorted(stamps)
    assert session['disk_full']['min_free_bytes'] == MIN_FREE
