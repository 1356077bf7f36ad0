"""Tests of bag writing with flushes, recovery of an unclosed bag, and the report from a bag."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

from casescan_bringup import report_cli  # noqa: E402
from casescan_bringup.core.bag import (SESSION_TOPICS, BagWriter, TopicSpec,  # noqa: E402
                                       ensure_readable, make_typestore, read_mcap_records)
from casescan_bringup.session_bag import load_session, report_from_bag  # noqa: E402
from casescan_bringup.errors import BagError, DiskFull  # noqa: E402
from helpers import SMALL, small_cone, write_session_bag  # noqa: E402

MSG_DIR = Path(__file__).resolve().parents[2] / 'casescan_msgs' / 'msg'


def exact_points():
    casing = small_cone()
    return np.vstack([casing.sample_surface(s, 0.0007).points for s in ('outer', 'inner')])


def read_counts(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(bag)]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)  # every message decodes
        return {c.topic: c.msgcount for c in reader.connections if c.msgcount}


def test_casescan_types_hash_like_rosidl():
    store = make_typestore([('casescan_msgs', MSG_DIR)])
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory('casescan_msgs')) / 'msg'
    for name in ('ScanPlan', 'IoState', 'ScanProgress'):
        ref = json.loads((share / f'{name}.json').read_text())['type_hashes'][0]['hash_string']
        assert store.hash_rihs01(f'casescan_msgs/msg/{name}') == ref


def test_closed_bag_has_rosbag2_metadata(tmp_path):
    counts = write_session_bag(tmp_path / 'bag', exact_points(), SMALL)
    meta = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['version'] == 8 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['bag.mcap']
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == {t.name for t in SESSION_TOPICS}
    # rosbag2 v8 stores the QoS list as a YAML string with rmw enum values (1 transient_local).
    qos = {n: yaml.safe_load(topics[n]['topic_metadata']['offered_qos_profiles'])[0]
           for n in ('scan_plan', 'points', '/clock')}
    assert qos['scan_plan']['durability'] == 1 and qos['points']['durability'] == 2
    assert qos['points']['reliability'] == 1 and qos['/clock']['reliability'] == 1
    assert topics['scan_plan']['topic_metadata']['type_description_hash'].startswith('RIHS01_')
    assert info['message_count'] == sum(counts.values())
    assert read_counts(tmp_path / 'bag') == {k: v for k, v in counts.items() if v}
    assert_distro_jazzy(tmp_path / 'bag')


def assert_distro_jazzy(bag: Path) -> None:
    """``ros_distro`` is the ROS distro in metadata.yaml and in the MCAP's metadata record."""
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['ros_distro'] == 'jazzy'
    raw = (bag / 'bag.mcap').read_bytes()
    assert b'ros_distro: jazzy' in raw and b'ros_distro: rosbags' not in raw


def test_unclosed_bag_is_recovered_up_to_the_last_flush(tmp_path):
    store = make_typestore([('casescan_msgs', MSG_DIR)])
    spec = TopicSpec('io/scanner/trigger', 'std_msgs/msg/Bool')
    writer = BagWriter(tmp_path / 'bag', [spec], store, flush_period=3600)
    writer.open()
    cls = store.types['std_msgs/msg/Bool']
    for i in range(40):
        writer.write(spec.name, 10 + i, store.serialize_cdr(cls(data=bool(i % 2)), spec.msgtype))
    writer.flush()
    for i in range(7):  # never flushed: lost when the process dies
        writer.write(spec.name, 100 + i, store.serialize_cdr(cls(data=True), spec.msgtype))
    mcap = tmp_path / 'bag' / 'bag.mcap'
    # A kill can also cut a record in the middle: append half a record.
    with open(mcap, 'ab') as f:
        f.write(b'\x06' + (500).to_bytes(8, 'little') + b'\x00' * 100)
    content = read_mcap_records(mcap)
    assert not content.complete and len(content.messages) == 40
    result = ensure_readable(tmp_path / 'bag')
    assert result is not None and result.truncated
    assert result.message_counts == {'io/scanner/trigger': 40}
    assert result.lost_bytes == 109
    assert read_counts(tmp_path / 'bag') == {'io/scanner/trigger': 40}
    assert (tmp_path / 'bag' / 'truncated' / 'bag.mcap.truncated').exists()
    assert ensure_readable(tmp_path / 'bag') is None  # complete now
    assert_distro_jazzy(tmp_path / 'bag')


class SmallDisk:
    """A disk of ``capacity`` bytes holding the bag directory: free = capacity - bytes in it.

    The oracle is the size of the files on disk (``stat``), not the writer's own counts.
    """

    def __init__(self, bag: Path, capacity: int) -> None:
        self.bag = bag
        self.capacity = capacity

    def used(self) -> int:
        return sum(f.stat().st_size for f in self.bag.rglob('*') if f.is_file()) \
            if self.bag.exists() else 0

    def free(self) -> int:
        return self.capacity - self.used()


