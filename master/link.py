"""What the master session needs from its link (design §6, §10).

:class:`MasterLink` is the master-side link interface, as :class:`slave.site.Link` is
the slave's. Two classes implement it:

* :class:`EndpointLink`, one :class:`~common.link.LinkEndpoint` to one slave;
* :class:`master.fleet.FleetLink`, N vehicles in formation behind the same interface.

The session talks to either through these methods only: no probing for attributes.
What only a fleet has (per-vehicle views, per-vehicle commands and records) is part of
the interface too, and one vehicle answers it with "none".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from common.link import LinkEndpoint, Message, Received, Reference
from common.link.transport import MAX_POLL
from common.maths.quaternion import Array
from common.world.sensor import Scan
from master.state import Phantom

if TYPE_CHECKING:
    from master.ui.snapshot import VehicleView


#: Datagrams the master drains per tick, from each vehicle (the slave keeps MAX_POLL). A
#: flood of 8,000 a second (the live fuzz test) outruns MAX_POLL = 256 a tick once a
#: loaded master ticks below 31 Hz, and the kernel then drops the genuine slave's
#: reports with the flood's (12,239 of 100,000 dropped, seen beside two CPU hogs).
MASTER_POLL_MAX: int = 4 * MAX_POLL


@dataclass(frozen=True)
class VehicleRecord:
    """What a fleet has to say about one vehicle for the flight record: a state report
    (``phantom``) or a counted formation error (``error``), at session time ``t_s``."""

    vehicle: str
    t_s: float
    phantom: Phantom | None = None
    error: Array | None = None


class MasterLink(Protocol):
    """The link as the master session uses it."""

    @property
    def transport_name(self) -> str:
        """The transport's class name (the CLI names it by its config value instead)."""
        ...

    def now_ns(self) -> int:
        """The link clock the references are stamped in."""
        ...

    def poll(self, t_s: float | None = None) -> list[Received]:
        """The accepted state reports since the last poll (``t_s``: the session time)."""
        ...

    def drain_scans(self) -> list[Scan]:
        """The range scans rebuilt from the slave's scan chunks (wire v4) since the last
        call, oldest first; bounded (undrained, the oldest are dropped and counted)."""
        ...

    def send(self, ref: Reference, *, t_s: float | None = None,
             flight_on: bool = False) -> Message:
        """Send one reference (``flight_on``: the session counts its error now)."""
        ...

    def wait(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` for something to poll."""
        ...

    def snapshot(self) -> dict[str, Any]:
        """The link statistics (:mod:`common.link.stats`)."""
        ...

    def delay_brief(self) -> dict[str, Any] | None:
        """Clock offset, one-way delays and playout in brief; None without one clock
        (a fleet: each vehicle has its own)."""
        ...

    def delay_snapshot(self, *, fresh: bool = False) -> dict[str, Any]:
        """The delay figures of the summary (a fleet: per vehicle)."""
        ...

    def clock_estimate(self) -> Any:
        """The clock offset estimate (:meth:`common.link.clock.TimeSync.estimate`), or
        None."""
        ...

    def vehicle_views(self) -> tuple[VehicleView, ...]:
        """One view per vehicle of a fleet; () for one vehicle."""
        ...

    def vehicle_ids(self) -> tuple[str, ...]:
        """The vehicles of a fleet (their flight-record channels); () for one vehicle."""
        ...

    def command_vehicle(self, vehicle: str, name: str) -> bool:
        """``name`` to one vehicle of a fleet only; False (nothing done) when there is no
        such thing: one vehicle, or ``vehicle == "all"``. ValueError for an unknown
        vehicle or command."""
        ...

    def take_vehicle_records(self) -> list[VehicleRecord]:
        """The per-vehicle records since the last call ([] for one vehicle)."""
        ...

    def close(self) -> None: ...


class EndpointLink:
    """One :class:`~common.link.LinkEndpoint` as a :class:`MasterLink`."""

    def __init__(self, endpoint: LinkEndpoint) -> None:
        self.endpoint = endpoint

    @property
    def transport_name(self) -> str:
        return type(self.endpoint.transport).__name__

    def now_ns(self) -> int:
        return self.endpoint.now_ns()

    def poll(self, t_s: float | None = None) -> list[Received]:
        return self.endpoint.poll(MASTER_POLL_MAX)

    def drain_scans(self) -> list[Scan]:
        return self.endpoint.drain_scans()

    def send(self, ref: Reference, *, t_s: float | None = None,
             flight_on: bool = False) -> Message:
        return self.endpoint.send(ref)

    def wait(self, timeout_s: float) -> bool:
        return self.endpoint.wait(timeout_s)

    def snapshot(self) -> dict[str, Any]:
        return self.endpoint.snapshot()

    def delay_brief(self) -> dict[str, Any] | None:
        return self.endpoint.delay_brief()

    def delay_snapshot(self, *, fresh: bool = False) -> dict[str, Any]:
        return self.endpoint.delay_snapshot(fresh=fresh)

    def clock_estimate(self) -> Any:
        return self.endpoint.timesync.estimate()

    def vehicle_views(self) -> tuple[VehicleView, ...]:
        return ()

    def vehicle_ids(self) -> tuple[str, ...]:
        return ()

    def command_vehicle(self, vehicle: str, name: str) -> bool:
        return False

    def take_vehicle_records(self) -> list[VehicleRecord]:
        return []

    def close(self) -> None:
        self.endpoint.close()


def as_master_link(link: MasterLink | LinkEndpoint | None) -> MasterLink | None:
    """``link`` as a :class:`MasterLink`: a bare endpoint gets its adapter."""
    return EndpointLink(link) if isinstance(link, LinkEndpoint) else link
