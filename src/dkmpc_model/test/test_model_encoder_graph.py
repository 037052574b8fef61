"""The encoder service over DDS: encode/decode batches, the latched model info, bad requests."""
import json
import math

import numpy as np
import pytest

import dkmpc_testing
from dkmpc_common import topics
from dkmpc_model.models.koopman_model import KoopmanModel
from dkmpc_testing import call_service

pytestmark = pytest.mark.graph


def small_model(tmp_path):
    rng = np.random.default_rng(5)

    def mlp(sizes):
        return [(rng.normal(size=(o, i)) / np.sqrt(i), rng.normal(size=o) * 0.1)
                for i, o in zip(sizes[:-1], sizes[1:])]

    m = KoopmanModel.deep(mlp([3, 16, 12]), mlp([12, 16, 3]), np.eye(12), rng.normal(size=(12, 9)),
                          (np.array([-0.1, -0.1, 0.3]), np.array([0.1, 0.1, 0.45])),
                          (np.zeros(9), np.full(9, 40.0)))
    return m, m.save(tmp_path / 'enc_model.npz')


def latched_info(node, topic, timeout=20.0):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    got = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = node.create_subscription(String, topic, lambda m: got.append(json.loads(m.data)), qos)
    assert dkmpc_testing.spin_until(node, lambda: got, timeout), f'no latched message on {topic}'
    node.destroy_subscription(sub)
    return got[-1]


def test_encoder_service_round_trip_and_bad_requests(tmp_path, launch, ros_node):
    from geometry_msgs.msg import Point

    from dkmpc_msgs.srv import Decode, Encode
    model, path = small_model(tmp_path)
    proc = launch('dkmpc_model', 'encoder', '--ros-args', '-p', f'model:={path}', '-p', 'max_batch:=3')
    enc = ros_node.create_client(Encode, topics.resolved(topics.ENCODE))
    dec = ros_node.create_client(Decode, topics.resolved(topics.DECODE))

    X = np.array([[0.01, -0.02, 0.40], [0.05, 0.03, 0.35], [-0.08, 0.0, 0.44]])
    req = Encode.Request(points=[Point(x=a, y=b, z=c) for a, b, c in X])
    res = call_service(ros_node, enc, req)
    assert res.success, res.message + '\n' + proc.output()
    assert res.model_id == model.model_id and res.latent_dim == 12
    Z = np.array(res.latent).reshape(3, 12)
    assert np.allclose(Z, model.encode(X))

    res = call_service(ros_node, dec, Decode.Request(latent=Z.ravel().tolist(), latent_dim=12))
    assert res.success, res.message
    assert np.allclose([[p.x, p.y, p.z] for p in res.points], model.decode(Z))

    # The latched info arrives to a subscriber that joins late.
    info = latched_info(ros_node, topics.resolved(topics.MODEL_INFO))
    assert info['model_id'] == model.model_id and info['loaded']
    assert (info['n_x'], info['n_u'], info['n_z'], info['kind']) == (3, 9, 12, 'deep')
    assert info['tip_range_m'] == {'lo': [-0.1, -0.1, 0.3], 'hi': [0.1, 0.1, 0.45]}   # the training range

    # Bad requests: an error response each, and the node keeps serving.
    bad = call_service(ros_node, enc, Encode.Request(points=[Point(x=0.0, y=math.nan, z=0.4)]))
    assert not bad.success and 'not finite' in bad.message and not bad.latent
    bad = call_service(ros_node, dec, Decode.Request(latent=[0.0] * 12, latent_dim=6))
    assert not bad.success and 'latent_dim = 6' in bad.message and 'n_z = 12' in bad.message
    bad = call_service(ros_node, dec, Decode.Request(latent=[0.0] * 13, latent_dim=12))
    assert not bad.success and 'whole rows' in bad.message
    bad = call_service(ros_node, dec, Decode.Request(latent=[math.inf] + [0.0] * 11, latent_dim=12))
    assert not bad.success and 'not finite' in bad.message
    bad = call_service(ros_node, enc, Encode.Request(points=req.points + req.points[:1]))   # max_batch = 3
    assert not bad.success and bad.message == 'batch of 4 is above max_batch = 3' and not bad.latent
    bad = call_service(ros_node, dec, Decode.Request(latent=[0.0] * 48, latent_dim=12))
    assert not bad.success and bad.message == 'batch of 4 is above max_batch = 3' and not bad.points
    empty = call_service(ros_node, enc, Encode.Request(points=[]))
    assert empty.success and list(empty.latent) == []
    again = call_service(ros_node, enc, req)
    assert again.success and np.allclose(np.array(again.latent).reshape(3, 12), Z)
    assert proc.alive(), proc.output()


