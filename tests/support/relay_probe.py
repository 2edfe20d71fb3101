"""Stand-ins for the master and the slave around the in-process impairment relay
(:class:`lab.netlab.relay.Relay`) on 127.0.0.1, and the timing-test wrapper.

:class:`Endpoint` is one UDP socket with a receiver thread that stamps every datagram;
:func:`link` joins two of them through a started relay; :func:`send_up` paces datagrams
towards the slave and :func:`drain` waits until the relay delivered them all.

Timing tests (:func:`timed`) measure what the relay promises (lab/netlab/relay/engine.py):
every datagram leaves no earlier than the engine's departure time, and at the relay's
``realtime`` priority (SCHED_FIFO) within a few tens of µs of it, whatever else the
machine runs. So they run the relay at ``priority="realtime"`` and every measuring thread
of the test (the sender, the two receivers, the body that drains and reads the stats) at
SCHED_FIFO too: the normal-priority load of a busy 2-core machine (other test suites,
builds) then cannot stretch a measurement, and a bound that fails is the relay's. Where
SCHED_FIFO is refused (not root, no CAP_SYS_NICE) a timing test is skipped and says so;
no test is run twice.

No process is started here: the relay runs in threads of the test's process.
"""

from __future__ import annotations

import contextlib
import functools
import select
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from common.realtime import realtime_permitted, request_realtime
from lab.netlab.relay import DirectionStats, Relay

LOOP = "127.0.0.1"
HDR = struct.Struct(">IQ")  # sequence number, send time (monotonic ns)
RT_PRIORITY = 10  # the relay's own SCHED_FIFO priority (lab/netlab/relay/engine.py)
REALTIME, REALTIME_SAID = realtime_permitted(RT_PRIORITY)


def loopback_socket() -> socket.socket:
    """A UDP socket on a free 127.0.0.1 port with a 4 MiB receive buffer."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
    s.bind((LOOP, 0))
    return s


class Endpoint:
    """A process stand-in: one socket, a receiver thread recording (recv ns, data)."""

    def __init__(self) -> None:
        self.sock = loopback_socket()
        self.port: int = self.sock.getsockname()[1]
        self.got: list[tuple[int, bytes, tuple[str, int]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._recv, daemon=True)
        self._thread.start()

    def _recv(self) -> None:
        if REALTIME:  # a receive time stamp is the relay's, not the machine's load
            request_realtime(RT_PRIORITY, reset_on_fork=True)
        while not self._stop.is_set():
            r, _, _ = select.select([self.sock], [], [], 0.05)
            if r:
                data, addr = self.sock.recvfrom(65535)
                self.got.append((time.monotonic_ns(), data, addr))

    def send(self, port: int, seq: int, size: int = 32) -> None:
        payload = HDR.pack(seq, time.monotonic_ns())
        self.sock.sendto(payload + bytes(max(0, size - HDR.size)), (LOOP, port))

    def wait_for(self, n: int, timeout: float) -> None:
        end = time.monotonic() + timeout
        while len(self.got) < n and time.monotonic() < end:
            time.sleep(0.01)

    def settle(self, quiet: float = 0.15, timeout: float = 3.0) -> None:
        """Wait until nothing arrived for ``quiet`` seconds."""
        end = time.monotonic() + timeout
        last = -1
        while time.monotonic() < end:
            n = len(self.got)
            if n == last:
                return
            last = n
            time.sleep(quiet)

    def seqs(self) -> list[int]:
        return [HDR.unpack_from(d)[0] for _, d, _ in self.got]

    def one_way_ms(self) -> np.ndarray:
        return np.array([(t - HDR.unpack_from(d)[1]) / 1e6 for t, d, _ in self.got])

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()


@contextlib.contextmanager
def link(**kw: Any) -> Iterator[tuple[Endpoint, Endpoint, Relay]]:
    """A master and a slave stand-in joined by a started relay; all closed afterwards."""
    master, slave = Endpoint(), Endpoint()
    relay = None
    try:
        relay = Relay.between(master.port, slave.port, **kw)
        yield master, slave, relay
    finally:
        if relay is not None:
            relay.stop()
        master.close()
        slave.close()


def drain(relay: Relay, receiver: Endpoint, n_in: int, timeout: float = 10.0,
          direction: str = "up") -> DirectionStats:
    """Wait until the relay received ``n_in`` datagrams, has nothing queued and the
    receiver got all that it sent (robust to a busy machine, unlike a quiet period)."""
    end = time.monotonic() + timeout
    while True:
        st: DirectionStats = getattr(relay.stats(), direction)
        if st.received >= n_in and st.queued == 0 and len(receiver.got) >= st.sent:
            return st
        if time.monotonic() > end:
            raise AssertionError(f"relay did not drain: {st} got {len(receiver.got)}")
        time.sleep(0.01)


def timed(fn: Callable[..., None]) -> Callable[..., None]:
    """A timing test: its body runs in a SCHED_FIFO thread (module docstring); skipped
    where SCHED_FIFO is refused, since on a loaded machine a normal-priority thread's
    wake-up, not the relay, would set what is measured. Run once, never retried."""
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> None:
        if not REALTIME:
            pytest.skip(f"timing test needs SCHED_FIFO for its threads: {REALTIME_SAID}")
        failed: list[BaseException] = []

        def body() -> None:
            request_realtime(RT_PRIORITY, reset_on_fork=True)
            try:
                fn(*args, **kwargs)
            except BaseException as exc:  # re-raised in the test's own thread
                failed.append(exc)

        th = threading.Thread(target=body, name=f"timed-{fn.__name__}")
        th.start()
        th.join()
        if failed:
            raise failed[0]
    # make test runs the fast tests at idle priority beside the flights, where SCHED_FIFO
    # is refused: a `realtime` test runs with the flights instead
    return pytest.mark.realtime(wrapper)


def send_up(master: Endpoint, relay: Relay, n: int, interval: float, size: int = 32) -> None:
    """``n`` datagrams (sequence 0, 1, ...) from the master towards the slave, one every
    ``interval`` seconds."""
    t0 = time.monotonic()
    for k in range(n):
        master.send(relay.ports.master_sends_to, k, size)
        pause = t0 + (k + 1) * interval - time.monotonic()
        if pause > 0:
            time.sleep(pause)
