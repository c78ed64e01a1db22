"""The bundled fake autopilots (sitl/), on their own and against the tools that fly real ones."""
