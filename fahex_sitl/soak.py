"""Old path of :mod:`fahex_sitl.perf.soak` (kept while the other parts of the restructure move to it);
``python -m fahex_sitl.soak`` still runs it."""

import sys

from .perf.soak import MAX_GROWTH_MB, failures, main, passed, run_soak, soak_mission  # noqa: F401

if __name__ == "__main__":
    sys.exit(main())
