"""playback.py, the pure part of `play`: QoS from recorded offers, topic choice, timing, laps."""
import pytest
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from dkmpc_model.data import bag_io
from dkmpc_model.data.playback import NS, PlaybackError, Timeline, Topic, TopicQos, playback_qos, select

INF = QosTime(9223372036, 854775807)


def offer(reliability, durability=QosDurability.VOLATILE, depth=5):
    return Qos(QosHistory.KEEP_LAST, depth, reliability, durability, INF, INF, QosLiveliness.AUTOMATIC, INF, False)


def test_qos_follows_the_recorded_publishers():
    assert playback_qos([offer(QosReliability.BEST_EFFORT)]) == TopicQos(False, False, 5)
    # a reliable publisher serves best-effort subscribers too: reliable unless every offer was best effort
    assert playback_qos([offer(QosReliability.BEST_EFFORT), offer(QosReliability.RELIABLE)]).reliable
    assert playback_qos([offer(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1)]) == TopicQos(True, True, 1)
    assert not playback_qos([offer(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL),
                             offer(QosReliability.RELIABLE)]).transient_local
    # what ros2 bag record stores for a discovered publisher: history unknown, depth 0
    assert playback_qos([bag_io.qos_profile(reliable=False)]) == TopicQos(False, False, 10)
    assert playback_qos([]) == TopicQos()          # a bag without QoS: reliable, volatile


def test_topics_are_chosen_by_name_and_a_missing_one_is_named():
    have = {t: Topic(t, 'std_msgs/msg/String', 1, TopicQos()) for t in ('/a', '/b')}
    assert [t.name for t in select(have)] == ['/a', '/b']
    assert [t.name for t in select(have, ['b'])] == ['/b']
    with pytest.raises(PlaybackError, match=r'no topic /c \(it has: /a, /b\)'):
        select(have, ['/a', '/c'])


def test_timeline_keeps_the_recorded_spacing_scaled_by_the_rate():
    tl = Timeline(10 * NS, 20 * NS, rate=2.0, start_s=4.0)
    assert tl.first_ns == 14 * NS
    assert tl.wall_offset_s(14 * NS) == 0.0
    assert tl.wall_offset_s(18 * NS) == pytest.approx(2.0)      # 4 s of bag in 2 s
    assert tl.bag_time_ns(2.0) == 18 * NS                       # what /clock says then
    # the next lap starts where this one ended: the played part (6 s of bag) later
    assert tl.wall_offset_s(14 * NS, lap=1) == pytest.approx(3.0)
    assert tl.bag_time_ns(3.5, lap=1) == 15 * NS


@pytest.mark.parametrize('kw, match', [({'rate': 0.0}, '--rate'), ({'start_s': -1.0}, '--start'),
                                       ({'start_s': 11.0}, 'past the end')])
def test_timeline_refuses_what_cannot_be_played(kw, match):
    with pytest.raises(PlaybackError, match=match):
        Timeline(10 * NS, 20 * NS, **kw)
