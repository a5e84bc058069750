#!/usr/bin/env python3
"""Runs a command and writes its peak memory to a file: the kernel's exact peak resident set of
the largest single process among the command and its descendants (getrusage's ru_maxrss), and
the largest sum of the resident sets of the whole process tree, sampled every 50 ms from
/proc/PID/stat. The first is exact for a one-process program such as pifpaf and a lower bound
for openpifpaf, whose data-loader workers are processes of their own; the second an upper
bound (pages a fork shares are counted in every process). Used by the bench scripts for the
issue's "peak memory (RSS) at most openpifpaf's on the same work".

(Proportional set sizes would split shared pages fairly, but /proc/PID/smaps_rollup takes
~40 ms per read of a 3 GB process, holding its memory map lock: sampled, it slowed the
benchmarked programs themselves.)

    reference/peak_rss.py OUT_FILE COMMAND [ARG...]

OUT_FILE gets one line, `largest_process_mib tree_mib`; the exit status is the command's.
"""
import os
import resource
import subprocess
import sys
import time

PAGE = os.sysconf('SC_PAGE_SIZE')


def tree_rss(root):
    """Bytes resident in `root` and its descendants now, shared pages once per process."""
    parents, rss = {}, {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as f:
                fields = f.read().rsplit(')', 1)[1].split()
        except OSError:
            continue
        # after the command name: state, ppid, ..., rss (field 24 of stat, in pages)
        parents[int(entry)] = int(fields[1])
        rss[int(entry)] = int(fields[21]) * PAGE
    total = 0
    for pid, size in rss.items():
        p = pid
        while p in parents and p != root:
            p = parents[p]
        if p == root:
            total += size
    return total


def main():
    out, command = sys.argv[1], sys.argv[2:]
    child = subprocess.Popen(command)
    tree = 0
    while child.poll() is None:
        tree = max(tree, tree_rss(child.pid))
        time.sleep(0.05)
    largest = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    with open(out, 'w') as f:
        f.write(f'{largest / 2**20:.0f} {max(tree, largest) / 2**20:.0f}\n')
    sys.exit(child.returncode)


if __name__ == '__main__':
    main()
