from common.netlab.relay.engine import (
    DirectionStats,
    Relay,
    RelayPorts,
    RelayProcess,
    RelayStats,
    main,
)

__all__ = ["DirectionStats", "Relay", "RelayPorts", "RelayProcess", "RelayStats", "main"]
