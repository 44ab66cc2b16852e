#!/usr/bin/env python3
"""Record one run of each paper scenario and copy its figures into docs/figures/ (committed,
shown in the README). Usage: python scripts/make_readme_figures.py [NAME ...] (the runs of RUNS
below: the scenarios and the README's comparisons; all of them by default)"""

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "figures"
SCENARIOS = {
    "gaze": ["fig2_image_error.png", "camera_frame.png"],
    "gaze_occlusion": ["fig2_image_error.png", "visibility.png", "camera_frame.png", "preview.gif"],
    "fov": ["fig2_image_error.png", "visibility.png", "camera_frame.png"],
    "hand_pbvs_model_error": ["fig4_pose_error.png", "camera_frame.png"],
    "push": ["balance.png"],
    "self_collision": ["fig4_pose_error.png"],
}
# name: (scenario, extra arguments, files to keep): the comparisons quoted in the README.
VARIANTS = {
    "gaze_no_Le_dot": ("gaze", ["--set", "gaze.use_Le_dot=false"], []),
    "gaze_occlusion_off": ("gaze_occlusion", ["--set", "occlusion.enabled=false"], ["visibility.png", "camera_frame.png"]),
    "gaze_occlusion_no_wall": ("gaze_occlusion", ["--set", "wall.enabled=false", "--set", "occlusion.enabled=false"], []),
    "gaze_occlusion_20_points": ("gaze_occlusion", ["--set", "wall.edge_points=20"], ["camera_frame.png"]),
    "fov_off": ("fov", ["--set", "fov.enabled=false"], ["visibility.png", "camera_frame.png"]),
}


RUNS = {name: (name, [], files) for name, files in SCENARIOS.items()} | VARIANTS


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("Usage:")[0].split()))
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"runs to make (default: all): {', '.join(RUNS)}")
    names = parser.parse_args(argv).names or list(RUNS)
    unknown = [name for name in names if name not in RUNS]
    if unknown:
        parser.error(f"unknown run(s) {', '.join(unknown)}; the runs are: {', '.join(RUNS)}")
    OUT.mkdir(parents=True, exist_ok=True)
    for i, name in enumerate(names, 1):
        scenario, extra, files = RUNS[name]
        print(f"[{i}/{len(names)}] {name}", flush=True)  # (each run takes from 10 s to a minute)
        with tempfile.TemporaryDirectory() as tmp:
            run = Path(tmp) / name
            video = ["--video"] if any(f.endswith(".gif") for f in files) else []
            subprocess.run([sys.executable, str(ROOT / "app.py"), "--headless", "--scenario", scenario,
                            "--out", str(run), "--quiet", *video, *extra], check=True)
            for figure in files:
                shutil.copy(run / figure, OUT / f"{name}_{figure}")
                print(OUT / f"{name}_{figure}")
            shutil.copy(run / "summary.json", OUT / f"{name}_summary.json")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
