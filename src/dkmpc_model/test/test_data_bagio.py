"""Bags written with rosbags: the metadata ros2 bag info reads, rosidl's type hashes, rclpy-compatible CDR."""
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_model.data import bag_io
from dkmpc_model.data import message_fields as mf
from dkmpc_model.data.bag_io import typestore

BAG = typestore().types   # rosbags message classes (dkmpc_common.conversions types=)


def rosidl_hash(pkg, name):
    """The RIHS01 hash rosidl generated for pkg/msg/name (its installed type description JSON)."""
    from ament_index_python.packages import get_package_share_directory
    path = Path(get_package_share_directory(pkg)) / 'msg' / f'{name}.json'
    hashes = json.loads(path.read_text())['type_hashes']
    return next(h['hash_string'] for h in hashes if h['type_name'] == f'{pkg}/msg/{name}')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_metadata_and_type_hashes_match_rosidl(tmp_path, storage):
    bag = tmp_path / 'bag'
    with bag_io.BagWriter(bag, storage, qos={topics.resolved(topics.TIP): [bag_io.qos_profile(reliable=False)]}) as w:
        w.write(topics.resolved(topics.TIP), mf.TIP_TYPE, cv.point_stamped([0.0, 0.1, 0.4], 10**18, 'chordata_base', types=BAG), 10**18 + 5)
        w.write(topics.resolved(topics.PRESSURE_CMD), mf.COMMAND_TYPE, cv.pressure_command(np.arange(9.0), 10**18 + 7, types=BAG),
                10**18 + 7)
        w.write(topics.resolved(topics.PRESSURE_STATE), mf.STATE_TYPE,
                cv.pressure_state(np.ones(9), np.zeros(9), 10**18 + 9, True, 'vented', types=BAG), 10**18 + 9)
        w.set_custom_data('dkmpc.test', 'ok 1')
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == storage
    assert meta['ros_distro'] == 'jazzy'            # what ros2 bag record writes, not 'rosbags'
    assert meta['message_count'] == 3 and meta['custom_data'] == {'dkmpc.test': 'ok 1'}
    assert (bag / meta['relative_file_paths'][0]).exists()
    written = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert set(written) == {topics.resolved(topics.TIP), topics.resolved(topics.PRESSURE_CMD), topics.resolved(topics.PRESSURE_STATE)}
    for topic, (pkg, name) in {topics.resolved(topics.TIP): ('geometry_msgs', 'PointStamped'),
                               topics.resolved(topics.PRESSURE_CMD): ('dkmpc_msgs', 'PressureCommand'),
                               topics.resolved(topics.PRESSURE_STATE): ('dkmpc_msgs', 'PressureState')}.items():
        md = written[topic]['topic_metadata']
        assert md['type'] == f'{pkg}/msg/{name}' and md['serialization_format'] == 'cdr'
        assert md['type_description_hash'] == rosidl_hash(pkg, name)
        assert written[topic]['message_count'] == 1
    qos = written[topics.resolved(topics.TIP)]['topic_metadata']['offered_qos_profiles']
    assert qos[0]['reliability'] == 'best_effort'


def test_rclpy_reads_what_rosbags_writes_and_back():
    from rclpy.serialization import deserialize_message, serialize_message

    from dkmpc_msgs.msg import PressureState
    data = bag_io.serialize(cv.pressure_state([1.5] * 9, [2.0] * 9, 1_500_000_123, True, 'vented', types=BAG),
                            mf.STATE_TYPE)
    msg = deserialize_message(data, PressureState)
    assert list(msg.pressures_kpa) == [1.5] * 9 and msg.vented and msg.status == 'vented'
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_123)
    back = bag_io.deserialize(serialize_message(msg), mf.STATE_TYPE)
    assert cv.stamp_ns(back) == 1_500_000_123 and back.setpoints_kpa.tolist() == [2.0] * 9


def test_writer_errors_are_clear(tmp_path):
    (tmp_path / 'exists').mkdir()
    with pytest.raises(bag_io.BagIOError, match='exists already'):
        bag_io.BagWriter(tmp_path / 'exists')
    with pytest.raises(bag_io.BagIOError, match="unknown storage 'zip'"):
        bag_io.BagWriter(tmp_path / 'new', 'zip')
    with bag_io.BagWriter(tmp_path / 'b') as w:
        with pytest.raises(bag_io.BagIOError, match="'nope_msgs/msg/X' of topic '/x' is unknown"):
            w.write_raw('/x', 'nope_msgs/msg/X', b'', 0)
        w.write('/tip', 'geometry_msgs/PointStamped', cv.point_stamped([0, 0, 0], 0, 'chordata_base', types=BAG), 0)
        with pytest.raises(bag_io.BagIOError, match="'/tip' is geometry_msgs/msg/PointStamped in this bag"):
            w.write('/tip', mf.COMMAND_TYPE, cv.pressure_command([0.0], 0, types=BAG), 0)


def test_float_fields_of_messages():
    assert mf.float_field_paths(cv.point_stamped([1, 2, 3], 0, 'chordata_base', types=BAG)) == [('point.x', None), ('point.y', None),
                                                                    ('point.z', None)]
    st = cv.pressure_state(np.ones(9), np.zeros(9), 0, False, 'ok', types=BAG)
    assert mf.float_field_paths(st) == [('pressures_kpa', 9), ('setpoints_kpa', 9)]
    v = mf.extract(st, [('setpoints_kpa', 9), ('pressures_kpa', 9)])
    assert v.tolist() == [0.0] * 9 + [1.0] * 9
    assert mf.feature_names([('a', None), ('b', 2)]) == ['a', 'b[0]', 'b[1]']
