"""Camera -> chordata_base calibration: `ros2 run chordata_driver calibrate --ros-args -p output:=cal.yaml`.

Records the arm at rest and a few bounded single-channel moves (each channel of `channels` in
turn: vented for rest_s, ramped to pressure_kpa over ramp_s, held for hold_s, vented), commanded on
/chordata/pressure_cmd through the valves node, while the tracker publishes the tip in the CAMERA
frame (run it with an identity calibration and `-p frame_id:=camera`, see the README); or reads
the same from a bag (`-p bag:=PATH`, nothing is commanded).  It estimates the base axis (the
normal of the triangle of the three moves of a segment), the rest tip on it (arm_length_m from the
base), x from the channels' bending directions, and writes a params file for the tracker
(calibration.translation_m, calibration.rotation_xyzw).  Always vents at the end, on Ctrl-C and on
errors.  Exit code 1 when the estimate fails (the reason is printed).
"""
import sys
from dataclasses import dataclass
from pathlib import Path

from chordata_driver import calibration as cal
from chordata_driver.arm_protocol import HARD_MAX_KPA
from chordata_driver.ros_arm import ArmToolNode, read_bag
from chordata_driver.settings import ArmToolSettings
from dkmpc_common.settings import param
from dkmpc_ros.node_main import run_node


@dataclass
class CalibrateSettings(ArmToolSettings):
    output: str = param('tracker_calibration.yaml', 'params file to write (for the tracker, after tracker.yaml)')
    bag: str = param('', 'read the recording from this rosbag2 bag instead of moving the arm')
    channels: list = param([0, 1, 2], 'channels to move, one at a time (the three of one segment at least)')
    pressure_kpa: float = param(15.0, 'pressure of each move', lo=1.0, hi=HARD_MAX_KPA, unit='kPa')
    ramp_s: float = param(1.0, 'ramp up over this long (no ringing)', lo=0.0, hi=10.0, unit='s')
    hold_s: float = param(4.0, 'hold each move this long', lo=1.0, hi=30.0, unit='s')
    rest_s: float = param(5.0, 'vented this long before each move (the arm settles)', lo=1.0, hi=60.0, unit='s')
    average_s: float = param(1.5, 'average the tip over the last this-long of each rest and hold', lo=0.2,
                             hi=10.0, unit='s')
    arm_length_m: float = param(0.45, 'rest tip distance from the base origin along the axis (with the marker)',
                                lo=0.05, hi=3.0, unit='m')
    camera_frame_id: str = param('camera', 'frame the tips must be in (the tracker run with frame_id:=camera)')
    node_name: str = param('tracker', 'node name in the written params file')


class CalibrateNode(ArmToolNode):
    def __init__(self):
        super().__init__('calibrate', CalibrateSettings)
        if len(self.s.channels) < 3:
            raise ValueError('channels: give the three channels of one segment at least, e.g. [0, 1, 2]')
        if not self.s.bag:
            self.connect(self.s.camera_frame_id)

    def run(self):
        s, log = self.s, self.get_logger()
        if s.bag:
            # a bag names its topics as recorded: the node's relative names resolved in its namespace
            rec = read_bag(s.bag, self.resolve_topic_name(s.tip_topic), self.resolve_topic_name(s.command_topic),
                           s.camera_frame_id)
            source = s.bag
        else:
            steps = cal.plan(s.channels, s.pressure_kpa, s.ramp_s, s.hold_s, s.rest_s)
            rec = self.run_when_ready(steps, f'moving channels {list(s.channels)} one at a time to '
                                      f'{s.pressure_kpa:g} kPa (about '
                                      f'{sum(x.rest_s + x.ramp_s + x.hold_s for x in steps):.0f} s)')
            if rec is None:
                return 1
            source = ''
        try:
            res = cal.estimate(cal.moves_from_recording(rec, s.average_s), s.arm_length_m, s.bellows_phase_deg)
        except ValueError as e:
            log.error(str(e))
            return 1
        Path(s.output).write_text(cal.params_yaml(res, s.node_name, source))
        print(cal.params_yaml(res, s.node_name, source))
        log.info(f'wrote {s.output}: load it after tracker.yaml (--params-file tracker.yaml --params-file {s.output})')
        for n in res.notes:
            log.warn(n)


# what --help says, for users (the module docstring above is for developers)
HELP = """Calibrates the camera against the arm's base: with the valves active and the tracker publishing
in the camera frame (identity calibration, -p frame_id:=camera), it records the arm at rest and a
few bounded single-channel moves, estimates the base frame, and writes a parameter file for the
tracker (calibration.translation_m, calibration.rotation_xyzw) to -p output:=FILE.yaml.  Or it
reads the same moves from a bag (-p bag:=PATH; nothing is commanded).  It always vents at the
end, on Ctrl-C and on errors; exit code 1 when the estimate fails (the reason is printed).
"""


def main(args=None):
    return run_node('ros2 run chordata_driver calibrate', CalibrateNode, [CalibrateSettings], HELP, args)


if __name__ == '__main__':
    sys.exit(main())
