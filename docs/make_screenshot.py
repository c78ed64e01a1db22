"""Record the figure-8 mission and screenshot it in the Rerun viewer, headless -> docs/rerun-screenshot.png.

Needs a Vulkan driver for the headless native viewer (Debian: ``apt-get install -y
mesa-vulkan-drivers``, software llvmpipe). Usage::

    .venv/bin/python docs/make_screenshot.py [--mission missions/paper-fig8-drift.toml]
        [--step 150] [--out docs/rerun-screenshot.png] [--rrd /tmp/fig8.rrd]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from PIL import Image

from sarplanner.adapters.rerun import make_recorder
from sarplanner.mission import load_mission
from sarplanner.sim import simulate

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(ROOT / "missions" / "paper-fig8-drift.toml"))
    ap.add_argument("--step", type=int, default=None, help="time cursor (default: the last step)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "rerun-screenshot.png"))
    ap.add_argument("--rrd", default=None, help="keep the recording here (default: a temporary file)")
    args = ap.parse_args()

    mission = load_mission(args.mission)
    tmp = tempfile.mkdtemp(prefix="sarplanner-shot-")
    rrd = os.path.abspath(args.rrd or os.path.join(tmp, "run.rrd"))
    with make_recorder(rrd_path=rrd) as rec:
        result = simulate(mission.scenario(), mission.make_planner, on_event=rec)
    print(f"recorded {result.steps} steps, P = {result.stats.P[-1]:.3f} -> {rrd}", file=sys.stderr)

    import rerun_cli
    from rerun.experimental import ViewerClient

    raw = os.path.join(tmp, "shot.png")
    viewer = ViewerClient.spawn(headless=True, port=9877, hide_welcome_screen=True,
                                executable_path=os.path.join(os.path.dirname(rerun_cli.__file__), "rerun"))
    try:
        viewer.open(rrd)
        time.sleep(4)
        viewer.set_time("step", sequence=args.step if args.step is not None else result.steps,
                        play_state="paused")
        time.sleep(2)
        viewer.save_screenshot(raw)
        time.sleep(1)
        state = viewer.get_state()
        problems = [(v, v.reports) for v in state.views if v.reports]
        if problems:
            print(f"view reports: {problems}", file=sys.stderr)
    finally:
        viewer.quit()
    # Palette PNG keeps the file small (the viewer draws few distinct colours besides the PDF).
    img = Image.open(raw).convert("RGB")
    img.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
        args.out, optimize=True)
    kb = os.path.getsize(args.out) / 1e3
    print(f"{args.out}: {img.size[0]}x{img.size[1]}, {kb:.0f} kB", file=sys.stderr)


if __name__ == "__main__":
    main()
