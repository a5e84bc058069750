#!/usr/bin/env python3
"""Runs a command and writes its peak memory to a file: the largest sum of the proportional
set sizes (PSS: resident pages, those shared between processes divided among them, so that
forked data-loader workers are not counted once per worker) of the command and all its
descendants, sampled every 50 ms from /proc, and the kernel's exact peak resident set of the
largest single process (getrusage's ru_maxrss). Used by the bench scripts for the issue's
"peak memory (RSS) at most openpifpaf's on the same work".

    reference/peak_rss.py OUT_FILE COMMAND [ARG...]

OUT_FILE gets one line, `tree_pss_mib largest_process_rss_mib`; the exit status is the command's.
"""
import os
import resource
import subprocess
import sys
import time

PAGE = os.sysconf('SC_PAGE_SIZE')


def memory(pid, stat_rss):
    """Bytes of `pid`'s proportional set size, its resident set where that is unreadable."""
    try:
        with open(f'/proc/{pid}/smaps_rollup') as f:
            for line in f:
                if line.startswith('Pss:'):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return stat_rss


def tree_memory(root):
    """Bytes in `root` and its descendants now."""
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
            total += memory(pid, size)
    return total


def main():
    out, command = sys.argv[1], sys.argv[2:]
    child = subprocess.Popen(command)
    peak = 0
    while child.poll() is None:
        peak = max(peak, tree_memory(child.pid))
        time.sleep(0.05)
    process = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    with open(out, 'w') as f:
        f.write(f'{peak / 2**20:.0f} {process / 2**20:.0f}\n')
    sys.exit(child.returncode)


if __name__ == '__main__':
    main()
