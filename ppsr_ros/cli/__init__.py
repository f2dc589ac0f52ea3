"""``ppsr``: the command-line tool, one module per verb (record, train, evaluate, info, recover), as ros2bag.

Every command exits with a one-line reason on bad input: status 2 for a bad argument or path
(:class:`~ppsr_ros.errors.UsageError`), 1 for bad data (a damaged bag or model). Any other failure is
a bug: it is printed as one ``internal error:`` line (status 70) unless ``ppsr --debug`` asks for
the traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ppsr_ros import __version__
from ppsr_ros.cli import evaluate, info, record, recover, train
from ppsr_ros.cli._args import _Parser
from ppsr_ros.errors import PpsrError, UsageError, one_line

__all__ = ['VERBS', 'build_parser', 'main']

#: exit status of a failure that is not bad input (a bug), as in sysexits.h
EX_SOFTWARE = 70

#: the verbs: each module has HELP, add_arguments(parser, worlds, layouts) and main(args) -> exit status
VERBS = {'record': record, 'train': train, 'evaluate': evaluate, 'info': info, 'recover': recover}


def build_parser() -> argparse.ArgumentParser:
    from ppsr_ros.worlds import WORLDS

    worlds = sorted(WORLDS)
    layouts = sorted({layout for w in WORLDS.values() for layout in w.layouts})
    parser = _Parser(prog='ppsr', description='P-PSR for ROS 2: record bags, learn models, evaluate them, '
                     'inspect and recover bags.')
    parser.add_argument('--version', action='version', version=f'ppsr {__version__}')
    parser.add_argument('--debug', action='store_true', help='show the traceback of any failure')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    for name, verb in VERBS.items():
        text = verb.HELP
        p = sub.add_parser(name, help=text, description=text[0].upper() + text[1:] + '.')
        verb.add_arguments(p, worlds, layouts)
        p.set_defaults(func=verb.main)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ppsr``: the exit status (0, 1 bad data, 2 bad usage, 70 a bug, 130 interrupted)."""
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        print(f'error: {one_line(exc)}', file=sys.stderr)
        return exc.exit_status
    try:
        return int(args.func(args))
    except PpsrError as exc:
        if args.debug:
            raise
        print(f'error: {one_line(exc)}', file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 -- a bug: one line unless --debug asks for the traceback
        if args.debug:
            raise
        print(f'internal error: {type(exc).__name__}: {one_line(exc)} (a bug in ppsr_ros; '
              f'ppsr --debug {args.command} ... shows the traceback)', file=sys.stderr)
        return EX_SOFTWARE


if __name__ == '__main__':
    raise SystemExit(main())
