"""The composition root: parse arguments, load the mission, wire the adapters, set exit codes.

Exit codes: 0 success, 1 the search ran but something failed at run time, 2 bad input (a
mission file, an option: refused before anything starts), 128 + N when signal N stopped the
search (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP: each handled like Ctrl-C, see ``StopSignals``).
Each command's options live with the command.
"""

from __future__ import annotations

from sarplanner.cli import flying, offline, report  # noqa: F401 - each registers its commands on the app
from sarplanner.cli.common import (  # noqa: F401 - the names the tests and other tools import from here
    NODE_PLANNER_HELP,
    PLANNER_HELP,
    RECORDING_NAME_MAX,
    _time_to_detection_text,
    app,
    censored_time_to_detection_s,
    recording_name,
)


def _register_sitl() -> None:
    try:
        from sitl.cli import sitl_command
    except ImportError:  # the fake autopilots are an optional part of an installation
        return
    app.command("sitl", help="Run the bundled fake autopilots (kinematic UAVs speaking MAVLink).")(sitl_command)


def main() -> None:
    _register_sitl()
    app()
