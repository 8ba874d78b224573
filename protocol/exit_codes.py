"""Exit statuses of the ``pcvr`` command and of the service processes: one place, because the
launcher, the CLI and the services all read or return them and a script tells outcomes apart by them."""

OK = 0
FAILED = 1  # a bug, or a service that could not go on (the launcher restarts it)
USER_ERROR = 2  # a mistake of the user's: one sentence on stderr
UNAVAILABLE = 3  # the HMD is missing, or a service kept failing and the run stopped
INTERRUPTED = 130  # Ctrl-C
