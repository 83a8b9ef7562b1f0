"""The paper's reference geometry, as plain numbers (importing this loads no JAX backend)."""

import math

#: Mean of R^2 for R uniform in [1, 2]: (2^3 - 1) / 3.
MEAN_R2 = 7.0 / 3.0
#: The paper's density: N = 2000 disks in a 125 x 125 box.
PAPER_PACKING_FRACTION = 2000 * math.pi * MEAN_R2 / 125.0**2
