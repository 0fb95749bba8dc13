"""A small ground-station client that retries like QGroundControl does, for tests over a lossy link: the public
:class:`fahex_sitl.testing.gcs.Gcs` with its QGC retry timings (250 ms re-send, restart after 2 s without progress)
and a heartbeat every 0.5 s while it waits, so the link-loss failsafe never fires by accident.
"""

from __future__ import annotations

from fahex_sitl.testing.gcs import Gcs, RetryStats  # noqa: F401 - RetryStats re-exported for the tests


class RetryingGcs(Gcs):
    """Wraps a pymavlink connection (``conn.target_system`` already known from a heartbeat).

    Parameters
    ----------
    conn : pymavlink connection
    retry_s : float
        Re-send timeout (250 ms, as QGC's item retry).
    stall_s : float
        No progress for this long ⇒ restart the transfer.
    """

    def __init__(self, conn, retry_s: float = 0.25, stall_s: float = 2.0):
        super().__init__(conn, retry_s=retry_s, stall_s=stall_s, keepalive_s=0.5)

    def upload(self, mission, timeout: float = 60.0) -> int:
        """Upload ``mission``; returns the final ``MISSION_ACK.type`` (0 = accepted). TimeoutError after ``timeout``."""
        return self.upload_mission(mission, timeout)

    def download(self, timeout: float = 60.0):
        """Download the flight plan; returns it (items with ``current`` = 0)."""
        return self.download_mission(timeout)

    def command_acked(self, cmd: int, params: tuple[float, ...], confirmation: int, timeout: float = 20.0) -> int:
        """Send one COMMAND_LONG with ``confirmation`` every ``retry_s`` until a COMMAND_ACK for ``cmd`` arrives;
        returns its result (a re-send is identical: see :meth:`fahex_sitl.testing.gcs.Gcs.command`)."""
        return self.command(cmd, *params, timeout=timeout, confirmation=confirmation)
