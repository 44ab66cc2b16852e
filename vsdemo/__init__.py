"""vsdemo: visual servoing in a whole-body QP for a humanoid (Agravante et al., RA-L 2017)."""

import os

# The controller's matrices are small (62 variables): BLAS and OpenMP threads only fight over the
# machine's cores (measured on 2 cores: the tick's median went from 0.67 to 0.55 ms with one
# thread). Set before numpy is first imported; an explicit setting by the user wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
