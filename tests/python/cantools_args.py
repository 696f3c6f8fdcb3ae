#!/usr/bin/env python3
"""Parses a cantools command line with cantools' own argument parser, without running it.

usage: cantools_args.py ARG ...   (the arguments after `cantools`)

For `monitor`, prints `ARGS interface=... channel=... database=... bus_kwargs=...` and
exits 0; a command line cantools rejects exits 2 with argparse's usage error.
"""
import sys

import cantools
import cantools.subparsers.monitor as monitor


def show(args):
    print(
        f"ARGS interface={args.interface} channel={args.channel} "
        f"database={args.database} bus_kwargs={getattr(args, 'bus_kwargs', None)}"
    )


monitor._do_monitor = show
sys.argv = ["cantools", *sys.argv[1:]]
cantools._main()