@pytest.mark.parametrize('model, words', [
    (None, 'encoder: model is required: model file (.npz) written by `train`'),
    ('nope.npz', 'does not load: model file'),
])
def test_the_encoder_does_not_start_without_a_model(tmp_path, launch, model, words):
    # the newcomer's mistake: no -p model:=..., or a mistyped path; it used to log ERROR and serve
    args = [] if model is None else ['-p', f'model:={tmp_path / model}']
    proc = launch('dkmpc_model', 'encoder', '--ros-args', *args, '-p', 'info_topic:=/enc_test/info')
    assert proc.wait(timeout=30) == 2, proc.output()
    out = dkmpc_testing.without_dds_log(proc.output())
    assert words in out and 'Traceback' not in out, out
    assert len([line for line in out.splitlines() if line.strip()]) == 1, out


def set_model(node, path, timeout=20.0):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = node.create_client(SetParameters, '/encoder/set_parameters')
    msg = Parameter('model', value=str(path)).to_parameter_msg()
    res = call_service(node, client, SetParameters.Request(parameters=[msg]), timeout)
    node.destroy_client(client)
    return res.results[0]


def test_a_model_that_does_not_load_at_run_time_keeps_the_old_one(tmp_path, launch, ros_node):
    from geometry_msgs.msg import Point

    from dkmpc_msgs.srv import Encode
    model, path = small_model(tmp_path)
    proc = launch('dkmpc_model', 'encoder', '--ros-args', '-p', f'model:={path}',
                  '-p', 'encode_service:=/enc_test/encode', '-p', 'info_topic:=/enc_test/info')
    enc = ros_node.create_client(Encode, '/enc_test/encode')
    req = Encode.Request(points=[Point(x=0.0, y=0.0, z=0.4)])
    assert call_service(ros_node, enc, req).model_id == model.model_id
    bad = set_model(ros_node, tmp_path / 'nope.npz')
    assert not bad.successful and 'missing' in bad.reason
    res = call_service(ros_node, enc, req)
    assert res.success and res.model_id == model.model_id            # still the old model
    assert latched_info(ros_node, '/enc_test/info')['model_id'] == model.model_id
    other = KoopmanModel.rbf(np.zeros((4, 3)), 0.5, np.eye(7), np.zeros((7, 9)),
                             np.hstack([np.eye(3), np.zeros((3, 4))]),
                             (np.full(3, -0.2), np.full(3, 0.5)), (np.zeros(9), np.full(9, 40.0)))
    good = set_model(ros_node, other.save(tmp_path / 'other.npz'))
    assert good.successful, good.reason
    assert call_service(ros_node, enc, req).model_id == other.model_id
    assert latched_info(ros_node, '/enc_test/info')['model_id'] == other.model_id   # published on the change
    assert proc.alive(), proc.output()


def test_encoder_with_a_history_model_takes_groups_of_points(tmp_path, launch, ros_node):
    from geometry_msgs.msg import Point

    from dkmpc_msgs.srv import Decode, Encode
    rng = np.random.default_rng(1)
    model = KoopmanModel.rbf(rng.uniform(-1, 1, (5, 6)), 0.5, np.eye(11), np.zeros((11, 9)),
                             np.hstack([np.eye(6), np.zeros((6, 5))]),
                             (np.full(6, -0.1), np.full(6, 0.45)), (np.zeros(9), np.full(9, 40.0)),
                             meta={'history': 1, 'n_tip': 3})
    path = model.save(tmp_path / 'hist.npz')
    launch('dkmpc_model', 'encoder', '--ros-args', '-p', f'model:={path}',
           '-p', 'encode_service:=/hist/encode', '-p', 'decode_service:=/hist/decode',
           '-p', 'info_topic:=/hist/info')
    enc = ros_node.create_client(Encode, '/hist/encode')
    dec = ros_node.create_client(Decode, '/hist/decode')
    P = np.array([[0.01, 0.0, 0.40], [0.0, 0.0, 0.41], [0.02, 0.01, 0.39], [0.02, 0.0, 0.39]])
    res = call_service(ros_node, enc, Encode.Request(points=[Point(x=a, y=b, z=c) for a, b, c in P]))
    assert res.success, res.message
    Z = np.array(res.latent).reshape(2, 11)
    assert np.allclose(Z, model.encode(P.reshape(2, 6)))
    bad = call_service(ros_node, enc, Encode.Request(points=[Point(x=0.0, y=0.0, z=0.4)] * 3))
    assert not bad.success and 'groups of 2 points' in bad.message
    back = call_service(ros_node, dec, Decode.Request(latent=Z.ravel().tolist(), latent_dim=11))
    assert back.success and np.allclose([[p.x, p.y, p.z] for p in back.points], P)
    info = latched_info(ros_node, '/hist/info')
    assert (info['history'], info['n_tip'], info['n_x']) == (1, 3, 6)
    assert info['tip_range_m'] == {'lo': [-0.1] * 3, 'hi': [0.45] * 3}       # the current tip's 3 of 6


