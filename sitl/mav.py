"""The one place sitl imports pymavlink: MAVLink 2, the ardupilotmega dialect (a superset of common)."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"   # before any pymavlink import (see reference section 9)

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

__all__ = ["mavlink"]
