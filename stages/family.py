"""DVC stages `dataset@<family>`, `train@<family>`, `evaluate@<family>`.

Usage: python stages/family.py {dataset|train|evaluate} <family>
"""

import sys

from reconbench.families.runner import run_family_step
from reconbench.pipeline import stage

step, family = sys.argv[1], sys.argv[2]
with stage(f"{step}@{family}") as s:
    run_family_step(step, family, s)
