#!/usr/bin/env python3
"""Runs a command on a pseudo-terminal for a while (for curses tools such as
`cantools monitor`), then stops it with SIGINT and prints what it showed.

usage: run_tty.py SECONDS COMMAND [ARG ...]

Prints `STILL RUNNING after SECONDS s` if the command was still running when its time was
up (then stopped), or `EXITED early with STATUS` if it ended by itself; then `SCREEN:` and
the text it wrote, with terminal control sequences removed. Exit status 0.
"""
import fcntl
import os
import pty
import re
import select
import signal
import struct
import sys
import termios
import time

ROWS = 200
COLS = 250


def main():
    seconds = float(sys.argv[1])
    argv = sys.argv[2:]
    pid, fd = pty.fork()
    if pid == 0:
        os.environ["TERM"] = "xterm"
        # Room for every message of the rig's DBC with its signals one per line (cantools
        # monitor's layout: about 110 lines with the e-stops and all four heartbeats), so
        # that no message falls off the bottom of the screen.
        os.environ["LINES"] = str(ROWS)
        os.environ["COLUMNS"] = str(COLS)
        fcntl.ioctl(0, termios.TIOCSWINSZ, struct.pack("HHHH", ROWS, COLS, 0, 0))
        os.execvp(argv[0], argv)
    out = bytearray()
    end = time.monotonic() + seconds
    status = None

    def pump(timeout):
        r, _, _ = select.select([fd], [], [], timeout)
        if r:
            try:
                data = os.read(fd, 65536)
            except OSError:
                return False
            if not data:
                return False
            out.extend(data)
        return True

    while time.monotonic() < end:
        done, st = os.waitpid(pid, os.WNOHANG)
        if done:
            status = st
            break
        pump(0.05)
    if status is None:
        print(f"STILL RUNNING after {seconds} s")
        os.kill(pid, signal.SIGINT)
        stop = time.monotonic() + 5
        while time.monotonic() < stop:
            done, _ = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            pump(0.05)
        else:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
    else:
        while pump(0.05):
            pass
        print(f"EXITED early with {os.waitstatus_to_exitcode(status)}")
    text = out.decode("utf-8", "replace")
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b[()][A-Za-z0-9]|\x1b[=>]", " ", text)
    print("SCREEN:")
    print(text)


if __name__ == "__main__":
    main()
