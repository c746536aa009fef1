import os
import sys

if "--quiet" in sys.argv[1:]:
    # Taichi prints its banner when it is first imported, before any option is parsed
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

from .app.cli import main  # noqa: E402

sys.exit(main())
