"""The one exception tree of sarplanner.

    SarplannerError                 anything this package raises on purpose
    ├── MissionError                a mission file that cannot be used; carries the key path
    ├── GridError                   a position or window that does not fit the grid
    ├── PlanningError               a planner that cannot produce a decision
    ├── VehicleError                a MAVLink vehicle that misbehaved (adapters and service)
    │   ├── ConnectionLostError     no heartbeat for longer than the timeout
    │   └── CommandError            a command denied, unsupported or timed out; carries the result
    ├── OperatorInputError          an operator's report that does not fit the mission; carries the field
    └── OperatorRefused             a valid report the search cannot take now; carries the reason

Every error says what happened and where (the key, the vehicle, the command).
"""

from __future__ import annotations


class SarplannerError(Exception):
    """Base class of every error sarplanner raises on purpose."""


class MissionError(SarplannerError):
    """A mission file (or mission value) that cannot be used.

    ``key`` is the dotted path of the offending key, e.g. ``vehicles[1].speed_m_s``.
    """

    def __init__(self, message: str, *, key: str | None = None, source: str | None = None):
        self.key = key
        self.source = source
        where = ""
        if source:
            where += f"{source}: "
        if key:
            where += f"{key}: "
        super().__init__(where + message)


class GridError(SarplannerError):
    """A position, window or array that does not fit the grid."""


class PlanningError(SarplannerError):
    """A planner that cannot produce a decision for the inputs it was given."""


class VehicleError(SarplannerError):
    """A MAVLink vehicle that misbehaved; ``vehicle`` names it."""

    def __init__(self, message: str, *, vehicle: str | None = None):
        self.vehicle = vehicle
        super().__init__(f"{vehicle}: {message}" if vehicle else message)


class ConnectionLostError(VehicleError):
    """No heartbeat from the vehicle for longer than the timeout."""


class CommandError(VehicleError):
    """A command that was denied, unsupported or timed out.

    ``command`` is the MAV_CMD name or number, ``result`` the MAV_RESULT name (or ``"TIMEOUT"``),
    ``params`` the parameters that were sent.
    """

    def __init__(
        self,
        message: str,
        *,
        vehicle: str | None = None,
        command: str | int | None = None,
        result: str | None = None,
        params: tuple[float, ...] = (),
    ):
        self.command = command
        self.result = result
        self.params = params
        detail = f"{message} (command {command}, result {result}, params {params})"
        super().__init__(detail, vehicle=vehicle)


class OperatorInputError(SarplannerError, ValueError):
    """An operator's report (service/operator.py) that does not fit the mission; ``field`` names what."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


class OperatorRefused(SarplannerError):
    """A valid report the search cannot take now; ``reason``: queue_full, search_over or too_many."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason
