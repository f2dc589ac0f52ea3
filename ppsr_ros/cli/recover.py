"""``ppsr recover``: rebuild the index and metadata of a killed recorder's bag."""

from __future__ import annotations

import argparse

from ppsr_ros.errors import PpsrError

HELP = "rebuild the index and metadata of a killed recorder's bag"


def add_arguments(recover: argparse.ArgumentParser, worlds: list[str], layouts: list[str]) -> None:
    """The verb's options."""
    recover.add_argument('path', metavar='BAG', help='the bag folder a killed recorder left (NAME or NAME.partial)')


def cmd_recover(args: argparse.Namespace) -> int:
    """Rebuild ``metadata.yaml`` (and MCAP indexes) of a bag whose recorder was killed."""
    from ppsr_ros.bagio import recover_bag
    from ppsr_ros.traces import world_of_bag

    info = recover_bag(args.path)
    print(f'recovered {info.path}: {info.message_count} messages on {len(info.topics)} topics')
    kept = {k: v for k, v in info.custom.items() if k != 'writer'}
    if kept:
        print('custom data (from the files): ' + ', '.join(f'{k} {v}' for k, v in sorted(kept.items())))
    else:
        try:
            world = f'the world ({world_of_bag(info)}) follows from the topics'
        except PpsrError:
            world = 'no topic names a known world'
        print(f'no custom data in the files (not recorded by ppsr record?): {world}; layout and seed are unknown')
    return 0


main = cmd_recover
