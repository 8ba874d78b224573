"""The process limits a pcvr command raises for itself and the services it starts.

Why: a dataset keeps every points file open (its footer read once), and a billion-point build
writes about a thousand of them, past the soft limit of 1,024 open files that most desktop
sessions start with; the hard limit (usually 4,096 or more) is the user's to take, and services
started by the launcher inherit it.
"""

from __future__ import annotations

import resource


def raise_open_file_limit() -> int:
    """Soft limit on open files up to the hard limit; returns the limit now in force."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard == resource.RLIM_INFINITY or soft < hard:
        target = hard if hard != resource.RLIM_INFINITY else max(soft, 1 << 16)
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
            soft = target
        except (ValueError, OSError):
            pass
    return soft
