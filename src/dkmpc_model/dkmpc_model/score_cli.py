"""`score --model MODEL BAG... [--steps N] [--json OUT]`: open-loop prediction error of a model.

Loads the model (numpy only), loads and aligns the bags like training does, rolls the model
forward from the true state N steps earlier with the recorded commands (scoring.score), and
prints the 1-step and N-step tip errors next to the persistence predictor x_{k+j} = x_k.
"""
import argparse
import json
import sys
from pathlib import Path

from dkmpc_common import topics
from dkmpc_model.bag_options import add_topic_options
from dkmpc_model.models.koopman_model import load_model
from dkmpc_model.models.model_file import ModelFileError
from dkmpc_model.training.scoring import ScoringError, format_table, score


def build_parser():
    p = argparse.ArgumentParser(
        prog='score', description='Score a saved Koopman model on bags: one-step and N-step '
        'open-loop tip prediction errors (mm), with the persistence predictor for comparison.')
    p.add_argument('--model', required=True, help='model file (.npz) written by train')
    p.add_argument('bags', nargs='+', metavar='BAG', help='rosbag2 folders')
    p.add_argument('--steps', type=int, default=10, help='prediction horizon N (default 10)')
    p.add_argument('--json', metavar='OUT', help='write the figures as JSON here')
    add_topic_options(p)
    p.add_argument('--pressure-topic', default=None, metavar='TOPIC',
                   help='measured pressures, for a model whose state has them (default: the topic it was '
                   'trained with)')
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    from dkmpc_model.bag_options import load_from_args
    from dkmpc_model.data.dataset import DatasetError
    try:
        model = load_model(args.model)
        if model.n_pressure and not args.pressure_topic:
            args.pressure_topic = model.metadata.get('pressure_topic') or topics.resolved(topics.PRESSURE_STATE)
        elif not model.n_pressure:
            args.pressure_topic = None
        trajs = load_from_args(args)
        result = score(model, trajs, steps=args.steps)
    except (ModelFileError, DatasetError, ScoringError) as e:
        print(f'score: error: {e}', file=sys.stderr)
        return 2
    result['bags'] = [str(b) for b in args.bags]
    print(format_table(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
        print(f'written {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
