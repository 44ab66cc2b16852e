#!/usr/bin/env python3
"""vsdemo: visual servoing in a whole-body QP for a humanoid (Agravante et al., RA-L 2017).

    python app.py                                   interactive web UI
    python app.py --headless --scenario stand --duration 10 --out runs/stand
    python app.py --list-scenarios
"""

import os
import sys


def run() -> int:
    try:
        from vsdemo.cli import main

        return main()  # (it imports the simulator, pinocchio, viser when it needs them)
    except ModuleNotFoundError as exc:  # a package of requirements.txt missing
        if exc.name is None or exc.name.split(".")[0] == "vsdemo":
            raise
        print(f"error: Python module {exc.name!r} not found: pip install -r requirements.txt", file=sys.stderr)
        return 2


if __name__ == "__main__":
    try:
        sys.exit(run())
    except KeyboardInterrupt:  # Ctrl-C before a run or the UI handles it (the imports: a second or two)
        print("interrupted", file=sys.stderr)
        sys.exit(130)
    except BrokenPipeError:  # the output piped into a reader that stopped early (| head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        sys.exit(1)
