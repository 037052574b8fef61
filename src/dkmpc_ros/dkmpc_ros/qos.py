"""QoS profiles by role: the one place a dkmpc topic's QoS is chosen (ROS glue).

The periodic streams (tip, pressure state, pressure command: 20 Hz each) may cross a lossy link
between a robot PC and a control PC (docs/usage.md "Two computers").  Their writers and readers get
different profiles on purpose; a reliable writer matches best-effort and reliable readers alike:
- STREAM_OUT (every writer of a periodic stream): reliable, keep the last 20 (1 s at 20 Hz).
  Reliable so that a reader that wants every sample (the recorder) can have a lost one repaired;
  keep-last so that the writer never blocks on a slow or cut-off reader.  The repair comes on the
  writer's next heartbeat: the workspace's Fast DDS profile (config/fastdds.xml) makes that 50 ms
  instead of Fast DDS's 3 s, well inside the 1 s of history.  A faster writer takes
  stream_out(rate_hz), the same 1 s at its rate: the valves' state (50 Hz ticks and a write per
  command) kept 20 samples, 0.29 s, and a repair that took 0.3 s on a loaded host with 2 % loss
  came after its sample had left the history (the control host's recorder missed it); the
  simulator's tip and state above real time (factor 10: 200 a wall second, chordata_sim.sim_node).
- STREAM_IN (a reader that acts on the newest sample: the controller's tip and pressure state, the
  valves' and the simulator's commands): best effort, depth 5.  A lost sample is replaced by the
  next one 50 ms later; a reliable reader would hold every later sample back until the lost one is
  repaired (measured: up to 2.9 s under 2 % loss with the default heartbeat), longer than the
  valve watchdog (0.25 s).  Malformed commands are rejected by the valves whatever the QoS.
- STATUS: /dkmpc/status, for monitors, not a control input: reliable, depth 10.
- LATCHED: data a late joiner needs once (the reference path, the model identity).
  Reliable, transient-local, depth 1: the last message is kept for subscribers that join later.
- DIAGNOSTICS: /diagnostics, reliable, as diagnostic_aggregator expects.
- CLOCK_TICKS: a node whose work follows simulated time message by message (the mpc on sim time):
  reliable, depth 20, so that it sees every /clock step in order.  rclpy's own /clock reader keeps
  only the newest (best effort, depth 1): at a real-time factor of 10 two steps 5 ms apart often
  reached the mpc as one, and the control tick of the first was lost.
"""
import math

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STREAM_OUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


def stream_out(rate_hz: float) -> QoSProfile:
    """STREAM_OUT for a writer of rate_hz samples a second: at least 1 s of history."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(STREAM_OUT.depth, math.ceil(rate_hz)),
                      reliability=STREAM_OUT.reliability, durability=STREAM_OUT.durability)


STREAM_IN = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
CLOCK_TICKS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.RELIABLE)
