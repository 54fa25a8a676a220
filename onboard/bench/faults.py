"""``onboard bench faults``: the leadership protocol under seeded fault schedules.

Runs --schedules seeded schedules of the fault-injection harness
(:mod:`onboard.swarm.faults`): 3 to 5 robots electing leaders of one or two
obstructions while robots crash and restart, the network partitions and heals, loses,
delays, duplicates and reorders messages, and clocks run at rates within the protocol's
drift bound. After every event it checks that no obstruction has two leaders in one
term and no two robots hold its lease at once; after the leader's loss, a new leader
within two lease periods whenever a majority is connected; after healing, agreement.
Prints the figures (violations, times to a new leader in lease periods, agreement,
elections, faults and messages); the exit status is 1 when any schedule failed a check,
and a failing schedule is named by its seed: ``--replay SEED`` runs it alone and prints
every fault and decision, identically each time.
"""

from __future__ import annotations

import argparse

from onboard.bench import add_parser

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    from onboard.swarm.faults import add_arguments

    p = add_parser(
        subparsers,
        "faults",
        __doc__,
        help="leadership under seeded crashes, partitions, loss, delay, skew (json)",
        epilog="example: onboard bench faults --schedules 1000 --json",
    )
    add_arguments(p)
