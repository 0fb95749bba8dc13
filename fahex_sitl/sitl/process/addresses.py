"""``HOST:PORT`` parsing, shared by ``fahex-sitl run`` (its ``--listen``/``--out``/``--gcs-remote`` options) and the
lossy relay."""

from __future__ import annotations

__all__ = ["parse_hostport"]


def parse_hostport(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT`` or ``PORT`` → (host, port); ValueError (one line, naming the text) on anything else."""
    s = str(text).strip()
    host, _, port = s.rpartition(":")
    host = host or default_host
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"expected HOST:PORT or PORT, got {text!r}") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"port {p} out of range 0..65535")
    return host, p
