"""The composition root: parse arguments, load the mission, wire the adapters, set exit codes.

Each command's options live with the command; this module only assembles them.
"""

from __future__ import annotations

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Coordinated decentralised search for a target lost at sea, over MAVLink.")


def _register() -> None:
    from sitl.cli import sitl_command

    app.command("sitl", help="Run the bundled fake autopilots (kinematic UAVs speaking MAVLink).")(
        sitl_command)


def main() -> None:
    _register()
    app()


if __name__ == "__main__":
    main()
