import os
import signal
import sys


def _start_up_signal(signum, frame):
    # before the command line's own handlers are in place (imports): stop at once, nothing
    # has been written yet; no traceback
    os.write(2, f"stopped by {signal.Signals(signum).name} during start-up; nothing was written\n".encode())
    os._exit(128 + signum)


# set explicitly: a process started in the background by a shell inherits SIGINT ignored
for _name in ("SIGINT", "SIGTERM", "SIGHUP"):
    if hasattr(signal, _name):
        signal.signal(getattr(signal, _name), _start_up_signal)

if "--quiet" in sys.argv[1:]:
    # Taichi prints its banner when it is first imported, before any option is parsed
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

from .app.cli import main  # noqa: E402

sys.exit(main())
