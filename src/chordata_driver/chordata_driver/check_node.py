"""Bring-up check: `ros2 run chordata_driver check` pulses each channel in turn and reports per channel.

With the valves node active and the tracker publishing calibrated tips (chordata_base), each
channel of `channels` in turn: vented for rest_s, pressure_kpa for pulse_s (bounded), vented. The
report says per channel whether the tip moved, how far (mm), which direction (azimuth about the
base z), the delay from the command to the move, and flags dead channels, swapped tubes (two
channels moving each the way the other should), wrong directions, weak and slow channels against
the expected directions (channel 3s + j: segment s, bellows j at 120 deg steps, the tip moves away
from it).  Always vents at the end, on Ctrl-C and on errors.  Exit code 1 when a channel is flagged.
"""
import sys
from dataclasses import dataclass
from pathlib import Path

from chordata_driver import bringup_check as bc
from chordata_driver.ros_arm import ArmToolNode
from chordata_driver.settings import ArmToolSettings
from dkmpc_common.settings import param
from dkmpc_ros.node_main import run_node


@dataclass
class CheckSettings(ArmToolSettings):
    channels: list = param([0, 1, 2, 3, 4, 5, 6, 7, 8], 'channels to pulse, in this order')
    pressure_kpa: float = param(10.0, 'pulse pressure', lo=1.0, hi=20.0, unit='kPa')
    pulse_s: float = param(2.0, 'pulse length', lo=0.5, hi=10.0, unit='s')
    rest_s: float = param(2.5, 'vented before each pulse (the arm settles)', lo=0.5, hi=30.0, unit='s')
    average_s: float = param(0.5, 'average the tip over the last this-long of each rest and pulse', lo=0.1,
                             hi=5.0, unit='s')
    min_move_mm: float = param(1.0, 'a channel that moves the tip less than this is dead', lo=0.1, hi=50.0, unit='mm')
    direction_tol_deg: float = param(30.0, 'largest accepted direction error', lo=1.0, hi=60.0, unit='deg')
    slow_after_s: float = param(0.5, 'a delay over this is flagged slow', lo=0.01, hi=5.0, unit='s')
    frame_id: str = param('chordata_base', 'frame the tips must be in (a calibrated tracker)')
    report: str = param('', 'also write the report to this file')


class CheckNode(ArmToolNode):
    def __init__(self):
        super().__init__('check', CheckSettings)
        self.connect(self.s.frame_id)

    def run(self):
        s = self.s
        steps = bc.plan(s.channels, s.pressure_kpa, s.pulse_s, s.rest_s)
        rec = self.run_when_ready(steps, f'pulsing channels {list(s.channels)} one at a time at {s.pressure_kpa:g} kPa',
                                  max_kpa=20.0)
        if rec is None:
            return 1
        results = bc.analyse(rec, s.average_s, s.min_move_mm, s.direction_tol_deg, s.bellows_phase_deg,
                             s.slow_after_s)
        text = bc.report(results)
        print(text)
        if s.report:
            Path(s.report).write_text(text + '\n')
        return 0 if results and all(r.ok for r in results) and len(results) == len(s.channels) else 1


# what --help says, for users (the module docstring above is for developers)
HELP = """The bring-up check of the real arm: with the valves active and the tracker publishing calibrated
tips, it pulses each channel in turn (bounded) and reports per channel whether the tip moved, how
far, which way and how late, and flags dead channels, swapped tubes, wrong directions, weak and slow
channels.  It always vents at the end, on Ctrl-C and on errors; exit code 1 when a channel is
flagged.
"""


def main(args=None):
    return run_node('ros2 run chordata_driver check', CheckNode, [CheckSettings], HELP, args)


if __name__ == '__main__':
    sys.exit(main())
