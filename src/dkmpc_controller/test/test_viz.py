"""The live view: the scene and plot rows (pure), the layout file, and `viz` over DDS and WebSocket."""
import asyncio
import json
import re
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import dkmpc_testing
from dkmpc_common import topics
from dkmpc_controller import viz_scene as vs
from dkmpc_controller.viz_layout import layout_json

LAYOUT = Path(__file__).resolve().parents[1] / 'config' / 'foxglove_layout.json'
SERVED = {'/viz/tip', '/viz/reference', '/viz/backbone', '/viz/tf', '/viz/tracking', topics.resolved(topics.PRESSURE_CMD),
          topics.resolved(topics.PRESSURE_STATE), topics.resolved(topics.STATUS)}


def test_reference_is_sampled_as_the_controller_does_and_rows_are_in_mm():
    t, xyz = np.array([10.0, 20.0]), np.array([[0.0, 0.0, 0.45], [0.02, 0.0, 0.45]])
    np.testing.assert_allclose(vs.reference_at(15.0, t, xyz), [0.01, 0.0, 0.45])
    np.testing.assert_allclose(vs.reference_at(0.0, t, xyz), xyz[0])          # held before the first pose
    np.testing.assert_allclose(vs.reference_at(99.0, t, xyz), xyz[1])
    assert vs.reference_at(1.0, [], np.zeros((0, 3))) is None
    row = vs.tracking_row([0.003, 0.004, 0.45], [0.0, 0.0, 0.45])
    assert row['error_mm'] == pytest.approx(5.0) and row['tip_mm']['z'] == pytest.approx(450.0)
    assert 'reference_mm' not in vs.tracking_row([0, 0, 0.45], None)


def test_scene_entities_carry_the_frame_and_the_points():
    upd = vs.backbone_scene([np.zeros((5, 3))], [np.array([0.0, 0.0, 0.45])], 1_500_000_000, 'chordata_base')
    data = upd.encode()
    assert b'chordata_base' in data and b'backbone' in data
    assert len(vs.tip_scene([[0, 0, 0.45], [0.001, 0, 0.45]], 0, 'f').encode()) > \
        len(vs.tip_scene([[0, 0, 0.45]], 0, 'f').encode())                                    # the trail


def test_the_layout_file_is_the_generated_one_and_plots_only_what_viz_serves():
    assert LAYOUT.read_text() == layout_json(), \
        'stale layout: python -m dkmpc_controller.viz_layout > src/dkmpc_controller/config/foxglove_layout.json'
    text = LAYOUT.read_text()
    used = set(re.findall(r'"(/(?:viz|chordata|dkmpc)/[a-z_]+)', text))
    assert used and used <= SERVED, used - SERVED
    assert json.loads(text)['content']['items'][0]['content']['panelType'] == 'ThreeDee'


class Client(threading.Thread):
    """A Foxglove WebSocket client (subprotocol foxglove.sdk.v1): subscribes every advertised channel."""

    def __init__(self, port, seconds):
        super().__init__(daemon=True)
        self.port, self.seconds = port, seconds
        self.channels, self.messages, self.error = {}, {}, None

    def run(self):
        try:
            asyncio.run(self.session())
        except Exception as err:  # noqa: BLE001 - reported by the test
            self.error = err

    async def session(self):
        import websockets
        async with websockets.connect(f'ws://127.0.0.1:{self.port}', subprotocols=['foxglove.sdk.v1']) as ws:
            assert ws.subprotocol == 'foxglove.sdk.v1'
            end = time.monotonic() + self.seconds
            while time.monotonic() < end:
                try:
                    m = await asyncio.wait_for(ws.recv(), timeout=max(end - time.monotonic(), 0.01))
                except asyncio.TimeoutError:
                    break
                if isinstance(m, str):
                    op = json.loads(m)
                    if op['op'] == 'advertise':
                        new = {c['id']: c for c in op['channels']}
                        self.channels.update(new)
                        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                            {'id': cid, 'channelId': cid} for cid in new]}))
                elif m[0] == 1:                      # message data: opcode, subscription id, log time, payload
                    _, sid, _ = struct.unpack_from('<BIQ', m)
                    self.messages.setdefault(self.channels[sid]['topic'], []).append(bytes(m[13:]))


@pytest.mark.graph
def test_viz_advertises_its_channels_and_streams_while_the_sim_runs(ros_node, launch):
    from dkmpc_common import conversions as cv
    from dkmpc_msgs.msg import ControllerStatus, PressureCommand
    from dkmpc_ros import qos
    launch('chordata_sim', 'sim', '--ros-args', '-p', 'publish_markers:=true')
    launch('dkmpc_controller', 'reference', '--ros-args', '-p', 'trajectory:=O')
    viz = launch('dkmpc_controller', 'viz', '--ros-args', '-p', 'port:=0')
    assert dkmpc_testing.spin_until(ros_node, lambda: 'WebSocket server on ws://127.0.0.1:' in viz.output(), 30), \
        viz.output()
    port = int(re.search(r'ws://127\.0\.0\.1:(\d+)', viz.output()).group(1))
    cmd = ros_node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), qos.STREAM_OUT)
    status = ros_node.create_publisher(ControllerStatus, topics.resolved(topics.STATUS), qos.STATUS)
    # viz subscribes what this test publishes: wait for it, so that no message goes before it listens
    assert dkmpc_testing.wait_for_subscribers(ros_node, status, 1, timeout=30.0), viz.output()
    assert dkmpc_testing.wait_for_subscribers(ros_node, cmd, 2, timeout=30.0), viz.output()     # sim + viz
    client = Client(port, 6.0)
    client.start()
    while client.is_alive():
        now = ros_node.get_clock().now().nanoseconds
        cmd.publish(cv.pressure_command([5.0] * 9, now))
        st = ControllerStatus(controller='dkmpc', qp_status='solved', tracking_error_m=0.001)
        st.header.stamp = cv.time_msg(now)
        status.publish(st)
        dkmpc_testing.spin_for(ros_node, 0.1)
    client.join()
    assert client.error is None, repr(client.error)
    assert {c['topic'] for c in client.channels.values()} == SERVED
    enc = {c['topic']: (c['encoding'], c['schemaName']) for c in client.channels.values()}
    assert enc['/viz/backbone'] == ('protobuf', 'foxglove.SceneUpdate') and enc['/viz/tracking'][0] == 'json'
    assert SERVED <= set(client.messages), set(SERVED) - set(client.messages)
    assert len(client.messages['/viz/tip']) > 40                            # 20 Hz for about 5 s
    state = json.loads(client.messages[topics.resolved(topics.PRESSURE_STATE)][-1])
    assert len(state['pressures_kpa']) == 9 and state['setpoints_kpa'] == [5.0] * 9 and not state['vented']
    assert json.loads(client.messages[topics.resolved(topics.PRESSURE_CMD)][-1]) == {'pressures_kpa': [5.0] * 9}
    assert json.loads(client.messages[topics.resolved(topics.STATUS)][-1])['qp_status'] == 'solved'
    track = json.loads(client.messages['/viz/tracking'][-1])
    assert 400 < track['tip_mm']['z'] < 460 and 'reference_mm' in track and track['error_mm'] < 100
    assert b'backbone' in client.messages['/viz/backbone'][-1] and b'reference' in client.messages['/viz/reference'][-1]
