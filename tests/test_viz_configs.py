"""The RViz config and the Foxglove layout show what a session publishes, under its names.

Neither viewer runs here: the files are read as data and every topic, frame, QoS and field
they name is checked against the session's topic table (``SESSION_TOPICS``), the simulator's
frame parameters, the message definitions and the point-cloud layout.
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, Iterator

import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'ros2_ws/src/casescan_bringup/config'
MSG = ROOT / 'ros2_ws/src/casescan_msgs/msg'
NS = '/casescan'


def session_topics() -> dict[str, Any]:
    from casescan_bringup.core.bag import SESSION_TOPICS
    return {t.name if t.name.startswith('/') else f'{NS}/{t.name}': t for t in SESSION_TOPICS}


def walk(node: Any) -> Iterator[dict]:
    if isinstance(node, dict):
        yield node
        for v in node.values():
            yield from walk(v)
    elif isinstance(node, list):
        for v in node:
            yield from walk(v)


def cloud_fields() -> set[str]:
    from casescan_scanner_sim.core.pointcloud import LAYOUT
    return set(LAYOUT.names)


def msg_fields(msgtype: str) -> set[str]:
    """Field names of a message type (casescan_msgs from its .msg file; std_msgs/Bool)."""
    if msgtype == 'std_msgs/msg/Bool':
        return {'data'}
    pkg, _, name = msgtype.split('/')
    assert pkg == 'casescan_msgs', msgtype
    fields = set()
    for line in (MSG / f'{name}.msg').read_text().splitlines():
        line = line.split('#')[0].strip()
        if line and '=' not in line:
            fields.add(line.split()[1])
    return fields


def test_rviz_config_shows_the_session() -> None:
    from casescan_scanner_sim.scanner_sim_node import _parameter_table

    doc = yaml.safe_load((CONFIG / 'casescan.rviz').read_text())
    manager = doc['Visualization Manager']
    world = {p.name: p.default for p in _parameter_table()}['frames.world']
    assert manager['Global Options']['Fixed Frame'] == world
    displays = {d['Class'].split('/')[-1]: d for d in manager['Displays']}
    assert {'RobotModel', 'TF', 'MarkerArray', 'PointCloud2', 'Grid'} <= set(displays)
    topics = session_topics()
    seen = set()
    for d in manager['Displays']:
        for key in ('Topic', 'Description Topic'):
            if key not in d:
                continue
            t = d[key]
            spec = topics.get(t['Value'])
            assert spec is not None, f"{d['Name']}: {t['Value']} is no session topic"
            latched = spec.durability == 'transient_local'
            assert (t['Durability Policy'] == 'Transient Local') == latched, d['Name']
            seen.add(t['Value'])
    assert {f'{NS}/robot_description', f'{NS}/points', f'{NS}/scan_path_markers'} <= seen
    assert displays['RobotModel']['Description Source'] == 'Topic'
    assert displays['PointCloud2']['Channel Name'] in cloud_fields()


def test_foxglove_layout_shows_the_session() -> None:
    doc = json.loads((CONFIG / 'foxglove_layout.json').read_text())
    panels = doc['configById']

    def leaves(node: Any) -> Iterator[str]:
        if isinstance(node, str):
            yield node
        else:
            yield from leaves(node['first'])
            yield from leaves(node['second'])

    assert set(leaves(doc['layout'])) == set(panels)
    topics = session_topics()
    three_d = panels['3D!casescan']
    assert three_d['followTf'] == 'world'
    for name in three_d['topics']:
        assert name in topics, name
    urdf = [layer for layer in three_d['layers'].values() if layer['layerId'] == 'foxglove.Urdf']
    assert urdf and urdf[0]['topic'] == f'{NS}/robot_description'
    assert three_d['topics'][f'{NS}/points']['colorField'] in cloud_fields()
    # message paths of the other panels: topic and field exist
    paths = [d['value'] for d in walk(panels) if 'value' in d] + [
        d['topicPath'] for d in walk(panels) if 'topicPath' in d]
    assert paths
    for path in paths:
        m = re.fullmatch(r'(/[\w/]+?)(?:\.(\w+))?', path)
        assert m, path
        topic, field = m.groups()
        assert topic in topics, path
        if field:
            assert field in msg_fields(topics[topic].msgtype), path
