"""What `play` does with a bag, without rclpy: open it, choose topics and QoS, time the messages.

The bag is read with rosbags (mcap or sqlite3, as `record`, `collect_sim` or `ros2 bag record`
wrote it).  A message recorded at log time t goes out at wall time
``wall0 + (t - (bag_start + start)) / rate``: the recorded spacing, scaled by the rate.  With
loop the bag starts over after its last message, one bag duration later, so the clock never
runs backwards within a lap.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

NS = 1_000_000_000


class PlaybackError(RuntimeError):
    """A bag that cannot be played as asked: one line for the user."""


@dataclass(frozen=True)
class TopicQos:
    """The publisher QoS for a topic, from what its recorded publishers offered (rosbag2's rule)."""
    reliable: bool = True
    transient_local: bool = False
    depth: int = 10


def _value(policy) -> int:
    return int(getattr(policy, 'value', policy))     # rosbags' enums are plain Enums


def playback_qos(offered) -> TopicQos:
    """One profile for all recorded publishers: best effort only when every one was (a reliable
    publisher serves both kinds of subscriber), transient local only when every one was (latched
    topics stay latched), the largest recorded depth (at least 1; rosbag2 stores 0 for unknown)."""
    offered = list(offered or ())
    if not offered:
        return TopicQos()
    reliable = not all(_value(q.reliability) == 2 for q in offered)        # 2: BEST_EFFORT
    latched = all(_value(q.durability) == 1 for q in offered)              # 1: TRANSIENT_LOCAL
    depth = max([int(q.depth) for q in offered] + [0]) or 10
    return TopicQos(reliable, latched, depth)


@dataclass(frozen=True)
class Topic:
    name: str
    msgtype: str
    count: int
    qos: TopicQos


def open_bag(path):
    """An opened rosbags Reader; a missing or unreadable bag is a PlaybackError."""
    from rosbags.rosbag2 import Reader
    path = Path(path)
    if not path.exists():
        raise PlaybackError(f'no bag at {path}')
    if path.is_file() and (path.parent / 'metadata.yaml').exists():
        path = path.parent                  # the bag's .mcap or .db3 file: the folder is the bag
    try:
        reader = Reader(path)
        reader.open()
    except Exception as err:  # noqa: BLE001 - rosbags raises several kinds; all mean: not a bag we can read
        raise PlaybackError(f'cannot read the bag {path}: {err}') from None
    return reader


def topics(reader) -> dict[str, Topic]:
    out: dict[str, Topic] = {}
    for c in reader.connections:
        prev = out.get(c.topic)
        offered = getattr(c.ext, 'offered_qos_profiles', ())
        count = c.msgcount + (prev.count if prev else 0)
        out[c.topic] = Topic(c.topic, c.msgtype, count, playback_qos(offered))
    return out


def select(available: dict[str, Topic], wanted=None) -> list[Topic]:
    """The topics to play (all when none are named); a named topic the bag lacks is an error."""
    if not wanted:
        return [available[t] for t in sorted(available)]
    wanted = [t if t.startswith('/') else '/' + t for t in wanted]
    missing = [t for t in wanted if t not in available]
    if missing:
        raise PlaybackError(f"the bag has no topic {', '.join(missing)} (it has: "
                            f"{', '.join(sorted(available)) or 'none'})")
    return [available[t] for t in dict.fromkeys(wanted)]


@dataclass
class Timeline:
    """Maps bag log times to wall times for one playback (rate, start offset, laps)."""
    bag_start_ns: int
    bag_end_ns: int
    rate: float = 1.0
    start_s: float = 0.0

    def __post_init__(self):
        if not self.rate > 0:
            raise PlaybackError(f'--rate must be > 0, got {self.rate}')
        if self.start_s < 0:
            raise PlaybackError(f'--start must be >= 0, got {self.start_s}')
        if self.first_ns > self.bag_end_ns and self.bag_end_ns >= self.bag_start_ns:
            raise PlaybackError(f'--start {self.start_s:g} s is past the end of the bag '
                                f'({self.duration_ns / NS:.3f} s long)')

    @property
    def first_ns(self) -> int:
        """The log time playback starts from."""
        return self.bag_start_ns + int(round(self.start_s * NS))

    @property
    def duration_ns(self) -> int:
        return self.bag_end_ns - self.bag_start_ns

    def lap_ns(self) -> int:
        """Bag time between the starts of two laps: the played part, and at least 1 ms."""
        return max(self.bag_end_ns - self.first_ns, 1_000_000)

    def wall_offset_s(self, log_ns: int, lap: int = 0) -> float:
        """Seconds after the playback started at which the message logged at log_ns goes out."""
        return (log_ns - self.first_ns + lap * self.lap_ns()) / NS / self.rate

    def bag_time_ns(self, wall_offset_s: float, lap: int = 0) -> int:
        """The bag's log time at wall_offset_s into the playback (what --clock publishes)."""
        return self.first_ns + int(round(wall_offset_s * self.rate * NS)) - lap * self.lap_ns()


def schedule(reader, chosen: list[Topic], timeline: Timeline, loop=False, max_laps=None):
    """(wall offset s, topic, log ns, raw CDR bytes, lap) in order; endless with loop unless max_laps."""
    names = {t.name for t in chosen}
    conns = [c for c in reader.connections if c.topic in names]
    lap = 0
    while True:
        n = 0
        for conn, log_ns, raw in reader.messages(connections=conns, start=timeline.first_ns):
            n += 1
            yield timeline.wall_offset_s(log_ns, lap), conn.topic, log_ns, raw, lap
        lap += 1
        if not loop or n == 0 or (max_laps is not None and lap >= max_laps):
            return
