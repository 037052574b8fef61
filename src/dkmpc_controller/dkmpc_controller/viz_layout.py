"""The Foxglove app layout for `viz` (config/foxglove_layout.json), built with foxglove.layouts.

`python -m dkmpc_controller.viz_layout > config/foxglove_layout.json` rewrites the file; a test
checks that the file is this layout and that every topic it plots is one viz serves.
Left: the 3D scene (z-up world, the arm hanging down).  Right, top to bottom: the tracking error
and tip vs reference (mm), commanded vs measured pressures of the nine channels (kPa), and the
controller status (the qp_status word, solve and step times).
"""
import json

import foxglove.layouts as fl

from dkmpc_common import topics

CHANNELS = 9      # Chordata's; more channels show in the raw message panels
PALETTE = ['#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2', '#7f7f7f', '#bcbd22']


def series(path, label, colour=None, dashed=False):
    return fl.PlotSeries(value=path, label=label, enabled=True, color=colour, timestamp_method='receiveTime',
                         line_style='dashed' if dashed else None)


def pressure_plot(state_topic, command_topic):
    paths = []
    for k in range(CHANNELS):
        paths.append(series(f'{command_topic}.pressures_kpa[{k}]', f'cmd {k}', PALETTE[k], dashed=True))
        paths.append(series(f'{state_topic}.pressures_kpa[{k}]', f'meas {k}', PALETTE[k]))
    return fl.PlotPanel(title='pressures: commanded (dashed) vs measured, kPa',
                        config=fl.PlotConfig(paths=paths, show_legend=False, time_window_mode='sliding',
                                             x_axis_val='timestamp'))


def layout(command_topic=topics.resolved(topics.PRESSURE_CMD), state_topic=topics.resolved(topics.PRESSURE_STATE),
           status_topic=topics.resolved(topics.STATUS)):
    scene = fl.ThreeDeePanel(title='Chordata', config=fl.ThreeDeeConfig(
        follow_tf='world',
        topics={t: fl.BaseRendererSceneUpdateTopicSettings(visible=True)
                for t in ('/viz/tip', '/viz/reference', '/viz/backbone')}))
    tracking = fl.PlotPanel(title='tracking, mm', config=fl.PlotConfig(paths=[
        series('/viz/tracking.error_mm', 'error', '#d62728'),
        *[series(f'/viz/tracking.tip_mm.{a}', f'tip {a}', c) for a, c in zip('xyz', PALETTE)],
        *[series(f'/viz/tracking.reference_mm.{a}', f'ref {a}', c, dashed=True) for a, c in zip('xyz', PALETTE)]],
        show_legend=True, time_window_mode='sliding'))
    status = fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=1, content=fl.IndicatorPanel(title='controller', config=fl.IndicatorConfig(
            path=f'{status_topic}.pose_fresh', style='background', fallback_label='no pose',
            fallback_color='#d62728', rules=[fl.IndicatorRule(raw_value='true', operator='=', color='#2ca02c',
                                                              label='pose fresh')]))),
        fl.SplitItem(proportion=2, content=fl.RawMessagesPanel(title='status', config=fl.RawMessagesConfig(
            topic_path=f'{status_topic}'))),
        fl.SplitItem(proportion=2, content=fl.PlotPanel(title='solve and step time, s', config=fl.PlotConfig(
            paths=[series(f'{status_topic}.solve_time_s', 'solve'), series(f'{status_topic}.step_time_s', 'step')],
            show_legend=True, time_window_mode='sliding')))])
    right = fl.SplitContainer(direction='column', items=[
        fl.SplitItem(proportion=1, content=tracking),
        fl.SplitItem(proportion=1, content=pressure_plot(state_topic, command_topic)),
        fl.SplitItem(proportion=1, content=status)])
    return fl.Layout(content=fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=1, content=scene), fl.SplitItem(proportion=1, content=right)]))


def layout_json(**topics) -> str:
    """Indented, so that a change to the layout reads as a diff."""
    return json.dumps(json.loads(layout(**topics).to_json()), indent=2) + '\n'


if __name__ == '__main__':
    print(layout_json(), end='')
