"""Reading the bags of a graph run: what each host's recorder heard, with receive (log) times."""
from dataclasses import dataclass

import numpy as np


@dataclass
class Heard:
    log_ns: int        # when the recorder got it (time.time_ns(): one clock for every namespace)
    stamp_ns: int      # the message's header stamp
    msg: object


def read_bag(path):
    """{topic: [Heard, ...]} in log-time order."""
    from rosbags.highlevel import AnyReader

    from dkmpc_model.data import bag_io
    out = {}
    with AnyReader([path], default_typestore=bag_io.typestore()) as reader:
        for conn, log_ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            h = getattr(msg, 'header', None)
            stamp = h.stamp.sec * 1_000_000_000 + h.stamp.nanosec if h is not None else 0
            out.setdefault(conn.topic, []).append(Heard(log_ns, stamp, msg))
    return out


def latency_ms(sent, received):
    """Per message heard on both sides (matched by header stamp): receive minus send log time, ms."""
    first = {}
    for h in sent:
        first.setdefault(h.stamp_ns, h.log_ns)
    return np.array([(h.log_ns - first[h.stamp_ns]) * 1e-6 for h in received if h.stamp_ns in first])


def percentiles(values, qs=(50, 99)):
    return {q: float(np.percentile(values, q)) if len(values) else float('nan') for q in qs}
