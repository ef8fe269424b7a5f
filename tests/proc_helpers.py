"""Process-table look-ups for the tests that check no node or worker outlives its run."""
from __future__ import annotations

import os

# fields of /proc/<pid>/stat after the ")" closing the command name
STATE, PPID, PGRP = 0, 1, 2


def pids_where(field: int, value: int, zombies: bool = True) -> list[int]:
    """PIDs whose /proc stat ``field`` (PPID or PGRP) equals value; zombies optional."""
    found = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                if int(fields[field]) == value and (zombies or fields[STATE] != "Z"):
                    found.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return found