@pytest.mark.parametrize('size,min_free', [(200, 0), (150_000, 0), (150_000, 2**20),
                                           (3 * 2**20, 2**20)],
                         ids=['200 B, min_free 0', '150 kB, min_free 0',
                              '150 kB, min_free 1 MiB', '3 MiB (> a chunk), min_free 1 MiB'])
def test_writer_stops_before_the_disk_is_full_and_the_bag_closes(tmp_path, size, min_free):
    """Messages are refused (DiskFull) while min_free_bytes + the close still fit; close fits."""
    store = make_typestore([('casescan_msgs', MSG_DIR)])
    specs = list(SESSION_TOPICS)
    bag = tmp_path / 'bag'
    writer = BagWriter(bag, specs, store, flush_period=0.05, min_free_bytes=min_free)
    disk = SmallDisk(bag, 0)
    writer.free_bytes = disk.free  # the writer reads free space from the small disk
    disk.capacity = 12 * 2**20 + min_free
    writer.open()
    rng = np.random.default_rng(0)
    written = 0
    with pytest.raises(DiskFull) as refused:
        for i in range(2 * disk.capacity // size + 100):
            topic = specs[i % len(specs)].name if size < 1000 else 'points'
            data = bytes(4) + rng.bytes(size)  # opaque payload: the writer does not decode
            writer.write(topic, 1000 + i, data)
            written += 1
    assert written > 0
    assert 'disk full' in str(refused.value) and 'min_free_bytes' in str(refused.value)
    assert disk.free() >= min_free + size  # refused before the disk was full
    writer.close()
    assert disk.free() >= min_free, (disk.free(), min_free)  # the close fitted in the reserve
    with_meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert with_meta['message_count'] == written
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        assert sum(1 for _ in reader.messages()) == written


def test_writer_refuses_to_open_on_a_full_disk(tmp_path):
    store = make_typestore()
    writer = BagWriter(tmp_path / 'bag', [TopicSpec('x', 'std_msgs/msg/Bool')], store,
                       min_free_bytes=2**20)
    writer.free_bytes = lambda: 2**20  # below min_free_bytes + what closing needs
    with pytest.raises(DiskFull, match='disk full'):
        writer.open()
    assert not (tmp_path / 'bag').exists()
    with pytest.raises(BagError, match='min_free_bytes'):
        BagWriter(tmp_path / 'b', [TopicSpec('x', 'std_msgs/msg/Bool')], store,
                  min_free_bytes=-1)


def test_writer_refuses_bad_configuration(tmp_path):
    store = make_typestore()
    with pytest.raises(BagError, match='not in the typestore'):
        BagWriter(tmp_path / 'b', [TopicSpec('x', 'nope_msgs/msg/X')], store)
    with pytest.raises(BagError, match='twice'):
        BagWriter(tmp_path / 'b', [TopicSpec('x', 'std_msgs/msg/Bool')] * 2, store)
    with pytest.raises(BagError, match='no .msg files'):
        make_typestore([('casescan_msgs', tmp_path)])
    with pytest.raises(BagError, match='not a bag directory'):
        ensure_readable(tmp_path / 'missing')


def test_report_from_a_bag_and_the_cli(tmp_path, capsys):
    pts = exact_points()
    write_session_bag(tmp_path / 'bag', pts, SMALL, extra_bad_cloud=True)
    data = load_session(tmp_path / 'bag')
    assert len(data.points) == len(pts) and data.clouds == 6 and data.malformed_clouds == 1
    assert data.plan is not None and data.plan.positions.shape == (24, 3)
    assert data.status[-1]['sim_time'] == pytest.approx(2.5)
    code = report_cli.main([str(tmp_path / 'bag'), '--out', str(tmp_path / 'rep')])
    assert code == 0
    out = capsys.readouterr().out
    assert 'reconstruction rate outer' in out
    summary = json.loads((tmp_path / 'rep' / 'summary.json').read_text())
    assert summary['coverage']['outer']['reconstruction_rate'] > 0.999
    assert summary['timing']['simulated_s'] == pytest.approx(2.5)
    assert summary['bag']['malformed_clouds'] == 1
    assert (tmp_path / 'rep' / 'points.ply').stat().st_size > 12 * len(pts)


def test_report_recovers_a_killed_session_bag(tmp_path):
    write_session_bag(tmp_path / 'bag', exact_points(), SMALL, close=False)
    report, files = report_from_bag(tmp_path / 'bag', tmp_path / 'rep', ply=False)
    assert report.summary['bag']['recovered'] is True
    assert report.summary['coverage']['inner']['reconstruction_rate'] > 0.999
    assert 'recovered' in files['markdown'].read_text()


def test_cli_fails_clearly_on_a_missing_bag(tmp_path, capsys):
    assert report_cli.main([str(tmp_path / 'nothing')]) == 1
    assert 'not a bag directory' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        report_cli.main([str(tmp_path), '--spacing', '-1'])
