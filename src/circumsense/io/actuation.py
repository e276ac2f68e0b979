"""Actuation input: the cable lengths known to the host at each frame.

Two ways in:

- from Python, :meth:`ActuationInput.set_cable_lengths`;
- from any language, :class:`ActuationServer`: UDP datagrams on the loopback
  interface, one ASCII line each, cable lengths in mm separated by commas
  (``"59.8,60.1,60.1\\n"``), every segment's cables concatenated in segment order
  (``Config.n_cables_total`` values). A datagram with the wrong count, a
  non-number or a non-finite value is counted in ``rejected`` and logged, never
  raised. UDP keeps the controller fire-and-forget: the newest value wins and a
  stalled host never blocks the controller. See docs/hardware.md.

The latest value is held with the host-monotonic time it arrived
(``time.monotonic``), which is what a frame is stamped with too.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time

import numpy as np

from circumsense.config import Config
from circumsense.errors import ConfigError
from circumsense.messages import FloatArray

log = logging.getLogger(__name__)


def straight_cable_lengths_mm(config: Config) -> FloatArray:
    """Cable lengths of the straight robot: each segment's cables at its length.

    Returns
    -------
    ndarray, shape (n_cables_total,)
        mm, segment by segment.
    """
    return np.concatenate([np.full(s.n_cables, s.length_mm, dtype=np.float64) for s in config.segments])


class ActuationInput:
    """Thread-safe holder of the latest cable lengths.

    Parameters
    ----------
    config : Config
        Gives the expected count (``n_cables_total``) and the straight default.
    """

    def __init__(self, config: Config) -> None:
        self.n_cables = config.n_cables_total
        self._lock = threading.Lock()
        self._q_mm = straight_cable_lengths_mm(config)
        self._t_s = -math.inf
        self.updates = 0
        self.rejected = 0

    def set_cable_lengths(self, q_mm: object, t_s: float | None = None) -> None:
        """Set the latest cable lengths.

        Parameters
        ----------
        q_mm : array_like, shape (n_cables_total,)
            Cable lengths, mm, finite.
        t_s : float, optional
            Host-monotonic time they hold from; now if omitted.

        Raises
        ------
        ConfigError
            Wrong count or a non-finite value (a Python caller's mistake).
        """
        q = np.asarray(q_mm, dtype=np.float64).reshape(-1)
        if q.shape != (self.n_cables,):
            raise ConfigError(f"cable_lengths_mm: got {q.shape[0]} values, expected {self.n_cables} "
                              "(Config.n_cables_total, segment by segment)")
        if not np.all(np.isfinite(q)):
            raise ConfigError(f"cable_lengths_mm = {q.tolist()!r}: expected finite numbers (mm)")
        with self._lock:
            self._q_mm = q.copy()
            self._t_s = time.monotonic() if t_s is None else float(t_s)
            self.updates += 1

    def latest(self) -> tuple[FloatArray, float]:
        """The latest cable lengths (a copy, mm) and the time they were set, s (-inf: never)."""
        with self._lock:
            return self._q_mm.copy(), self._t_s

    def sample(self, t_s: float) -> FloatArray:
        """Cable lengths to attach to a frame sampled at host time ``t_s`` (the latest value)."""
        del t_s  # zero-order hold: the newest value is the best estimate we have
        with self._lock:
            return self._q_mm.copy()


def parse_cable_line(text: str, n_cables: int) -> FloatArray:
    """Parse one ``"q1,q2,...,qn"`` line into cable lengths, mm.

    Raises
    ------
    ValueError
        Wrong count, not a number, or not finite.
    """
    parts = [p for p in text.strip().split(",")]
    if len(parts) != n_cables:
        raise ValueError(f"got {len(parts)} values, expected {n_cables}")
    q = np.array([float(p) for p in parts], dtype=np.float64)
    if not np.all(np.isfinite(q)):
        raise ValueError(f"non-finite value in {text.strip()!r}")
    return q


class ActuationServer:
    """UDP loopback server feeding an :class:`ActuationInput`.

    Parameters
    ----------
    actuation : ActuationInput
        Where accepted values go.
    host : str
        Must be a loopback address (the robot's actuation is not for the network).
    port : int
        UDP port; 0 picks a free one (read :attr:`port`).
    """

    def __init__(self, actuation: ActuationInput, host: str = "127.0.0.1", port: int = 0) -> None:
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ConfigError(f"actuation host = {host!r}: expected a loopback address (127.0.0.1 or ::1)")
        family = socket.AF_INET6 if host == "::1" else socket.AF_INET
        self.actuation = actuation
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.settimeout(0.1)
        self.host = host
        self.port: int = self._sock.getsockname()[1]
        self.rejected = 0
        self.accepted = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="circumsense-actuation", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, _addr = self._sock.recvfrom(4096)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            now = time.monotonic()
            for line in data.decode("ascii", errors="replace").splitlines():
                if not line.strip():
                    continue
                try:
                    q = parse_cable_line(line, self.actuation.n_cables)
                except ValueError as exc:
                    self.rejected += 1
                    self.actuation.rejected += 1
                    log.warning("actuation: rejected datagram %r: %s", line[:80], exc)
                    continue
                self.actuation.set_cable_lengths(q, t_s=now)
                self.accepted += 1

    def close(self) -> None:
        """Stop the thread and close the socket; idempotent."""
        self._stop.set()
        self._thread.join(timeout=1.0)
        self._sock.close()

    def __enter__(self) -> ActuationServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
