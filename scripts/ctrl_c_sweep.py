"""Ctrl-C a node at random moments while a flood of messages reaches it; count the stops that were not clean.

    .venv/bin/python scripts/ctrl_c_sweep.py [--runs 100] [--single] [--seed 0] [--logs]

A publisher process sends ``std_msgs/String`` as fast as it can; each run starts a subscriber node under
``node_util.run_node`` (the ``EventsExecutor`` unless ``--single``), waits for its first message, waits a
random 0–0.3 s and stops it through the supervisor (SIGINT, then SIGTERM, then SIGKILL). A clean stop exits
0 with no traceback. When a SIGINT still raised ``KeyboardInterrupt`` wherever it landed, 6 of 260 such
stops exited 1 with pybind11's ``RuntimeError: Unable to convert call argument '0' to Python object``, and
with ``--single`` 2 of 60 printed a traceback from rclpy's ``Future.__del__`` (2026-12-24); for the figures
since ``run_node`` records SIGINTs instead, see the README's *Reliability* history.
The ROS traffic stays on this host, on a domain of its own (``ROS_DOMAIN_ID``, else one from the
process id, as the benchmarks choose).
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import tempfile
import time
from pathlib import Path


def _subscriber(events: bool) -> int:
    from rclpy.node import Node
    from std_msgs.msg import String

    from ppsr_ros.node_util import run_node

    class Flooded(Node):
        def __init__(self) -> None:
            super().__init__('flooded')
            self.received = 0
            self.create_subscription(String, 'flood', self.on_message, 10)

        def on_message(self, msg: String) -> None:
            self.received += 1
            if self.received == 1:
                print('first', flush=True)

    return run_node(Flooded, sys.argv, events=events)


def _publisher() -> int:
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import String

    from ppsr_ros.node_util import try_shutdown

    rclpy.init()
    node = Node('flood')
    pub = node.create_publisher(String, 'flood', 10)
    msg = String(data='x' * 100)
    try:
        while rclpy.ok():
            pub.publish(msg)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        try_shutdown()
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=100)
    parser.add_argument('--single', action='store_true', help='the SingleThreadedExecutor, not the EventsExecutor')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--logs', action='store_true', help="print an unclean stop's whole log, not its last line")
    parser.add_argument('--role', choices=['sweep', 'publisher', 'subscriber'], default='sweep',
                        help=argparse.SUPPRESS)
    args, _ = parser.parse_known_args()
    if args.role == 'publisher':
        return _publisher()
    if args.role == 'subscriber':
        return _subscriber(not args.single)

    from ppsr_ros.supervise import Supervisor

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))  # as the benchmarks choose one
    rng = random.Random(args.seed)
    me = [sys.executable, str(Path(__file__).resolve())]
    bad = 0
    with tempfile.TemporaryDirectory() as tmp, Supervisor(Path(tmp)) as sup:
        sup.start('publisher', [*me, '--role', 'publisher'])
        for i in range(args.runs):
            name = f'subscriber{i}'
            proc = sup.start(name, [*me, '--role', 'subscriber'] + (['--single'] if args.single else []),
                             pipe_stdout=True)
            assert proc.stdout is not None
            first = proc.stdout.readline()  # its first message (or '' when it died first)
            time.sleep(rng.uniform(0.0, 0.3))
            code = sup.stop(proc)
            log = sup.log(name)
            if code != 0 or 'Traceback' in log or not first:
                bad += 1
                last = log.strip().splitlines()[-1:] or ['(no output)']
                print(f'run {i}: exit {code}: {log if args.logs else last[0]}', flush=True)
    executor = 'SingleThreadedExecutor' if args.single else 'EventsExecutor'
    print(f'{bad} of {args.runs} stops were not clean ({executor})')
    return int(bad > 0)


if __name__ == '__main__':
    sys.exit(main())
