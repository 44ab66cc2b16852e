#!/usr/bin/env python3
"""Record one run of each paper scenario and copy its figures into docs/figures/ (committed,
shown in the README). Usage: python scripts/make_readme_figures.py [scenario ...]"""

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "figures"
SCENARIOS = {
    "gaze": ["fig2_image_error.png", "camera_frame.png"],
    "gaze_occlusion": ["fig2_image_error.png", "camera_frame.png", "preview.gif"],
    "fov": ["fig2_image_error.png", "camera_frame.png"],
    "hand_pbvs_model_error": ["fig4_pose_error.png", "camera_frame.png"],
    "push": ["balance.png"],
    "self_collision": ["fig4_pose_error.png"],
}


def main(names: list[str]) -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    for name in names or SCENARIOS:
        with tempfile.TemporaryDirectory() as tmp:
            run = Path(tmp) / name
            video = ["--video"] if any(f.endswith(".gif") for f in SCENARIOS[name]) else []
            subprocess.run([sys.executable, str(ROOT / "app.py"), "--headless", "--scenario", name,
                            "--out", str(run), "--quiet", *video], check=True)
            for figure in SCENARIOS[name]:
                shutil.copy(run / figure, OUT / f"{name}_{figure}")
                print(OUT / f"{name}_{figure}")
            shutil.copy(run / "summary.json", OUT / f"{name}_summary.json")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
