"""The bag options `train` and `score` share: the topics and, for other message types, the fields."""
from dkmpc_common import topics
from dkmpc_model.data import message_fields as mf
from dkmpc_model.data.loading import STANDARD_TYPES, load_bags


def field_list(text: str) -> list:
    """'a,b.c' -> ['a', 'b.c'] (the --tip-fields / --command-fields argument)."""
    fields = [f.strip() for f in text.split(',') if f.strip()]
    if not fields:
        raise ValueError(f'no field names in {text!r}')
    return fields


def add_topic_options(parser):
    """The bag topic options of train and score: topics and, for other message types, fields."""
    parser.add_argument('--tip-topic', default=topics.resolved(topics.TIP), help='tip topic (default %(default)s)')
    parser.add_argument('--command-topic', default=topics.resolved(topics.PRESSURE_CMD),
                        help='command topic (default %(default)s)')
    parser.add_argument('--tip-fields', type=field_list, metavar='FIELD[,FIELD...]',
                        help=f'float fields of the tip messages to use, e.g. point.x,point.y (default: '
                        f'every float field; required unless the tip topic is {mf.TIP_TYPE})')
    parser.add_argument('--command-fields', type=field_list, metavar='FIELD[,FIELD...]',
                        help=f'float fields of the command messages to use, e.g. pressures_kpa (default: '
                        f'every float field; required unless the command topic is {mf.COMMAND_TYPE})')


def load_from_args(args):
    """load_bags with the options of add_topic_options; other message types need named fields."""
    return load_bags(args.bags, tip_topic=args.tip_topic, command_topic=args.command_topic,
                     tip_fields=args.tip_fields, command_fields=args.command_fields,
                     expect_types=STANDARD_TYPES, pressure_topic=getattr(args, 'pressure_topic', None) or None)
