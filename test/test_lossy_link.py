"""The lossy link's core (tools/testing/lossy_link.py): what it drops, when it delivers, in what order."""
import itertools

import pytest
from lossy_link import Direction


def drain(d, until, step=0.001, start=0.0):
    """(time, frame) of every frame delivered while time runs from start to until."""
    out = []
    for k in range(int(round((until - start) / step)) + 1):
        t = start + k * step
        out += [(t, f) for f in d.due(t)]
    return out


def test_no_loss_no_delay_delivers_everything_at_once_in_order():
    d = Direction()
    for i in range(100):
        assert d.offer(i, 0.0)
    assert d.due(0.0) == list(range(100))
    assert d.counts == {'offered': 100, 'lost': 0, 'cut': 0, 'delivered': 100}


def test_delay_holds_each_frame_exactly_that_long():
    d = Direction(delay_s=0.005)
    d.offer('a', 1.000)
    d.offer('b', 1.002)
    assert d.due(1.0049) == [] and d.next_due() == pytest.approx(1.005)
    assert d.due(1.005) == ['a']
    assert d.due(1.0069) == [] and d.due(1.007) == ['b']
    assert d.next_due() is None


def test_order_is_kept_for_frames_offered_at_the_same_time():
    d = Direction(delay_s=0.01)
    for i in range(50):
        d.offer(i, 2.0)
    assert d.due(2.01) == list(range(50))


def test_loss_drops_that_fraction_independently_and_is_seeded():
    d = Direction(loss=0.02, seed=4)
    kept = [i for i in range(50_000) if d.offer(i, 0.0)]
    assert d.counts['lost'] == 50_000 - len(kept)
    assert 0.018 < d.counts['lost'] / 50_000 < 0.022
    again = Direction(loss=0.02, seed=4)
    assert [i for i in range(50_000) if again.offer(i, 0.0)] == kept        # reproducible
    assert d.due(0.0) == kept                                               # the rest, in order
    # independent: no run of losses much longer than chance allows (0.02^4 * 5e4 = 0.008 expected)
    lost = sorted(set(range(50_000)) - set(kept))
    runs = max(sum(1 for _ in g) for _, g in itertools.groupby(enumerate(lost), lambda p: p[1] - p[0]))
    assert runs <= 3


def test_full_loss_delivers_nothing():
    d = Direction(loss=1.0)
    assert not any(d.offer(i, 0.0) for i in range(100))
    assert d.due(10.0) == []


def test_cut_drops_the_frames_on_the_wire_and_everything_offered_until_restored():
    d = Direction(delay_s=0.005)
    d.offer('in flight', 0.0)
    d.set_up(False)
    assert not d.offer('while down', 0.001)
    assert d.due(1.0) == []
    d.set_up(True)
    assert d.offer('after', 1.0)
    assert drain(d, 1.01, start=1.0) == [(pytest.approx(1.005, abs=1e-9), 'after')]
    assert d.counts['cut'] == 2


def test_directions_are_independent():
    fwd, back = Direction(loss=1.0), Direction(delay_s=0.002)
    fwd.offer('x', 0.0)
    back.offer('y', 0.0)
    fwd.set_up(False)
    assert back.up and back.due(0.002) == ['y'] and fwd.due(1.0) == []


@pytest.mark.parametrize('kw', [{'loss': -0.1}, {'loss': 1.5}, {'delay_s': -0.001}])
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError):
        Direction(**kw)