def test_the_tip_range_of_a_planar_model_has_two_values():
    from dkmpc_model.encoder_node import tip_range
    model = KoopmanModel.rbf(np.zeros((4, 4)), 0.5, np.eye(8), np.zeros((8, 9)),
                             np.hstack([np.eye(4), np.zeros((4, 4))]),
                             (np.array([-0.1, 0.2, -0.3, 0.4]), np.array([0.1, 0.5, 0.3, 0.6])),
                             (np.zeros(9), np.full(9, 40.0)), meta={'history': 1, 'n_tip': 2})
    assert tip_range(model) == {'lo': [-0.1, 0.2], 'hi': [0.1, 0.5]}


def test_encoder_takes_full_states_and_refuses_a_wrong_size_by_name(tmp_path, launch, ros_node):
    """A model whose state has pressures and past inputs: Encode takes flat states, Decode returns them."""
    from geometry_msgs.msg import Point

    from dkmpc_msgs.srv import Decode, Encode
    rng = np.random.default_rng(8)
    n_x = 3 + 9 + 9

    def mlp(sizes):
        return [(rng.normal(size=(o, i)) / np.sqrt(i), rng.normal(size=o) * 0.1)
                for i, o in zip(sizes[:-1], sizes[1:])]

    lo = np.r_[[-0.1, -0.1, 0.3], np.zeros(18)]
    hi = np.r_[[0.1, 0.1, 0.45], np.full(18, 40.0)]
    model = KoopmanModel.deep(mlp([n_x, 16, 12]), mlp([12, 16, n_x]), np.eye(12), rng.normal(size=(12, 9)),
                              (lo, hi), (np.zeros(9), np.full(9, 40.0)),
                              meta={'n_pressure': 9, 'input_history': 1, 'history': 0, 'n_tip': 3})
    path = model.save(tmp_path / 'state_model.npz')
    launch('dkmpc_model', 'encoder', '--ros-args', '-p', f'model:={path}')
    enc = ros_node.create_client(Encode, topics.resolved(topics.ENCODE))
    dec = ros_node.create_client(Decode, topics.resolved(topics.DECODE))
    S = rng.uniform(lo, hi, size=(2, n_x))
    res = call_service(ros_node, enc, Encode.Request(states=S.ravel().tolist()))
    assert res.success, res.message
    Z = np.array(res.latent).reshape(2, 12)
    assert np.allclose(Z, model.encode(S))
    back = call_service(ros_node, dec, Decode.Request(latent=Z.ravel().tolist(), latent_dim=12))
    assert back.success and back.state_dim == n_x and len(back.points) == 2
    assert np.allclose(np.array(back.states).reshape(2, n_x), model.decode(Z))
    bad = call_service(ros_node, enc, Encode.Request(states=S.ravel().tolist()[:-1]))
    assert not bad.success and 'states has 41 values' in bad.message and 'n_x = 21' in bad.message
    pts = call_service(ros_node, enc, Encode.Request(points=[Point(x=0.0, y=0.0, z=0.4)]))
    assert not pts.success and 'send it in states' in pts.message
    info = latched_info(ros_node, topics.resolved(topics.MODEL_INFO))
    assert info['n_pressure'] == 9 and info['input_history'] == 1
