"""docs/foxglove_scene_render.png: the 3D scene and the plots of docs/foxglove_layout.json drawn
by figures/scene_render.py from the trace of scenarios/actuator_fault.toml, 12 s in (2 s after
the fault starts), beside the Lichtblick screenshot of the same trace in docs/foxglove.md.

    .venv/bin/python -m studies.scene_render        # runs the scenario (about 10 s), writes the PNG
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "foxglove_scene_render.png"
SCENARIO = ROOT / "scenarios" / "actuator_fault.toml"
LAYOUT = ROOT / "docs" / "foxglove_layout.json"
AT = 12.0  # s


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.scene_render", description=__doc__.split("\n\n")[0])
    ap.parse_args(argv)
    from robofish_cosim.experiments.single_run.run import run_scenario
    from robofish_cosim.figures.scene_render import write_scene_picture
    with tempfile.TemporaryDirectory() as tmp:
        run_scenario(SCENARIO, Path(tmp) / "run", plots=False)
        write_scene_picture(Path(tmp) / "run" / "trace.mcap", LAYOUT, OUT, t=AT)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
