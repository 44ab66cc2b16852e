#!/usr/bin/env python3
"""vsdemo: visual servoing in a whole-body QP for a humanoid (Agravante et al., RA-L 2017).

    python app.py                                   interactive web UI
    python app.py --headless --scenario stand --duration 10 --out runs/stand
    python app.py --list-scenarios
"""

import os
import sys

from vsdemo.cli import main

if __name__ == "__main__":
    try:
        sys.exit(main())
    except BrokenPipeError:  # the output piped into a reader that stopped early (| head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        sys.exit(1)
